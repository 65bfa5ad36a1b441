// Every endpoint of the REST API (docs/api.md): the happy path and the access rules, against the
// real server on loopback with a real SQLite file. The tests of one describe block run in order and build
// on each other's records (users, patients, sessions); the audit checks at the end read what they did.
import { test, describe, before, after } from 'node:test';
import assert from 'node:assert/strict';
import { login, SCHEMA_VERSION } from '../support/server.mjs';
import {
  bootServer, shutdown, call, serverErrors, assertError, assertStatus, assertSecurityHeaders, header,
  userWithToken, createUser, createPatient, createSession, patientBody, walk, uniq, sql, sqlTry, count, ISO_MS,
} from './lib/fixtures.mjs';

const USER_KEYS = ['created_at', 'disabled', 'display_name', 'id', 'role', 'updated_at', 'username'];
const PATIENT_KEYS = ['affected_side', 'archived', 'clinician_ids', 'created_at', 'date_of_birth', 'diagnosis', 'id', 'name',
  'notes', 'pseudonym', 'sex', 'updated_at', 'version'];
const SESSION_KEYS = ['archived', 'clinician_id', 'created_at', 'finished_at', 'id', 'notes', 'patient_id', 'protocol',
  'scheduled_at', 'started_at', 'status', 'teleoperator_id', 'updated_at', 'version'];
const TOKEN_KEYS = ['created_at', 'expires_at', 'id', 'name', 'revoked_at', 'role', 'user_id'];
const AUDIT_KEYS = ['action', 'actor_id', 'actor_username', 'at', 'changes', 'id', 'target_id', 'target_ref', 'target_type'];

const keys = (o) => Object.keys(o).sort();
const ids = (items) => items.map((x) => x.id);

function assertUser(u) {
  assert.deepEqual(keys(u), USER_KEYS);
  assert.equal(typeof u.id, 'number');
  assert.match(u.created_at, ISO_MS);
  assert.match(u.updated_at, ISO_MS);
  assert.equal(typeof u.disabled, 'boolean');
}

function assertPatient(p) {
  assert.deepEqual(keys(p), PATIENT_KEYS);
  assert.deepEqual(keys(p.diagnosis), ['condition', 'surgery_date', 'tendon']);
  assert.ok(Number.isInteger(p.id) && p.id > 0);
  assert.ok(Array.isArray(p.clinician_ids));
  assert.match(p.created_at, ISO_MS);
  assert.match(p.updated_at, ISO_MS);
  assert.ok(Number.isInteger(p.version));
}

function assertSession(s) {
  assert.deepEqual(keys(s), SESSION_KEYS);
  assert.ok(Number.isInteger(s.id) && s.id > 0);
  assert.match(s.created_at, ISO_MS);
  for (const f of ['scheduled_at', 'started_at', 'finished_at']) if (s[f] !== null) assert.match(s[f], ISO_MS, f);
}

function assertNoDuplicates(list, what) {
  assert.equal(new Set(list).size, list.length, `${what}: duplicates in ${JSON.stringify(list)}`);
}

// Expected order of a patient list, as the contract defines the sorts (ties broken by id).
function sortPatients(items, sort) {
  const desc = sort.startsWith('-');
  const key = desc ? sort.slice(1) : sort;
  const val = (p) => (key === 'name' ? p.name.toLowerCase() : p[key]);
  const out = [...items].sort((a, b) => (val(a) < val(b) ? -1 : val(a) > val(b) ? 1 : a.id - b.id));
  return desc ? out.reverse() : out;
}

describe('REST API endpoints: happy paths and access rules', () => {
  let ctx;
  let base;
  let A; // admin token
  let c1, c2, t1, dev; // { ...User, password, token }
  const personal = []; // names, dates of birth and notes of patients: must never appear in the audit log
  const rec = {}; // records the tests share

  before(async () => {
    ctx = await bootServer();
    base = ctx.base;
    A = ctx.adminToken;
    [c1, c2, t1, dev] = await Promise.all([
      userWithToken(ctx, { username: 'clin.one', role: 'clinician', display_name: 'Dr. One' }),
      userWithToken(ctx, { username: 'clin.two', role: 'clinician', display_name: 'Dr. Two' }),
      userWithToken(ctx, { username: 'tele.one', role: 'teleoperator', display_name: 'Tele One' }),
      userWithToken(ctx, { username: 'device.one', role: 'device' }),
    ]);
  });

  after(async () => { await shutdown(ctx); });

  async function patient(token, overrides = {}) {
    const p = await createPatient(ctx, token, overrides);
    personal.push(p.name, p.date_of_birth, ...(p.notes ? [p.notes] : []));
    return p;
  }

  // ------------------------------------------------------------------------------------------ health
  test('GET /health needs no token and reports status, version, uptime and the database', async () => {
    const r = await call(base, 'GET', '/api/v1/health');
    assertStatus(r, 200);
    assert.match(header(r, 'content-type'), /^application\/json/);
    assertSecurityHeaders(r);
    assert.equal(r.body.status, 'ok');
    assert.equal(r.body.version, '0.1.0');
    assert.equal(typeof r.body.uptime_seconds, 'number');
    assert.ok(r.body.uptime_seconds >= 0);
    assert.deepEqual(r.body.database, { status: 'ok', schema_version: SCHEMA_VERSION });
  });

  // -------------------------------------------------------------------------------------------- auth
  test('POST /auth/login returns a bearer token, GET /auth/me the user and token, POST /auth/logout revokes it', async () => {
    const r = await call(base, 'POST', '/api/v1/auth/login', { body: { username: 'admin', password: ctx.server.adminPassword } });
    assertStatus(r, 200);
    assert.deepEqual(keys(r.body), ['expires_at', 'token', 'token_type', 'user']);
    assert.match(r.body.token, /^cw_[A-Za-z0-9_-]{20,}$/);
    assert.equal(r.body.token_type, 'Bearer');
    assert.match(r.body.expires_at, ISO_MS);
    assert.ok(Date.parse(r.body.expires_at) > Date.now());
    assertUser(r.body.user);
    assert.equal(r.body.user.username, 'admin');
    assert.equal(r.body.user.role, 'admin');
    assert.equal(r.body.user.id, ctx.adminId);

    const me = await call(base, 'GET', '/api/v1/auth/me', { token: r.body.token });
    assertStatus(me, 200);
    assert.deepEqual(keys(me.body), [...USER_KEYS, 'token'].sort());
    assert.equal(me.body.id, ctx.adminId);
    assert.deepEqual(me.body.token, { kind: 'session', expires_at: r.body.expires_at, role: 'admin' });

    const out = await call(base, 'POST', '/api/v1/auth/logout', { token: r.body.token });
    assertStatus(out, 204);
    assert.equal(out.text, '');
    assertError(await call(base, 'GET', '/api/v1/auth/me', { token: r.body.token }), 401, 'unauthorized');
    // the admin's other token is untouched
    assertStatus(await call(base, 'GET', '/api/v1/auth/me', { token: A }), 200);
  });

  test('POST /auth/login with a wrong password or unknown user gives 401 invalid_credentials', async () => {
    assertError(await call(base, 'POST', '/api/v1/auth/login', { body: { username: 'admin', password: 'wrong-password-123' } }),
      401, 'invalid_credentials');
    assertError(await call(base, 'POST', '/api/v1/auth/login', { body: { username: 'nobody.here', password: 'wrong-password-123' } }),
      401, 'invalid_credentials');
  });

  test('POST /auth/password changes the password, revokes the other sessions and keeps the current one', async () => {
    const u = await createUser(ctx, { username: 'pw.change', role: 'clinician', password: 'first-password-1' });
    const [tA, tB] = await Promise.all([login(base, u.username, 'first-password-1'), login(base, u.username, 'first-password-1')]);

    assertError(await call(base, 'POST', '/api/v1/auth/password',
      { token: tA, body: { current_password: 'not-the-password', new_password: 'second-password-2' } }), 401, 'invalid_credentials');
    assertError(await call(base, 'POST', '/api/v1/auth/password',
      { token: tA, body: { current_password: 'first-password-1', new_password: 'short' } }), 400, 'invalid_field', 'new_password');
    // neither failed attempt changed anything
    assertStatus(await call(base, 'GET', '/api/v1/auth/me', { token: tB }), 200);

    const r = await call(base, 'POST', '/api/v1/auth/password',
      { token: tA, body: { current_password: 'first-password-1', new_password: 'second-password-2' } });
    assertStatus(r, 204);
    assertStatus(await call(base, 'GET', '/api/v1/auth/me', { token: tA }), 200, 'the token used for the change stays valid');
    assertError(await call(base, 'GET', '/api/v1/auth/me', { token: tB }), 401, 'unauthorized');
    assertError(await call(base, 'POST', '/api/v1/auth/login', { body: { username: u.username, password: 'first-password-1' } }),
      401, 'invalid_credentials');
    const again = await call(base, 'POST', '/api/v1/auth/login', { body: { username: u.username, password: 'second-password-2' } });
    assertStatus(again, 200);
  });

  // ------------------------------------------------------------------------------------------- users
  test('POST /users creates an account, GET /users/{id} reads it; duplicates give 409', async () => {
    const r = await call(base, 'POST', '/api/v1/users',
      { token: A, body: { username: 'u.alpha', password: 'alpha-password-1', role: 'clinician', display_name: 'Alpha Person' } });
    assertStatus(r, 201);
    assertUser(r.body);
    assert.equal(r.body.username, 'u.alpha');
    assert.equal(r.body.role, 'clinician');
    assert.equal(r.body.display_name, 'Alpha Person');
    assert.equal(r.body.disabled, false);
    assert.ok(!r.text.includes('alpha-password-1') && !r.text.includes('argon2'), 'no password material in the response');
    rec.alpha = r.body;

    const g = await call(base, 'GET', `/api/v1/users/${r.body.id}`, { token: A });
    assertStatus(g, 200);
    assert.deepEqual(g.body, r.body);

    const noName = await call(base, 'POST', '/api/v1/users',
      { token: A, body: { username: 'u.beta', password: 'beta-password-1', role: 'teleoperator' } });
    assertStatus(noName, 201);
    assert.equal(noName.body.display_name, '');

    assertError(await call(base, 'POST', '/api/v1/users',
      { token: A, body: { username: 'u.alpha', password: 'alpha-password-2', role: 'admin' } }), 409, 'conflict');
    assertError(await call(base, 'GET', '/api/v1/users/999999', { token: A }), 404, 'not_found');
  });

  test('GET /users lists accounts sorted by username, filters by role and disabled, and pages with next_cursor', async () => {
    await Promise.all(['u.page.a', 'u.page.b', 'u.page.c'].map((username) => createUser(ctx, { username, role: 'clinician' })));
    const all = await call(base, 'GET', '/api/v1/users?limit=200', { token: A });
    assertStatus(all, 200);
    assert.equal(all.body.next_cursor, null);
    all.body.items.forEach(assertUser);
    const names = all.body.items.map((u) => u.username);
    assert.deepEqual(names, [...names].sort(), 'sorted by username');
    for (const n of ['admin', 'clin.one', 'clin.two', 'tele.one', 'device.one', 'u.alpha', 'u.page.a']) assert.ok(names.includes(n), n);
    assert.equal(all.body.items.length, count(ctx.dbFile, 'users'));

    // limit=1: walk every page, no duplicates, same users in the same order
    const walked = await walk(base, '/api/v1/users?limit=1', A);
    assertNoDuplicates(ids(walked), 'users pages');
    assert.deepEqual(walked.map((u) => u.username), names);
    const first = await call(base, 'GET', '/api/v1/users?limit=1', { token: A });
    assert.equal(first.body.items.length, 1);
    assert.equal(typeof first.body.next_cursor, 'string');

    const clin = await walk(base, '/api/v1/users?role=clinician&limit=2', A);
    assert.ok(clin.length >= 6);
    assert.ok(clin.every((u) => u.role === 'clinician'));
    assert.deepEqual(clin.map((u) => u.username), names.filter((n) => all.body.items.find((u) => u.username === n).role === 'clinician'));
    const tele = await call(base, 'GET', '/api/v1/users?role=teleoperator', { token: A });
    assertStatus(tele, 200);
    assert.ok(tele.body.items.length >= 2 && tele.body.items.every((u) => u.role === 'teleoperator'));

    const enabled = await call(base, 'GET', '/api/v1/users?disabled=false&limit=200', { token: A });
    assertStatus(enabled, 200);
    assert.equal(enabled.body.items.length, all.body.items.filter((u) => !u.disabled).length);
    assert.ok(enabled.body.items.every((u) => u.disabled === false));
  });

  test('PATCH /users/{id} changes display_name and role; disabling revokes the tokens and login gives 403 account_disabled', async () => {
    const u = await userWithToken(ctx, { username: 'u.patch', role: 'clinician', display_name: 'Before' });
    const r1 = await call(base, 'PATCH', `/api/v1/users/${u.id}`, { token: A, body: { display_name: 'After Name' } });
    assertStatus(r1, 200);
    assertUser(r1.body);
    assert.equal(r1.body.display_name, 'After Name');
    assert.equal(r1.body.role, 'clinician');
    assertStatus(await call(base, 'GET', '/api/v1/auth/me', { token: u.token }), 200, 'a new display name keeps the session');

    const r2 = await call(base, 'PATCH', `/api/v1/users/${u.id}`, { token: A, body: { role: 'teleoperator' } });
    assertStatus(r2, 200);
    assert.equal(r2.body.role, 'teleoperator');
    assert.equal((await call(base, 'GET', `/api/v1/users/${u.id}`, { token: A })).body.role, 'teleoperator');
    const byRole = await walk(base, '/api/v1/users?role=teleoperator', A);
    assert.ok(byRole.some((x) => x.id === u.id));

    const t2 = await login(base, u.username, u.password);
    const r3 = await call(base, 'PATCH', `/api/v1/users/${u.id}`, { token: A, body: { disabled: true } });
    assertStatus(r3, 200);
    assert.equal(r3.body.disabled, true);
    assertError(await call(base, 'GET', '/api/v1/auth/me', { token: t2 }), 401);
    assertError(await call(base, 'GET', '/api/v1/auth/me', { token: u.token }), 401);
    assertError(await call(base, 'POST', '/api/v1/auth/login', { body: { username: u.username, password: u.password } }),
      403, 'account_disabled');
    const disabled = await walk(base, '/api/v1/users?disabled=true', A);
    assert.ok(disabled.some((x) => x.id === u.id));
    assert.ok(disabled.every((x) => x.disabled === true));

    const r4 = await call(base, 'PATCH', `/api/v1/users/${u.id}`, { token: A, body: { disabled: false } });
    assertStatus(r4, 200);
    assert.equal(r4.body.disabled, false);
    const t3 = await login(base, u.username, u.password);
    assertStatus(await call(base, 'GET', '/api/v1/auth/me', { token: t3 }), 200);
    assertError(await call(base, 'PATCH', '/api/v1/users/999999', { token: A, body: { display_name: 'x' } }), 404, 'not_found');
  });

  test('an admin cannot disable or de-role their own account (409)', async () => {
    assertError(await call(base, 'PATCH', `/api/v1/users/${ctx.adminId}`, { token: A, body: { disabled: true } }), 409, 'conflict');
    assertError(await call(base, 'PATCH', `/api/v1/users/${ctx.adminId}`, { token: A, body: { role: 'clinician' } }), 409, 'conflict');
    const me = await call(base, 'GET', '/api/v1/auth/me', { token: A });
    assertStatus(me, 200);
    assert.equal(me.body.role, 'admin');
    assert.equal(me.body.disabled, false);
    // changing one's own display name is fine
    const r = await call(base, 'PATCH', `/api/v1/users/${ctx.adminId}`, { token: A, body: { display_name: 'The Administrator' } });
    assertStatus(r, 200);
    assert.equal(r.body.display_name, 'The Administrator');
  });

  test('POST /users/{id}/password resets a password and revokes the user\'s tokens', async () => {
    const u = await userWithToken(ctx, { username: 'u.reset', role: 'clinician', password: 'old-reset-password' });
    const r = await call(base, 'POST', `/api/v1/users/${u.id}/password`, { token: A, body: { new_password: 'new-reset-password' } });
    assertStatus(r, 204);
    assertError(await call(base, 'GET', '/api/v1/auth/me', { token: u.token }), 401, 'unauthorized');
    assertError(await call(base, 'POST', '/api/v1/auth/login', { body: { username: u.username, password: 'old-reset-password' } }),
      401, 'invalid_credentials');
    const t = await login(base, u.username, 'new-reset-password');
    assertStatus(await call(base, 'GET', '/api/v1/auth/me', { token: t }), 200);
    assertError(await call(base, 'POST', '/api/v1/users/999999/password', { token: A, body: { new_password: 'whatever-password' } }),
      404, 'not_found');
  });

  test('POST /users/{id}/password revokes the user\'s service tokens as well', async () => {
    const u = await userWithToken(ctx, { username: 'u.reset.svc', role: 'clinician', password: 'old-svc-password' });
    const st = await call(base, 'POST', '/api/v1/service-tokens', { token: u.token, body: { name: 'u-reset-svc', role: 'clinician' } });
    assertStatus(st, 201);
    assertStatus(await call(base, 'GET', '/api/v1/auth/me', { token: st.body.token }), 200);
    assertStatus(await call(base, 'POST', `/api/v1/users/${u.id}/password`, { token: A, body: { new_password: 'new-svc-password' } }), 204);
    assertError(await call(base, 'GET', '/api/v1/auth/me', { token: u.token }), 401, 'unauthorized');
    // the contract: "POST /users/{id}/password → 204 (reset; revokes the user's tokens)" — all of them, not only sessions
    assertError(await call(base, 'GET', '/api/v1/auth/me', { token: st.body.token }), 401, 'unauthorized');
  });

  test('the user endpoints are admin only (403 for clinician, teleoperator, device)', async () => {
    for (const who of [c1, t1, dev]) {
      assertError(await call(base, 'GET', '/api/v1/users', { token: who.token }), 403, 'forbidden');
      assertError(await call(base, 'GET', `/api/v1/users/${who.id}`, { token: who.token }), 403, 'forbidden');
      assertError(await call(base, 'POST', '/api/v1/users',
        { token: who.token, body: { username: 'sneaky', password: 'sneaky-password', role: 'admin' } }), 403, 'forbidden');
      assertError(await call(base, 'PATCH', `/api/v1/users/${who.id}`, { token: who.token, body: { role: 'admin' } }), 403, 'forbidden');
      assertError(await call(base, 'POST', `/api/v1/users/${who.id}/password`,
        { token: who.token, body: { new_password: 'sneaky-password' } }), 403, 'forbidden');
    }
    assert.equal(count(ctx.dbFile, 'users', "username = 'sneaky'"), 0);
    assert.equal(count(ctx.dbFile, 'users', "role = 'admin'"), 1);
  });

  test('GET /clinicians lists active clinicians for any role but device', async () => {
    for (const who of [{ token: A }, c1, t1]) {
      const r = await call(base, 'GET', '/api/v1/clinicians', { token: who.token });
      assertStatus(r, 200);
      assert.deepEqual(Object.keys(r.body), ['items']);
      for (const it of r.body.items) assert.deepEqual(keys(it), ['display_name', 'id', 'username']);
      const one = r.body.items.find((x) => x.id === c1.id);
      assert.deepEqual(one, { id: c1.id, username: 'clin.one', display_name: 'Dr. One' });
      assert.ok(r.body.items.some((x) => x.id === c2.id));
      assert.ok(!r.body.items.some((x) => x.id === t1.id || x.id === ctx.adminId || x.id === dev.id), 'clinicians only');
    }
    assertError(await call(base, 'GET', '/api/v1/clinicians', { token: dev.token }), 403, 'forbidden');
  });

  // ---------------------------------------------------------------------------------- service tokens
  test('service tokens: created with the secret shown once, listed without it, usable as bearer, revocable', async () => {
    const r = await call(base, 'POST', '/api/v1/service-tokens', { token: A, body: { name: 'integration-admin', role: 'admin' } });
    assertStatus(r, 201);
    assert.deepEqual(keys(r.body), [...TOKEN_KEYS, 'token'].sort());
    assert.match(r.body.token, /^cws_[A-Za-z0-9_-]{20,}$/);
    assert.equal(r.body.name, 'integration-admin');
    assert.equal(r.body.role, 'admin');
    assert.equal(r.body.user_id, ctx.adminId);
    assert.equal(r.body.revoked_at, null);
    assert.equal(r.body.expires_at, null);
    assert.match(r.body.created_at, ISO_MS);
    const secret = r.body.token;

    const list = await call(base, 'GET', '/api/v1/service-tokens', { token: A });
    assertStatus(list, 200);
    const listed = list.body.items.find((t) => t.id === r.body.id);
    assert.ok(listed, 'the new token is listed');
    for (const t of list.body.items) assert.deepEqual(keys(t), TOKEN_KEYS, 'no `token` in the list');
    assert.ok(!list.text.includes(secret), 'the secret never appears again');
    assert.equal(list.body.next_cursor, null);

    const me = await call(base, 'GET', '/api/v1/auth/me', { token: secret });
    assertStatus(me, 200);
    assert.equal(me.body.id, ctx.adminId);
    assert.deepEqual(me.body.token, { kind: 'service', role: 'admin', expires_at: null });
    assertStatus(await call(base, 'GET', '/api/v1/users', { token: secret }), 200, 'an admin service token may list users');

    const del = await call(base, 'DELETE', `/api/v1/service-tokens/${r.body.id}`, { token: A });
    assertStatus(del, 204);
    assertError(await call(base, 'GET', '/api/v1/auth/me', { token: secret }), 401, 'unauthorized');
    assertStatus(await call(base, 'DELETE', `/api/v1/service-tokens/${r.body.id}`, { token: A }), 204, 'revoking again');
    const after = await call(base, 'GET', '/api/v1/service-tokens', { token: A });
    assert.match(after.body.items.find((t) => t.id === r.body.id).revoked_at, ISO_MS);
    assertError(await call(base, 'DELETE', '/api/v1/service-tokens/999999', { token: A }), 404, 'not_found');
  });

  test('a service token is limited to its role: a clinician-role token of an admin cannot GET /users', async () => {
    const r = await call(base, 'POST', '/api/v1/service-tokens', { token: A, body: { name: 'admin-as-clinician', role: 'clinician' } });
    assertStatus(r, 201);
    assertError(await call(base, 'GET', '/api/v1/users', { token: r.body.token }), 403, 'forbidden');
    assertError(await call(base, 'GET', '/api/v1/audit', { token: r.body.token }), 403, 'forbidden');
    assertStatus(await call(base, 'GET', '/api/v1/patients', { token: r.body.token }), 200, 'clinician rights remain');
    const me = await call(base, 'GET', '/api/v1/auth/me', { token: r.body.token });
    assert.equal(me.body.role, 'admin');
    assert.equal(me.body.token.role, 'clinician');

    const future = new Date(Date.now() + 7 * 86400e3).toISOString();
    const exp = await call(base, 'POST', '/api/v1/service-tokens', { token: A, body: { name: 'expiring', role: 'device', expires_at: future } });
    assertStatus(exp, 201);
    assert.equal(exp.body.expires_at, future);
    const dm = await call(base, 'GET', '/api/v1/auth/me', { token: exp.body.token });
    assertStatus(dm, 200);
    assert.deepEqual(dm.body.token, { kind: 'service', role: 'device', expires_at: future });
    assertError(await call(base, 'GET', '/api/v1/patients', { token: exp.body.token }), 403, 'forbidden');
  });

  test('service tokens of non-admins: own tokens only, no escalation, user_id only for admins', async () => {
    const mine = await call(base, 'POST', '/api/v1/service-tokens', { token: c1.token, body: { name: 'c1-integration', role: 'clinician' } });
    assertStatus(mine, 201);
    assert.equal(mine.body.user_id, c1.id);
    assertError(await call(base, 'POST', '/api/v1/service-tokens', { token: c1.token, body: { name: 'escalate', role: 'admin' } }),
      400, 'invalid_field', 'role');
    assertError(await call(base, 'POST', '/api/v1/service-tokens',
      { token: c1.token, body: { name: 'for-admin', role: 'clinician', user_id: ctx.adminId } }), 403, 'forbidden');

    const forC2 = await call(base, 'POST', '/api/v1/service-tokens', { token: A, body: { name: 'c2-by-admin', role: 'teleoperator', user_id: c2.id } });
    assertStatus(forC2, 201);
    assert.equal(forC2.body.user_id, c2.id);
    const asC2 = await call(base, 'GET', '/api/v1/auth/me', { token: forC2.body.token });
    assert.equal(asC2.body.id, c2.id);

    const l1 = await walk(base, '/api/v1/service-tokens', c1.token);
    assert.ok(l1.length >= 1 && l1.every((t) => t.user_id === c1.id), 'a clinician lists only own tokens');
    const la = await walk(base, '/api/v1/service-tokens?limit=1', A);
    assertNoDuplicates(ids(la), 'service token pages');
    assert.ok(la.some((t) => t.id === mine.body.id) && la.some((t) => t.id === forC2.body.id), 'an admin lists all tokens');

    assertError(await call(base, 'DELETE', `/api/v1/service-tokens/${mine.body.id}`, { token: c2.token }), 403, 'forbidden');
    assertStatus(await call(base, 'GET', '/api/v1/auth/me', { token: mine.body.token }), 200);
    assertStatus(await call(base, 'DELETE', `/api/v1/service-tokens/${mine.body.id}`, { token: c1.token }), 204);
    assertError(await call(base, 'GET', '/api/v1/auth/me', { token: mine.body.token }), 401);
    assertStatus(await call(base, 'DELETE', `/api/v1/service-tokens/${forC2.body.id}`, { token: A }), 204);
  });

  // ---------------------------------------------------------------------------------------- patients
  test('POST /patients creates a patient with every field; GET /patients/{id} returns it', async () => {
    const body = {
      pseudonym: 'ALPHA-001', name: 'Margarethe Kowalczyk', date_of_birth: '1958-03-17', sex: 'female', affected_side: 'left',
      diagnosis: { tendon: 'supraspinatus', condition: 'partial_tear', surgery_date: '2026-09-30' },
      notes: 'Prefers morning sessions; lives with daughter Agnieszka.', clinician_ids: [c1.id],
    };
    const r = await call(base, 'POST', '/api/v1/patients', { token: A, body });
    assertStatus(r, 201);
    assertPatient(r.body);
    const { id, created_at, updated_at, version, archived, ...rest } = r.body;
    assert.deepEqual(rest, body);
    assert.equal(version, 1);
    assert.equal(archived, false);
    assert.equal(created_at, updated_at);
    personal.push(body.name, body.date_of_birth, body.notes);
    rec.p1 = r.body;

    const g = await call(base, 'GET', `/api/v1/patients/${id}`, { token: A });
    assertStatus(g, 200);
    assert.deepEqual(g.body, r.body);
    assert.equal(count(ctx.dbFile, 'patients', `id = ${id}`), 1);

    assertError(await call(base, 'GET', '/api/v1/patients/999999', { token: A }), 404, 'not_found');
    assertError(await call(base, 'POST', '/api/v1/patients', { token: A, body: patientBody({ pseudonym: 'ALPHA-001' }) }), 409, 'conflict');
  });

  test('POST /patients: optional fields default; a clinician creating a patient is always assigned', async () => {
    const r = await call(base, 'POST', '/api/v1/patients',
      { token: c2.token, body: { pseudonym: 'BRAVO-002', name: 'Heinrich Obermeier', date_of_birth: '1949-11-02', sex: 'male', affected_side: 'both' } });
    assertStatus(r, 201);
    assertPatient(r.body);
    assert.deepEqual(r.body.diagnosis, { tendon: 'none', condition: 'intact', surgery_date: null });
    assert.equal(r.body.notes, '');
    assert.deepEqual(r.body.clinician_ids, [c2.id]);
    personal.push(r.body.name, r.body.date_of_birth);
    rec.p2 = r.body;

    const shared = await patient(c2.token, { pseudonym: 'CHARLIE-003', name: 'Ilse Brandhuber', date_of_birth: '1971-07-23', clinician_ids: [c1.id] });
    assert.deepEqual(shared.clinician_ids, [c1.id, c2.id].sort((a, b) => a - b));
    rec.p3 = shared;

    const byAdmin = await patient(A, { pseudonym: 'DELTA-004', name: 'Unassigned Person', date_of_birth: '1980-01-31' });
    assert.deepEqual(byAdmin.clinician_ids, [], 'an admin creating a patient is not assigned');
    rec.p4 = byAdmin;
    assert.equal(count(ctx.dbFile, 'patient_clinicians', `patient_id = ${shared.id}`), 2);
  });

  test('PATCH /patients/{id} updates fields, bumps version, and a stale version gives 409', async () => {
    const p = await patient(A, { pseudonym: 'ECHO-005', name: 'Original Name', clinician_ids: [c1.id], notes: 'first note' });
    const r1 = await call(base, 'PATCH', `/api/v1/patients/${p.id}`, { token: c1.token, body: { name: 'Renamed Person', version: p.version } });
    assertStatus(r1, 200);
    assertPatient(r1.body);
    assert.equal(r1.body.name, 'Renamed Person');
    assert.equal(r1.body.version, p.version + 1);
    assert.ok(r1.body.updated_at >= p.updated_at);
    assert.equal(r1.body.created_at, p.created_at);
    assert.equal(r1.body.pseudonym, p.pseudonym);
    assert.equal(r1.body.notes, 'first note');
    personal.push('Renamed Person');

    const before = sql(ctx.dbFile, `SELECT name, notes, version, updated_at FROM patients WHERE id = ${p.id}`);
    assertError(await call(base, 'PATCH', `/api/v1/patients/${p.id}`, { token: c1.token, body: { notes: 'lost update', version: p.version } }),
      409, 'conflict');
    assert.equal(sql(ctx.dbFile, `SELECT name, notes, version, updated_at FROM patients WHERE id = ${p.id}`), before, 'stale write changed nothing');

    const r2 = await call(base, 'PATCH', `/api/v1/patients/${p.id}`, {
      token: A,
      body: { diagnosis: { condition: 'repaired', surgery_date: '2026-01-05' }, sex: 'other', affected_side: 'both', date_of_birth: '1962-12-24',
        pseudonym: 'ECHO-005b', clinician_ids: [c2.id, c1.id], notes: 'second note' },
    });
    assertStatus(r2, 200);
    assert.deepEqual(r2.body.diagnosis, { tendon: 'none', condition: 'repaired', surgery_date: '2026-01-05' }, 'unchanged diagnosis fields kept');
    assert.equal(r2.body.sex, 'other');
    assert.equal(r2.body.affected_side, 'both');
    assert.equal(r2.body.date_of_birth, '1962-12-24');
    assert.equal(r2.body.pseudonym, 'ECHO-005b');
    assert.deepEqual(r2.body.clinician_ids, [c1.id, c2.id].sort((a, b) => a - b));
    assert.equal(r2.body.version, p.version + 2);
    personal.push('1962-12-24', 'second note');
    const r3 = await call(base, 'PATCH', `/api/v1/patients/${p.id}`, { token: A, body: { diagnosis: { surgery_date: null } } });
    assertStatus(r3, 200);
    assert.equal(r3.body.diagnosis.surgery_date, null);
    assert.deepEqual(await call(base, 'GET', `/api/v1/patients/${p.id}`, { token: A }).then((x) => x.body), r3.body);
    assertError(await call(base, 'PATCH', '/api/v1/patients/999999', { token: A, body: { name: 'x' } }), 404, 'not_found');
    rec.p5 = r3.body;
  });

  test('concurrent writes: one PATCH per version wins, one POST per pseudonym wins, the rest get 409', async () => {
    const p = await patient(A, { pseudonym: 'RACE-001', name: 'Race Patient', clinician_ids: [c1.id] });
    const results = await Promise.all(Array.from({ length: 8 }, (_, i) =>
      call(base, 'PATCH', `/api/v1/patients/${p.id}`, { token: i % 2 ? A : c1.token, body: { notes: `writer ${i}`, version: p.version } })));
    const ok = results.filter((r) => r.status === 200);
    assert.equal(ok.length, 1, `exactly one writer wins: ${results.map((r) => r.status).join(',')}`);
    for (const r of results.filter((x) => x.status !== 200)) assertError(r, 409, 'conflict');
    const now = (await call(base, 'GET', `/api/v1/patients/${p.id}`, { token: A })).body;
    assert.equal(now.version, p.version + 1);
    assert.equal(now.notes, ok[0].body.notes);
    personal.push(...Array.from({ length: 8 }, (_, i) => `writer ${i}`));

    const n = count(ctx.dbFile, 'patients');
    const creates = await Promise.all(Array.from({ length: 6 }, () =>
      call(base, 'POST', '/api/v1/patients', { token: A, body: patientBody({ pseudonym: 'RACE-002', name: 'Race Twin' }) })));
    assert.equal(creates.filter((r) => r.status === 201).length, 1, creates.map((r) => r.status).join(','));
    for (const r of creates.filter((x) => x.status !== 201)) assertError(r, 409, 'conflict');
    assert.equal(count(ctx.dbFile, 'patients'), n + 1);
    personal.push('Race Twin');
  });

  test('POST /patients/{id}/archive and /unarchive; GET /patients?archived=false|true|all', async () => {
    const p = await patient(A, { pseudonym: 'FOXTROT-006', name: 'Archived Patient', clinician_ids: [c1.id] });
    const a = await call(base, 'POST', `/api/v1/patients/${p.id}/archive`, { token: A });
    assertStatus(a, 200);
    assertPatient(a.body);
    assert.equal(a.body.archived, true);
    assert.equal(a.body.version, p.version + 1);

    const dflt = await walk(base, '/api/v1/patients?limit=200', A);
    assert.ok(!dflt.some((x) => x.id === p.id), 'archived patients are hidden by default');
    assert.ok(dflt.every((x) => x.archived === false));
    const notArch = await walk(base, '/api/v1/patients?archived=false', A);
    assert.deepEqual(ids(notArch), ids(dflt));
    const arch = await walk(base, '/api/v1/patients?archived=true', A);
    assert.ok(arch.some((x) => x.id === p.id));
    assert.ok(arch.every((x) => x.archived === true));
    const all = await walk(base, '/api/v1/patients?archived=all', A);
    assert.equal(all.length, arch.length + dflt.length);
    assert.equal(all.length, count(ctx.dbFile, 'patients'));
    assert.ok(all.some((x) => x.id === p.id) && all.some((x) => x.id === rec.p1.id));
    assert.equal((await call(base, 'GET', `/api/v1/patients/${p.id}`, { token: c1.token })).body.archived, true, 'an archived patient is still readable');

    const u = await call(base, 'POST', `/api/v1/patients/${p.id}/unarchive`, { token: c1.token });
    assertStatus(u, 200);
    assert.equal(u.body.archived, false);
    assert.equal(u.body.version, p.version + 2);
    assert.ok((await walk(base, '/api/v1/patients', A)).some((x) => x.id === p.id));
    rec.p6 = u.body;
  });

  test('GET /patients?q= searches pseudonym and name, case-insensitively, as a substring', async () => {
    const made = [];
    for (const [pseudonym, name] of [['SRCH-Kilo', 'Anna Zqlinski'], ['SRCH-Lima', 'bernd zqmann'], ['SRCH-Mike', 'Carla ZQuist'],
      ['SRCH-Nova', 'Dieter Normal']]) {
      made.push(await patient(A, { pseudonym, name, clinician_ids: [c1.id] }));
    }
    const q = async (term) => (await walk(base, `/api/v1/patients?archived=all&q=${encodeURIComponent(term)}`, A)).map((p) => p.pseudonym).sort();
    assert.deepEqual(await q('zq'), ['SRCH-Kilo', 'SRCH-Lima', 'SRCH-Mike']);
    assert.deepEqual(await q('ZQ'), ['SRCH-Kilo', 'SRCH-Lima', 'SRCH-Mike']);
    assert.deepEqual(await q('zQlIn'), ['SRCH-Kilo']);
    assert.deepEqual(await q('mann'), ['SRCH-Lima']);
    assert.deepEqual(await q('srch-'), ['SRCH-Kilo', 'SRCH-Lima', 'SRCH-Mike', 'SRCH-Nova'], 'pseudonym substring, case-insensitive');
    assert.deepEqual(await q('h-nov'), ['SRCH-Nova']);
    assert.deepEqual(await q('rch-mi'), ['SRCH-Mike']);
    assert.deepEqual(await q('no such text'), []);
    rec.search = made;
  });

  test('GET /patients?q= is case-insensitive for non-ASCII letters too', async () => {
    await patient(A, { pseudonym: 'UML-001', name: 'Jürgen Ölmann-Çelik', clinician_ids: [c1.id] });
    const hit = async (term) => (await walk(base, `/api/v1/patients?q=${encodeURIComponent(term)}`, A)).map((p) => p.pseudonym);
    assert.deepEqual(await hit('Ölmann'), ['UML-001'], 'exact case');
    assert.deepEqual(await hit('ölmann'), ['UML-001'], 'lower-case Ö');
    assert.deepEqual(await hit('JÜRGEN'), ['UML-001'], 'upper-case Ü');
    assert.deepEqual(await hit('çelik'), ['UML-001'], 'lower-case Ç');
  });

  test('GET /patients?sort= orders by pseudonym, -pseudonym, name, -name, created_at, -created_at; pages walk each sort', async () => {
    const all = await walk(base, '/api/v1/patients?archived=all&limit=200', A);
    assert.ok(all.length >= 10);
    assert.deepEqual(ids(all), ids(sortPatients(all, 'pseudonym')), 'default sort is pseudonym');
    for (const sort of ['pseudonym', '-pseudonym', 'name', '-name', 'created_at', '-created_at']) {
      const full = await call(base, 'GET', `/api/v1/patients?archived=all&limit=200&sort=${sort}`, { token: A });
      assertStatus(full, 200);
      full.body.items.forEach(assertPatient);
      assert.deepEqual(ids(full.body.items), ids(sortPatients(all, sort)), `sort=${sort}`);
      const paged = await walk(base, `/api/v1/patients?archived=all&limit=1&sort=${sort}`, A);
      assertNoDuplicates(ids(paged), `sort=${sort} pages`);
      assert.deepEqual(ids(paged), ids(full.body.items), `sort=${sort}: pages of 1 give the same list`);
      const paged3 = await walk(base, `/api/v1/patients?archived=all&limit=3&sort=${sort}`, A);
      assert.deepEqual(ids(paged3), ids(full.body.items), `sort=${sort}: pages of 3 give the same list`);
    }
    // paging combined with search
    const srch = await walk(base, '/api/v1/patients?q=zq&limit=1&sort=-name', A);
    assert.deepEqual(srch.map((p) => p.name), ['Carla ZQuist', 'bernd zqmann', 'Anna Zqlinski']);
  });

  test('GET /patients?clinician_id= filters by assigned clinician', async () => {
    const c1s = await walk(base, `/api/v1/patients?archived=all&clinician_id=${c1.id}`, A);
    assert.ok(c1s.length >= 5);
    assert.ok(c1s.every((p) => p.clinician_ids.includes(c1.id)));
    assert.ok(c1s.some((p) => p.id === rec.p1.id) && !c1s.some((p) => p.id === rec.p2.id));
    assert.equal(c1s.length, count(ctx.dbFile, 'patient_clinicians', `clinician_id = ${c1.id}`));
    const c2s = await walk(base, `/api/v1/patients?archived=all&clinician_id=${c2.id}&limit=1`, A);
    assert.deepEqual(ids(c2s).sort((a, b) => a - b), [rec.p2.id, rec.p3.id, rec.p5.id].sort((a, b) => a - b));
    assert.deepEqual(await walk(base, `/api/v1/patients?clinician_id=${t1.id}`, A), []);
  });

  test('a clinician sees only assigned patients: list and get (another clinician\'s patient gives 403)', async () => {
    const mine = await walk(base, '/api/v1/patients?archived=all&limit=2', c1.token);
    assert.ok(mine.length >= 5);
    assert.ok(mine.every((p) => p.clinician_ids.includes(c1.id)), 'only assigned patients in the list');
    assert.equal(mine.length, count(ctx.dbFile, 'patient_clinicians', `clinician_id = ${c1.id}`));
    assert.ok(!mine.some((p) => p.id === rec.p2.id || p.id === rec.p4.id));
    assert.ok(mine.some((p) => p.id === rec.p3.id), 'a shared patient is visible to both');

    assertError(await call(base, 'GET', `/api/v1/patients/${rec.p2.id}`, { token: c1.token }), 403, 'forbidden');
    assertError(await call(base, 'GET', `/api/v1/patients/${rec.p4.id}`, { token: c1.token }), 403, 'forbidden');
    assertStatus(await call(base, 'GET', `/api/v1/patients/${rec.p3.id}`, { token: c1.token }), 200);
    assertStatus(await call(base, 'GET', `/api/v1/patients/${rec.p2.id}`, { token: c2.token }), 200);
    assertError(await call(base, 'GET', '/api/v1/patients/999999', { token: c1.token }), 404, 'not_found');
    // the search and clinician_id filter never widen what a clinician sees
    assert.deepEqual(await walk(base, `/api/v1/patients?q=${encodeURIComponent('Obermeier')}`, c1.token), []);
    const viaC2 = await walk(base, `/api/v1/patients?archived=all&clinician_id=${c2.id}`, c1.token);
    assert.ok(viaC2.every((p) => p.clinician_ids.includes(c1.id)));
    const c2list = await walk(base, '/api/v1/patients?archived=all', c2.token);
    assert.deepEqual(ids(c2list).sort((a, b) => a - b), [rec.p2.id, rec.p3.id, rec.p5.id].sort((a, b) => a - b));
    // and a clinician cannot write another clinician's patient
    assertError(await call(base, 'PATCH', `/api/v1/patients/${rec.p2.id}`, { token: c1.token, body: { notes: 'x' } }), 403, 'forbidden');
    assertError(await call(base, 'POST', `/api/v1/patients/${rec.p2.id}/archive`, { token: c1.token }), 403, 'forbidden');
    // the device role may not read patients at all
    assertError(await call(base, 'GET', '/api/v1/patients', { token: dev.token }), 403, 'forbidden');
    assertError(await call(base, 'GET', `/api/v1/patients/${rec.p1.id}`, { token: dev.token }), 403, 'forbidden');
  });

  // ---------------------------------------------------------------------------------------- sessions
  test('POST /sessions creates a planned session, GET /sessions/{id} reads it, PATCH edits it (version checked)', async () => {
    const r = await call(base, 'POST', '/api/v1/sessions', {
      token: c1.token,
      body: { patient_id: rec.p1.id, protocol: 'passive-range-of-motion', scheduled_at: '2030-03-01T09:00:00Z', notes: 'Bring the brace.' },
    });
    assertStatus(r, 201);
    assertSession(r.body);
    assert.equal(r.body.patient_id, rec.p1.id);
    assert.equal(r.body.clinician_id, c1.id, 'defaults to the calling clinician');
    assert.equal(r.body.teleoperator_id, null);
    assert.equal(r.body.status, 'planned');
    assert.equal(r.body.scheduled_at, '2030-03-01T09:00:00.000Z');
    assert.equal(r.body.started_at, null);
    assert.equal(r.body.finished_at, null);
    assert.equal(r.body.protocol, 'passive-range-of-motion');
    assert.equal(r.body.notes, 'Bring the brace.');
    assert.equal(r.body.archived, false);
    assert.equal(r.body.version, 1);
    const g = await call(base, 'GET', `/api/v1/sessions/${r.body.id}`, { token: c1.token });
    assertStatus(g, 200);
    assert.deepEqual(g.body, r.body);

    const byAdmin = await call(base, 'POST', '/api/v1/sessions',
      { token: A, body: { patient_id: rec.p1.id, protocol: 'isometric', clinician_id: c1.id, teleoperator_id: t1.id } });
    assertStatus(byAdmin, 201);
    assert.equal(byAdmin.body.clinician_id, c1.id);
    assert.equal(byAdmin.body.teleoperator_id, t1.id);
    assert.equal(byAdmin.body.scheduled_at, null);
    assert.equal(byAdmin.body.notes, '');
    rec.teleSession = byAdmin.body;

    const p1 = await call(base, 'PATCH', `/api/v1/sessions/${r.body.id}`, {
      token: c1.token,
      body: { protocol: 'active-assisted', notes: 'Changed plan.', scheduled_at: '2030-03-02T10:30:00+01:00', teleoperator_id: t1.id, version: 1 },
    });
    assertStatus(p1, 200);
    assertSession(p1.body);
    assert.equal(p1.body.protocol, 'active-assisted');
    assert.equal(p1.body.notes, 'Changed plan.');
    assert.equal(p1.body.scheduled_at, '2030-03-02T09:30:00.000Z', 'normalised to UTC');
    assert.equal(p1.body.teleoperator_id, t1.id);
    assert.equal(p1.body.version, 2);
    assert.equal(p1.body.status, 'planned');

    const before = sql(ctx.dbFile, `SELECT * FROM therapy_sessions WHERE id = ${r.body.id}`);
    assertError(await call(base, 'PATCH', `/api/v1/sessions/${r.body.id}`, { token: c1.token, body: { protocol: 'stale', version: 1 } }),
      409, 'conflict');
    assert.equal(sql(ctx.dbFile, `SELECT * FROM therapy_sessions WHERE id = ${r.body.id}`), before);

    const p2 = await call(base, 'PATCH', `/api/v1/sessions/${r.body.id}`,
      { token: A, body: { teleoperator_id: null, scheduled_at: null, clinician_id: c2.id } });
    assertStatus(p2, 200);
    assert.equal(p2.body.teleoperator_id, null);
    assert.equal(p2.body.scheduled_at, null);
    assert.equal(p2.body.clinician_id, c2.id);
    assert.deepEqual((await call(base, 'GET', `/api/v1/sessions/${r.body.id}`, { token: A })).body, p2.body);
    assertError(await call(base, 'GET', '/api/v1/sessions/999999', { token: A }), 404, 'not_found');
    rec.s1 = p2.body;
  });

  test('session transitions: start → finish, abort from planned, abort from started; invalid ones give 409', async () => {
    const s1 = rec.s1;
    const st = await call(base, 'POST', `/api/v1/sessions/${s1.id}/start`, { token: c1.token });
    assertStatus(st, 200);
    assertSession(st.body);
    assert.equal(st.body.status, 'started');
    assert.match(st.body.started_at, ISO_MS);
    assert.equal(st.body.finished_at, null);
    assert.equal(st.body.version, s1.version + 1);
    assertError(await call(base, 'POST', `/api/v1/sessions/${s1.id}/start`, { token: c1.token }), 409, 'conflict');
    const fin = await call(base, 'POST', `/api/v1/sessions/${s1.id}/finish`, { token: c1.token });
    assertStatus(fin, 200);
    assert.equal(fin.body.status, 'finished');
    assert.equal(fin.body.started_at, st.body.started_at);
    assert.match(fin.body.finished_at, ISO_MS);
    assert.ok(fin.body.finished_at >= fin.body.started_at);
    for (const action of ['start', 'finish', 'abort'])
      assertError(await call(base, 'POST', `/api/v1/sessions/${s1.id}/${action}`, { token: c1.token }), 409, 'conflict');
    assert.equal((await call(base, 'GET', `/api/v1/sessions/${s1.id}`, { token: c1.token })).body.status, 'finished');

    const s2 = await createSession(ctx, c1.token, { patient_id: rec.p1.id });
    const badFinish = await call(base, 'POST', `/api/v1/sessions/${s2.id}/finish`, { token: c1.token });
    assertError(badFinish, 409, 'conflict');
    assert.equal(sql(ctx.dbFile, `SELECT status || '|' || version FROM therapy_sessions WHERE id = ${s2.id}`), 'planned|1');
    const ab = await call(base, 'POST', `/api/v1/sessions/${s2.id}/abort`, { token: c1.token });
    assertStatus(ab, 200);
    assert.equal(ab.body.status, 'aborted');
    assert.equal(ab.body.started_at, null);
    assert.match(ab.body.finished_at, ISO_MS);
    assertError(await call(base, 'POST', `/api/v1/sessions/${s2.id}/start`, { token: c1.token }), 409, 'conflict');
    assertError(await call(base, 'POST', `/api/v1/sessions/${s2.id}/abort`, { token: c1.token }), 409, 'conflict');

    const s3 = await createSession(ctx, c1.token, { patient_id: rec.p1.id });
    assertStatus(await call(base, 'POST', `/api/v1/sessions/${s3.id}/start`, { token: c1.token }), 200);
    const ab3 = await call(base, 'POST', `/api/v1/sessions/${s3.id}/abort`, { token: c1.token });
    assertStatus(ab3, 200);
    assert.equal(ab3.body.status, 'aborted');
    assert.match(ab3.body.started_at, ISO_MS);
    assert.match(ab3.body.finished_at, ISO_MS);

    const arc = await call(base, 'POST', `/api/v1/sessions/${s2.id}/archive`, { token: c1.token });
    assertStatus(arc, 200);
    assertSession(arc.body);
    assert.equal(arc.body.archived, true);
    assert.equal(arc.body.status, 'aborted');
    assertError(await call(base, 'POST', '/api/v1/sessions/999999/start', { token: A }), 404, 'not_found');
  });

  test('session access: a clinician cannot read or create sessions of another clinician\'s patient', async () => {
    const other = await createSession(ctx, c2.token, { patient_id: rec.p2.id });
    assertError(await call(base, 'GET', `/api/v1/sessions/${other.id}`, { token: c1.token }), 403, 'forbidden');
    assertError(await call(base, 'PATCH', `/api/v1/sessions/${other.id}`, { token: c1.token, body: { notes: 'x' } }), 403, 'forbidden');
    assertError(await call(base, 'POST', `/api/v1/sessions/${other.id}/start`, { token: c1.token }), 403, 'forbidden');
    const before = count(ctx.dbFile, 'therapy_sessions');
    assertError(await call(base, 'POST', '/api/v1/sessions', { token: c1.token, body: { patient_id: rec.p2.id, protocol: 'x' } }), 403, 'forbidden');
    assert.equal(count(ctx.dbFile, 'therapy_sessions'), before);
    const list = await walk(base, '/api/v1/sessions?limit=200', c1.token);
    assert.ok(!list.some((s) => s.id === other.id));
    assert.ok(list.length > 0);
    const visible = new Set(ids(await walk(base, '/api/v1/patients?archived=all', c1.token)));
    assert.ok(list.every((s) => visible.has(s.patient_id)), 'only sessions of visible patients');
    assertError(await call(base, 'GET', `/api/v1/patients/${rec.p2.id}/sessions`, { token: c1.token }), 403, 'forbidden');
    assertError(await call(base, 'GET', '/api/v1/sessions', { token: dev.token }), 403, 'forbidden');
    rec.otherSession = other;
  });

  test('GET /sessions filters by patient_id, status, from/to and sorts; /patients/{id}/sessions is the same list', async () => {
    const p = await patient(c1.token, { pseudonym: 'SESS-007', name: 'Sessions Patient' });
    const when = ['2031-01-20T08:00:00Z', '2031-02-01T08:00:00Z', '2031-01-10T08:00:00Z'];
    const made = [];
    for (const scheduled_at of when) made.push(await createSession(ctx, c1.token, { patient_id: p.id, scheduled_at }));
    made.push(await createSession(ctx, c1.token, { patient_id: p.id, protocol: 'unscheduled' }));
    const [jan20, feb01, jan10, unscheduled] = made;

    const byPatient = await call(base, 'GET', `/api/v1/sessions?patient_id=${p.id}`, { token: c1.token });
    assertStatus(byPatient, 200);
    byPatient.body.items.forEach(assertSession);
    assert.equal(byPatient.body.next_cursor, null);
    assert.deepEqual(ids(byPatient.body.items), ids(made).reverse(), 'default sort -created_at (newest first)');
    assert.ok(byPatient.body.items.every((s) => s.patient_id === p.id));

    const nested = await call(base, 'GET', `/api/v1/patients/${p.id}/sessions`, { token: c1.token });
    assertStatus(nested, 200);
    assert.deepEqual(nested.body, byPatient.body);
    const nestedSorted = await call(base, 'GET', `/api/v1/patients/${p.id}/sessions?sort=scheduled_at&status=planned`, { token: c1.token });
    assertStatus(nestedSorted, 200);
    const flatSorted = await call(base, 'GET', `/api/v1/sessions?patient_id=${p.id}&sort=scheduled_at&status=planned`, { token: c1.token });
    assert.deepEqual(nestedSorted.body, flatSorted.body);
    const nestedPaged = await walk(base, `/api/v1/patients/${p.id}/sessions?limit=1`, c1.token);
    assert.deepEqual(ids(nestedPaged), ids(byPatient.body.items));

    const sorted = async (sort) => ids(await walk(base, `/api/v1/sessions?patient_id=${p.id}&sort=${sort}&limit=1`, c1.token));
    // unscheduled sessions sort by created_at (now, before 2031)
    assert.deepEqual(await sorted('scheduled_at'), ids([unscheduled, jan10, jan20, feb01]));
    assert.deepEqual(await sorted('-scheduled_at'), ids([feb01, jan20, jan10, unscheduled]));
    assert.deepEqual(await sorted('created_at'), ids(made));
    assert.deepEqual(await sorted('-created_at'), ids(made).reverse());

    const range = await walk(base, `/api/v1/sessions?patient_id=${p.id}&from=2031-01-15T00:00:00Z&to=2031-01-25T00:00:00Z`, c1.token);
    assert.deepEqual(ids(range), [jan20.id]);
    const from = await walk(base, `/api/v1/sessions?patient_id=${p.id}&from=2031-01-01T00:00:00Z&sort=scheduled_at`, c1.token);
    assert.deepEqual(ids(from), ids([jan10, jan20, feb01]));
    const soon = encodeURIComponent(new Date(Date.now() + 86400e3).toISOString());
    const to = await walk(base, `/api/v1/sessions?patient_id=${p.id}&to=${soon}`, c1.token);
    assert.deepEqual(ids(to), [unscheduled.id], 'to= falls back to created_at for unscheduled sessions');

    assertStatus(await call(base, 'POST', `/api/v1/sessions/${jan10.id}/start`, { token: c1.token }), 200);
    assertStatus(await call(base, 'POST', `/api/v1/sessions/${jan20.id}/abort`, { token: c1.token }), 200);
    const st = async (status) => ids(await walk(base, `/api/v1/sessions?patient_id=${p.id}&status=${status}`, c1.token));
    assert.deepEqual(await st('started'), [jan10.id]);
    assert.deepEqual(await st('aborted'), [jan20.id]);
    assert.deepEqual((await st('planned')).sort((a, b) => a - b), [feb01.id, unscheduled.id].sort((a, b) => a - b));
    assert.deepEqual(await st('finished'), []);
    assert.deepEqual(ids(await walk(base, `/api/v1/patients/${p.id}/sessions?status=started`, c1.token)), [jan10.id]);

    const all = await walk(base, '/api/v1/sessions?limit=2', A);
    assertNoDuplicates(ids(all), 'session pages');
    // archived sessions may be left out of the default list (as for patients); every other session is listed
    const liveIds = sql(ctx.dbFile, 'SELECT id FROM therapy_sessions WHERE archived = 0 ORDER BY id').split('\n').map(Number);
    assert.deepEqual(ids(all).filter((id) => liveIds.includes(id)).sort((a, b) => a - b), liveIds);
    const finished = await walk(base, '/api/v1/sessions?status=finished', A);
    assert.ok(finished.length >= 1 && finished.every((s) => s.status === 'finished'));
    assertError(await call(base, 'GET', '/api/v1/patients/999999/sessions', { token: A }), 404, 'not_found');
  });

  test('a teleoperator reads the patients and sessions they operate, and cannot write patients', async () => {
    // rec.teleSession (patient p1) has teleoperator t1
    const pts = await walk(base, '/api/v1/patients?archived=all', t1.token);
    assert.deepEqual(ids(pts), [rec.p1.id], 'only patients of sessions they operate');
    const g = await call(base, 'GET', `/api/v1/patients/${rec.p1.id}`, { token: t1.token });
    assertStatus(g, 200);
    assert.equal(g.body.pseudonym, rec.p1.pseudonym);
    assertError(await call(base, 'GET', `/api/v1/patients/${rec.p2.id}`, { token: t1.token }), 403, 'forbidden');

    const before = sql(ctx.dbFile, `SELECT name, notes, version, archived FROM patients WHERE id = ${rec.p1.id}`);
    assertError(await call(base, 'PATCH', `/api/v1/patients/${rec.p1.id}`, { token: t1.token, body: { notes: 'teleop edit' } }), 403, 'forbidden');
    assertError(await call(base, 'POST', `/api/v1/patients/${rec.p1.id}/archive`, { token: t1.token }), 403, 'forbidden');
    const nPatients = count(ctx.dbFile, 'patients');
    assertError(await call(base, 'POST', '/api/v1/patients', { token: t1.token, body: patientBody() }), 403, 'forbidden');
    assert.equal(sql(ctx.dbFile, `SELECT name, notes, version, archived FROM patients WHERE id = ${rec.p1.id}`), before);
    assert.equal(count(ctx.dbFile, 'patients'), nPatients);

    const sess = await walk(base, '/api/v1/sessions', t1.token);
    assert.ok(sess.length >= 1 && sess.every((s) => s.teleoperator_id === t1.id), 'only sessions they operate');
    assert.ok(sess.some((s) => s.id === rec.teleSession.id));
    assertStatus(await call(base, 'GET', `/api/v1/sessions/${rec.teleSession.id}`, { token: t1.token }), 200);
    assertError(await call(base, 'GET', `/api/v1/sessions/${rec.otherSession.id}`, { token: t1.token }), 403, 'forbidden');
    // teleoperators run sessions but do not plan them
    const nSessions = count(ctx.dbFile, 'therapy_sessions');
    assertError(await call(base, 'POST', '/api/v1/sessions', { token: t1.token, body: { patient_id: rec.p1.id, protocol: 'x' } }), 403, 'forbidden');
    assert.equal(count(ctx.dbFile, 'therapy_sessions'), nSessions);
    assertError(await call(base, 'PATCH', `/api/v1/sessions/${rec.teleSession.id}`, { token: t1.token, body: { notes: 'x' } }), 403, 'forbidden');
    const st = await call(base, 'POST', `/api/v1/sessions/${rec.teleSession.id}/start`, { token: t1.token });
    assertStatus(st, 200);
    assert.equal(st.body.status, 'started');
    const fin = await call(base, 'POST', `/api/v1/sessions/${rec.teleSession.id}/finish`, { token: t1.token });
    assertStatus(fin, 200);
    assert.equal(fin.body.status, 'finished');
  });

  test('POST /sessions/{id}/archive archives a session', async () => {
    const s = await createSession(ctx, A, { patient_id: rec.p4.id });
    const r = await call(base, 'POST', `/api/v1/sessions/${s.id}/archive`, { token: A });
    assertStatus(r, 200);
    assert.equal(r.body.archived, true);
    assert.equal(r.body.status, 'planned');
    assert.equal(r.body.version, 2);
    assert.equal((await call(base, 'GET', `/api/v1/sessions/${s.id}`, { token: A })).body.archived, true);
  });

  // ------------------------------------------------------------------------------------------- audit
  test('GET /audit lists what was done, newest first, with patients referred to by pseudonym only', async () => {
    const entries = await walk(base, '/api/v1/audit?limit=200', A);
    assert.ok(entries.length > 50);
    entries.forEach((e) => assert.deepEqual(keys(e), AUDIT_KEYS));
    const entryIds = ids(entries);
    assertNoDuplicates(entryIds, 'audit pages');
    assert.deepEqual(entryIds, [...entryIds].sort((a, b) => b - a), 'newest first');
    assert.equal(entries.length, count(ctx.dbFile, 'audit_log'));
    for (const e of entries) assert.match(e.at, ISO_MS);

    const actions = new Set(entries.map((e) => e.action));
    for (const a of ['user.create', 'user.update', 'user.password_reset', 'user.password_change', 'auth.login', 'auth.login_failed',
      'auth.logout', 'service_token.create', 'service_token.revoke', 'patient.create', 'patient.update', 'patient.archive',
      'patient.unarchive', 'session.create', 'session.update', 'session.start', 'session.finish', 'session.abort', 'session.archive'])
      assert.ok(actions.has(a), `an audit entry for ${a}`);

    const created = entries.filter((e) => e.action === 'patient.create' && e.target_id === rec.p1.id);
    assert.equal(created.length, 1);
    assert.equal(created[0].target_type, 'patient');
    assert.equal(created[0].target_ref, 'ALPHA-001');
    assert.equal(created[0].actor_id, ctx.adminId);
    assert.equal(created[0].actor_username, 'admin');
    assert.equal(created[0].changes.name?.changed, true, 'the name is recorded as changed, without its value');
    assert.deepEqual(created[0].changes.name, { changed: true });

    const filtered = await walk(base, `/api/v1/audit?action=patient.create&target_type=patient&target_id=${rec.p1.id}`, A);
    assert.deepEqual(ids(filtered), ids(created));
    const byC1 = await walk(base, `/api/v1/audit?actor_id=${c1.id}&limit=5`, A);
    assert.ok(byC1.length > 0 && byC1.every((e) => e.actor_id === c1.id && e.actor_username === 'clin.one'));
    const updates = entries.filter((e) => e.action === 'patient.update' && e.target_id === rec.p5.id);
    assert.ok(updates.some((e) => e.changes.name && e.changes.name.changed === true && !('to' in e.changes.name)));
    assert.ok(updates.some((e) => e.changes.pseudonym && e.changes.pseudonym.to === 'ECHO-005b'), 'pseudonym changes keep their values');
    const arch = entries.find((e) => e.action === 'patient.archive' && e.target_id === rec.p6.id);
    assert.ok(arch && arch.target_ref === 'FOXTROT-006');
    const pseudonyms = new Set((await walk(base, '/api/v1/patients?archived=all&limit=200', A)).map((p) => p.pseudonym));
    pseudonyms.add('ECHO-005'); // renamed later; older entries keep the pseudonym of their time
    for (const e of entries.filter((x) => x.target_type === 'patient' || x.target_type === 'session'))
      assert.ok(pseudonyms.has(e.target_ref), `${e.action} #${e.id} refers to a patient by pseudonym, got ${JSON.stringify(e.target_ref)}`);
    const sessStart = entries.find((e) => e.action === 'session.start' && e.target_id === rec.s1.id);
    assert.equal(sessStart.target_ref, 'ALPHA-001');

    const from = entries[entries.length - 1].at;
    const since = await walk(base, `/api/v1/audit?from=${encodeURIComponent(from)}&limit=200`, A);
    assert.equal(since.length, entries.length);
    assert.deepEqual(await walk(base, '/api/v1/audit?to=2000-01-01T00:00:00Z', A), []);
  });

  test('the audit log never contains patient names, dates of birth or notes', async () => {
    const r = await call(base, 'GET', '/api/v1/audit?limit=200', { token: A });
    const entries = await walk(base, '/api/v1/audit?limit=200', A);
    const json = JSON.stringify(entries);
    const dbDump = sql(ctx.dbFile, 'SELECT * FROM audit_log');
    assert.ok(personal.length > 10);
    for (const secret of new Set(personal)) {
      assert.ok(!json.includes(secret), `audit JSON contains ${JSON.stringify(secret)}`);
      assert.ok(!r.text.includes(secret), `audit response text contains ${JSON.stringify(secret)}`);
      assert.ok(!dbDump.includes(secret), `audit_log table contains ${JSON.stringify(secret)}`);
    }
    // session notes are free text too
    assert.ok(!json.includes('Bring the brace.') && !json.includes('Changed plan.'));
  });

  test('GET /audit is admin only', async () => {
    for (const who of [c1, c2, t1, dev]) assertError(await call(base, 'GET', '/api/v1/audit', { token: who.token }), 403, 'forbidden');
  });

  test('the database refuses UPDATE and DELETE on audit_log', async () => {
    const n = count(ctx.dbFile, 'audit_log');
    const del = sqlTry(ctx.dbFile, 'DELETE FROM audit_log');
    assert.notEqual(del.status, 0, 'DELETE must fail');
    assert.match(del.stderr, /append-only/);
    const upd = sqlTry(ctx.dbFile, "UPDATE audit_log SET action = 'tampered', target_ref = 'x'");
    assert.notEqual(upd.status, 0, 'UPDATE must fail');
    assert.match(upd.stderr, /append-only/);
    const one = sqlTry(ctx.dbFile, 'DELETE FROM audit_log WHERE id = (SELECT MAX(id) FROM audit_log)');
    assert.notEqual(one.status, 0, 'DELETE of one row must fail');
    assert.equal(count(ctx.dbFile, 'audit_log'), n);
    assert.equal(count(ctx.dbFile, 'audit_log', "action = 'tampered'"), 0);
    // and the server still appends
    assertStatus(await call(base, 'PATCH', `/api/v1/patients/${rec.p4.id}`, { token: A, body: { notes: 'after tamper attempt' } }), 200);
    personal.push('after tamper attempt');
    assert.equal(count(ctx.dbFile, 'audit_log'), n + 1);
  });

  test('no request answered with a 5xx', () => {
    assert.deepEqual(serverErrors, []);
  });
});

// A small separate check: uniq() values are valid pseudonyms (guards the fixtures themselves).
test('fixture pseudonyms are valid', () => {
  for (let i = 0; i < 5; i++) assert.match(uniq('PT'), /^[A-Za-z0-9_-]{1,32}$/);
});
