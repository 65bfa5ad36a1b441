// Bad input against the real server: every rejected request must get the right 4xx with a JSON error body
// {error:{code,message,field?}} and the security headers, and a database snapshot (row counts of every
// table plus the content of users, patients, assignments and sessions) taken before and after must be equal.
// Also: valid-but-nasty input (SQL metacharacters, unicode) is stored and returned byte for byte.
import { test, describe, before, after } from 'node:test';
import assert from 'node:assert/strict';
import { login } from '../support/server.mjs';
import {
  bootServer, shutdown, call, raw, serverErrors, assertError, assertErrorShape, assertStatus, assertSecurityHeaders, header,
  userWithToken, createPatient, createSession, patientBody, uniq, sql, count, snapshot, tableNames, storedHex, hexOf, sleep,
} from './lib/fixtures.mjs';

const MiB = 1024 * 1024;
const NON_OBJECT = ['malformed_json', 'invalid_field']; // a JSON value that is not an object
const b64url = (s) => Buffer.from(s, 'utf8').toString('base64url');
const tomorrow = () => new Date(Date.now() + 2 * 86400e3).toISOString().slice(0, 10);

// Byte sequences that are not UTF-8: stray continuation, 0xFF, overlong '/', truncated 3-byte, UTF-16 surrogate.
const INVALID_UTF8 = [[0x80], [0xff], [0xc0, 0xaf], [0xe2, 0x82], [0xed, 0xa0, 0x80], [0xf8, 0x88, 0x80, 0x80, 0x80]];

/** JSON of `body` with the string value of `field` replaced by bytes that are not valid UTF-8. */
function withBadBytes(body, field, bytes) {
  const marker = 'XXBADBYTESXX';
  const [pre, post] = JSON.stringify({ ...body, [field]: marker }).split(marker);
  return Buffer.concat([Buffer.from(`${pre}ab`), Buffer.from(bytes), Buffer.from(`cd${post}`)]);
}

describe('bad input is refused with the right 4xx and changes nothing', () => {
  let ctx;
  let base;
  let A;
  let c1, c2, t1;
  let PA, PB, SA; // PA assigned to c1, PB to c2; SA a session of PA

  before(async () => {
    ctx = await bootServer();
    base = ctx.base;
    A = ctx.adminToken;
    [c1, c2, t1] = await Promise.all([
      userWithToken(ctx, { username: 'bad.clin1', role: 'clinician' }),
      userWithToken(ctx, { username: 'bad.clin2', role: 'clinician' }),
      userWithToken(ctx, { username: 'bad.tele1', role: 'teleoperator' }),
    ]);
    PA = await createPatient(ctx, A, { pseudonym: 'BAD-A', name: 'Patient Alpha', clinician_ids: [c1.id] });
    PB = await createPatient(ctx, A, { pseudonym: 'BAD-B', name: 'Patient Bravo', clinician_ids: [c2.id] });
    SA = await createSession(ctx, A, { patient_id: PA.id, teleoperator_id: t1.id });
  });

  after(async () => { await shutdown(ctx); });

  /** Runs the request, checks the error, and checks that the database is exactly as before. */
  async function rejected(send, status, code, field) {
    const before = snapshot(ctx.dbFile);
    const res = await send();
    assertError(res, status, code, field);
    assert.equal(snapshot(ctx.dbFile), before, 'a refused request must not change the database');
    return res;
  }
  const json = (method, url, body, token) => () => call(base, method, url, { token, body });
  const bytes = (method, url, payload, token, contentType = 'application/json') => () =>
    call(base, method, url, { token, raw: payload, headers: contentType ? { 'Content-Type': contentType } : {} });

  // The five JSON-body endpoints, each with a valid body and the cases that apply to all of them.
  const endpoints = () => [
    { name: 'POST /patients', method: 'POST', url: '/api/v1/patients', token: A, valid: () => patientBody(),
      required: ['pseudonym', 'name', 'date_of_birth', 'sex', 'affected_side'], text: 'name', max: 200 },
    { name: 'PATCH /patients/{id}', method: 'PATCH', url: `/api/v1/patients/${PA.id}`, token: A, valid: () => ({ name: 'Patched Name' }),
      required: [], text: 'name', max: 200 },
    { name: 'POST /users', method: 'POST', url: '/api/v1/users', token: A,
      valid: () => ({ username: uniq('u').toLowerCase(), password: 'valid-password-1', role: 'clinician', display_name: 'Some One' }),
      required: ['username', 'password', 'role'], text: 'display_name', max: 200 },
    { name: 'POST /sessions', method: 'POST', url: '/api/v1/sessions', token: A, valid: () => ({ patient_id: PA.id, protocol: 'passive-rom' }),
      required: ['patient_id', 'protocol'], text: 'protocol', max: 100 },
    { name: 'POST /auth/login', method: 'POST', url: '/api/v1/auth/login', token: undefined,
      valid: () => ({ username: 'admin', password: ctx.server.adminPassword }), required: ['username', 'password'], text: 'username', max: 64 },
  ];

  describe('malformed bodies on every JSON endpoint', () => {
    for (const ep of [
      'POST /patients', 'PATCH /patients/{id}', 'POST /users', 'POST /sessions', 'POST /auth/login',
    ]) {
      const get = () => endpoints().find((e) => e.name === ep);

      test(`${ep}: malformed JSON, trailing garbage and an empty body → 400 malformed_json`, async () => {
        const e = get();
        await rejected(bytes(e.method, e.url, '{"a":', e.token), 400, 'malformed_json');
        await rejected(bytes(e.method, e.url, `${JSON.stringify(e.valid())} x`, e.token), 400, 'malformed_json');
        await rejected(bytes(e.method, e.url, `${JSON.stringify(e.valid())}{}`, e.token), 400, 'malformed_json');
        await rejected(bytes(e.method, e.url, "{'name': 'single quotes'}", e.token), 400, 'malformed_json');
        await rejected(bytes(e.method, e.url, '{"name": "unterminated}', e.token), 400, 'malformed_json');
        await rejected(bytes(e.method, e.url, '', e.token), 400, 'malformed_json');
      });

      test(`${ep}: a JSON array or scalar instead of an object → 400`, async () => {
        const e = get();
        for (const body of [JSON.stringify([e.valid()]), '[]', '"text"', '42', 'null', 'true'])
          await rejected(bytes(e.method, e.url, body, e.token), 400, NON_OBJECT);
      });

      test(`${ep}: unknown fields → 400 unknown_field naming the field`, async () => {
        const e = get();
        await rejected(json(e.method, e.url, { ...e.valid(), unexpected_field: 1 }, e.token), 400, 'unknown_field', 'unexpected_field');
        const privileged = { 'POST /patients': 'id', 'PATCH /patients/{id}': 'created_at', 'POST /users': 'disabled',
          'POST /sessions': 'status', 'POST /auth/login': 'role' }[ep];
        await rejected(json(e.method, e.url, { ...e.valid(), [privileged]: 'admin' }, e.token), 400, 'unknown_field', privileged);
        await rejected(json(e.method, e.url, { ...e.valid(), '': 1 }, e.token), 400, 'unknown_field');
      });

      if (ep !== 'PATCH /patients/{id}') test(`${ep}: missing required fields → 400 missing_field naming the field`, async () => {
        const e = get();
        for (const f of e.required) {
          const body = e.valid();
          delete body[f];
          await rejected(json(e.method, e.url, body, e.token), 400, 'missing_field', f);
        }
        await rejected(json(e.method, e.url, {}, e.token), 400, 'missing_field');
      });

      test(`${ep}: a body over 1 MiB → 413 body_too_large`, async () => {
        const e = get();
        const big = JSON.stringify({ ...e.valid(), [e.text]: 'a'.repeat(2 * MiB) });
        const headers = { 'Content-Type': 'application/json', ...(e.token ? { Authorization: `Bearer ${e.token}` } : {}) };
        await rejected(() => raw(base, { method: e.method, path: e.url, headers, body: big }), 413, 'body_too_large');
        await rejected(() => raw(base, { method: e.method, path: e.url, headers, body: big, chunked: true }), 413, 'body_too_large');
        assertStatus(await call(base, 'GET', '/api/v1/health'), 200, 'the server still answers');
      });

      test(`${ep}: a JSON body sent as text/plain, form data or without Content-Type → 415 unsupported_media_type`, async () => {
        const e = get();
        const body = JSON.stringify(e.valid());
        await rejected(bytes(e.method, e.url, body, e.token, 'text/plain'), 415, 'unsupported_media_type');
        await rejected(bytes(e.method, e.url, body, e.token, 'text/plain; charset=utf-8'), 415, 'unsupported_media_type');
        await rejected(bytes(e.method, e.url, 'name=x', e.token, 'application/x-www-form-urlencoded'), 415, 'unsupported_media_type');
        await rejected(bytes(e.method, e.url, body, e.token, 'application/jsonp'), 415, 'unsupported_media_type');
        const headers = e.token ? { Authorization: `Bearer ${e.token}` } : {};
        await rejected(() => raw(base, { method: e.method, path: e.url, headers, body }), 415, 'unsupported_media_type');
      });

      test(`${ep}: invalid UTF-8 bytes in a string → 400 invalid_field`, async () => {
        const e = get();
        for (const b of INVALID_UTF8) await rejected(bytes(e.method, e.url, withBadBytes(e.valid(), e.text, b), e.token), 400, 'invalid_field');
      });

      test(`${ep}: a NUL character, other control characters or a lone surrogate in a string → 400`, async () => {
        const e = get();
        await rejected(json(e.method, e.url, { ...e.valid(), [e.text]: 'abc\u0000def' }, e.token), 400, 'invalid_field', e.text);
        await rejected(json(e.method, e.url, { ...e.valid(), [e.text]: '\u0000' }, e.token), 400, 'invalid_field', e.text);
        // a raw NUL byte inside a JSON string is not even JSON
        const rawNul = JSON.stringify({ ...e.valid(), [e.text]: 'abXXcd' }).replace('XX', '\u0000');
        await rejected(bytes(e.method, e.url, rawNul, e.token), 400, ['malformed_json', 'invalid_field']);
        // an escaped unpaired surrogate cannot be represented in UTF-8
        const lone = JSON.stringify({ ...e.valid(), [e.text]: 'abXXcd' }).replace('XX', '\\ud800');
        await rejected(bytes(e.method, e.url, lone, e.token), 400, ['malformed_json', 'invalid_field']);
      });

      test(`${ep}: a string over its length limit → 400 invalid_field`, async () => {
        const e = get();
        await rejected(json(e.method, e.url, { ...e.valid(), [e.text]: 'x'.repeat(e.max + 1) }, e.token), 400, 'invalid_field', e.text);
        await rejected(json(e.method, e.url, { ...e.valid(), [e.text]: '界'.repeat(e.max + 1) }, e.token), 400, 'invalid_field', e.text);
        await rejected(json(e.method, e.url, { ...e.valid(), [e.text]: 'x'.repeat(100000) }, e.token), 400, 'invalid_field', e.text);
      });
    }
  });

  // ---------------------------------------------------------------------------------------- patients
  const patientCases = () => [
    // wrong types
    ['name is a number', { name: 42 }, 'name'],
    ['name is an array', { name: ['Ann'] }, 'name'],
    ['name is an object', { name: { first: 'Ann' } }, 'name'],
    ['name is null', { name: null }, 'name'],
    ['pseudonym is a number', { pseudonym: 123 }, 'pseudonym'],
    ['date_of_birth is a number', { date_of_birth: 19600501 }, 'date_of_birth'],
    ['sex is a boolean', { sex: true }, 'sex'],
    ['affected_side is null', { affected_side: null }, 'affected_side'],
    ['clinician_ids is a string', { clinician_ids: '3' }, 'clinician_ids'],
    ['clinician_ids holds a string', { clinician_ids: ['3'] }, 'clinician_ids'],
    ['clinician_ids holds 0', { clinician_ids: [0] }, 'clinician_ids'],
    ['clinician_ids holds a negative id', { clinician_ids: [-1] }, 'clinician_ids'],
    ['clinician_ids holds a fraction', { clinician_ids: [1.5] }, 'clinician_ids'],
    ['clinician_ids holds null', { clinician_ids: [null] }, 'clinician_ids'],
    ['clinician_ids is an object', { clinician_ids: { 0: 1 } }, 'clinician_ids'],
    ['diagnosis is a string', { diagnosis: 'none' }, 'diagnosis'],
    ['diagnosis is an array', { diagnosis: [] }, 'diagnosis'],
    ['diagnosis.tendon is a number', { diagnosis: { tendon: 7 } }, 'diagnosis.tendon'],
    ['diagnosis.surgery_date is a number', { diagnosis: { surgery_date: 20230101 } }, 'diagnosis.surgery_date'],
    ['notes is a number', { notes: 5 }, 'notes'],
    ['notes is null', { notes: null }, 'notes'],
    // values
    ['empty name', { name: '' }, 'name'],
    ['pseudonym too long', { pseudonym: 'P'.repeat(33) }, 'pseudonym'],
    ['empty pseudonym', { pseudonym: '' }, 'pseudonym'],
    ['pseudonym with a space', { pseudonym: 'has space' }, 'pseudonym'],
    ['pseudonym with a slash', { pseudonym: 'a/b' }, 'pseudonym'],
    ['pseudonym with SQL', { pseudonym: "x';DROP--" }, 'pseudonym'],
    ['pseudonym with non-ASCII', { pseudonym: 'Müller' }, 'pseudonym'],
    ['notes too long', { notes: 'n'.repeat(10001) }, 'notes'],
    ['date_of_birth 2023-02-29 (not a leap year)', { date_of_birth: '2023-02-29' }, 'date_of_birth'],
    ['date_of_birth in the future (2099)', { date_of_birth: '2099-01-01' }, 'date_of_birth'],
    ['date_of_birth the day after tomorrow', { date_of_birth: tomorrow() }, 'date_of_birth'],
    ['date_of_birth before 1900', { date_of_birth: '1899-12-31' }, 'date_of_birth'],
    ['date_of_birth month 13', { date_of_birth: '2023-13-01' }, 'date_of_birth'],
    ['date_of_birth month 00', { date_of_birth: '2023-00-10' }, 'date_of_birth'],
    ['date_of_birth April 31', { date_of_birth: '1970-04-31' }, 'date_of_birth'],
    ['date_of_birth without zero padding', { date_of_birth: '1960-5-1' }, 'date_of_birth'],
    ['date_of_birth in German notation', { date_of_birth: '01.05.1960' }, 'date_of_birth'],
    ['date_of_birth with a time', { date_of_birth: '1960-05-01T00:00:00Z' }, 'date_of_birth'],
    ['date_of_birth empty', { date_of_birth: '' }, 'date_of_birth'],
    ['date_of_birth text', { date_of_birth: 'yesterday' }, 'date_of_birth'],
    ['surgery_date 2023-02-30', { diagnosis: { surgery_date: '2023-02-30' } }, 'diagnosis.surgery_date'],
    ['surgery_date text', { diagnosis: { surgery_date: 'last week' } }, 'diagnosis.surgery_date'],
    ['sex f', { sex: 'f' }, 'sex'],
    ['sex in upper case', { sex: 'FEMALE' }, 'sex'],
    ['sex with a trailing space', { sex: 'female ' }, 'sex'],
    ['affected_side up', { affected_side: 'up' }, 'affected_side'],
    ['diagnosis.tendon biceps', { diagnosis: { tendon: 'biceps' } }, 'diagnosis.tendon'],
    ['diagnosis.condition torn', { diagnosis: { condition: 'torn' } }, 'diagnosis.condition'],
    ['clinician_ids with a teleoperator', () => ({ clinician_ids: [t1.id] }), 'clinician_ids'],
    ['clinician_ids with the admin', () => ({ clinician_ids: [ctx.adminId] }), 'clinician_ids'],
    ['clinician_ids with an unknown id', { clinician_ids: [999999] }, 'clinician_ids'],
    ['clinician_ids with too many ids', { clinician_ids: Array.from({ length: 1000 }, (_, i) => i + 1) }, 'clinician_ids'],
  ];

  describe('POST /patients: wrong types and invalid values', () => {
    for (const [label, patch, field] of patientCases()) {
      test(`${label} → 400 invalid_field (${field})`, async () => {
        const p = typeof patch === 'function' ? patch() : patch;
        await rejected(json('POST', '/api/v1/patients', patientBody(p), A), 400, 'invalid_field', field);
      });
    }
    test('an unknown field inside diagnosis → 400 unknown_field diagnosis.grade', async () => {
      await rejected(json('POST', '/api/v1/patients', patientBody({ diagnosis: { tendon: 'none', grade: 3 } }), A),
        400, 'unknown_field', 'diagnosis.grade');
    });
    test('a duplicate pseudonym → 409 conflict', async () => {
      await rejected(json('POST', '/api/v1/patients', patientBody({ pseudonym: PA.pseudonym }), A), 409, 'conflict');
    });
    test('POST /patients with a query parameter → 400 invalid_query', async () => {
      await rejected(json('POST', '/api/v1/patients?dry_run=1', patientBody(), A), 400, 'invalid_query', 'dry_run');
    });
    test('the boundaries are accepted: 200-character name, 32-character pseudonym, 10000-character notes', async () => {
      const body = patientBody({ name: 'N'.repeat(200), pseudonym: 'Q'.repeat(32), notes: 'n'.repeat(10000), date_of_birth: '1900-01-02' });
      const r = await call(base, 'POST', '/api/v1/patients', { token: A, body });
      assertStatus(r, 201);
      assert.equal(r.body.name, body.name);
      assert.equal(r.body.notes.length, 10000);
      const emoji = await call(base, 'POST', '/api/v1/patients', { token: A, body: patientBody({ name: '😀'.repeat(200) }) });
      assertStatus(emoji, 201, '200 emoji are 200 characters (800 bytes)');
      assert.equal(emoji.body.name, '😀'.repeat(200));
      await rejected(json('POST', '/api/v1/patients', patientBody({ name: '😀'.repeat(201) }), A), 400, 'invalid_field', 'name');
    });
  });

  describe('PATCH /patients/{id}: wrong types and invalid values leave the record alone', () => {
    for (const [label, patch, field] of patientCases()) {
      test(`${label} → 400 invalid_field (${field})`, async () => {
        const p = typeof patch === 'function' ? patch() : patch;
        await rejected(json('PATCH', `/api/v1/patients/${PA.id}`, p, A), 400, 'invalid_field', field);
      });
    }
    test('version of the wrong type or out of range → 400 invalid_field version', async () => {
      for (const version of ['1', 0, -1, 1.5, null, true])
        await rejected(json('PATCH', `/api/v1/patients/${PA.id}`, { name: 'New Name', version }, A), 400, 'invalid_field', 'version');
    });
    test('read-only fields and unknown nested fields → 400 unknown_field', async () => {
      for (const f of ['id', 'created_at', 'updated_at', 'archived'])
        await rejected(json('PATCH', `/api/v1/patients/${PA.id}`, { [f]: f === 'archived' ? true : 1 }, A), 400, 'unknown_field', f);
      await rejected(json('PATCH', `/api/v1/patients/${PA.id}`, { diagnosis: { tendon: 'none', side: 'left' } }, A),
        400, 'unknown_field', 'diagnosis.side');
    });
    test('a stale version → 409 conflict; a taken pseudonym → 409 conflict', async () => {
      const cur = (await call(base, 'GET', `/api/v1/patients/${PA.id}`, { token: A })).body;
      await rejected(json('PATCH', `/api/v1/patients/${PA.id}`, { name: 'Lost Update', version: cur.version + 1 }, A), 409, 'conflict');
      await rejected(json('PATCH', `/api/v1/patients/${PA.id}`, { pseudonym: PB.pseudonym }, A), 409, 'conflict');
    });
    test('a valid field next to an invalid one is not applied', async () => {
      await rejected(json('PATCH', `/api/v1/patients/${PA.id}`, { name: 'Half Applied', date_of_birth: '2023-02-29' }, A),
        400, 'invalid_field', 'date_of_birth');
      await rejected(json('PATCH', `/api/v1/patients/${PA.id}`, { notes: 'Half Applied', bogus: 1 }, A), 400, 'unknown_field', 'bogus');
    });
    test('an unknown patient id → 404 not_found', async () => {
      await rejected(json('PATCH', '/api/v1/patients/999999', { name: 'Nobody' }, A), 404, 'not_found');
    });
  });

  // ------------------------------------------------------------------------------------------- users
  describe('POST /users: wrong types and invalid values', () => {
    const valid = () => ({ username: uniq('u').toLowerCase(), password: 'valid-password-1', role: 'clinician' });
    const cases = [
      ['username is a number', { username: 5 }, 'username'],
      ['password is a number', { password: 1234567890 }, 'password'],
      ['role is an array', { role: ['admin'] }, 'role'],
      ['display_name is a number', { display_name: 5 }, 'display_name'],
      ['display_name is null', { display_name: null }, 'display_name'],
      ['username in upper case', { username: 'Alice' }, 'username'],
      ['username too short', { username: 'ab' }, 'username'],
      ['username too long', { username: 'a'.repeat(65) }, 'username'],
      ['username with a space', { username: 'al ice' }, 'username'],
      ['username with SQL', { username: "bob'; drop table users;--" }, 'username'],
      ['username with non-ASCII', { username: 'jürgen' }, 'username'],
      ['password of 9 characters', { password: '123456789' }, 'password'],
      ['password of 1025 characters', { password: 'p'.repeat(1025) }, 'password'],
      ['role root', { role: 'root' }, 'role'],
      ['role in upper case', { role: 'Admin' }, 'role'],
    ];
    for (const [label, patch, field] of cases) {
      test(`${label} → 400 invalid_field (${field})`, async () => {
        await rejected(json('POST', '/api/v1/users', { ...valid(), ...patch }, A), 400, 'invalid_field', field);
      });
    }
    test('a duplicate username → 409 conflict', async () => {
      await rejected(json('POST', '/api/v1/users', { ...valid(), username: 'bad.clin1' }, A), 409, 'conflict');
    });
  });

  describe('PATCH /users/{id} and POST /users/{id}/password: invalid values', () => {
    test('wrong types, unknown fields and bad values → 400', async () => {
      await rejected(json('PATCH', `/api/v1/users/${c1.id}`, { disabled: 'yes' }, A), 400, 'invalid_field', 'disabled');
      await rejected(json('PATCH', `/api/v1/users/${c1.id}`, { role: 'superuser' }, A), 400, 'invalid_field', 'role');
      await rejected(json('PATCH', `/api/v1/users/${c1.id}`, { display_name: 'x'.repeat(201) }, A), 400, 'invalid_field', 'display_name');
      await rejected(json('PATCH', `/api/v1/users/${c1.id}`, { username: 'renamed' }, A), 400, 'unknown_field', 'username');
      await rejected(json('PATCH', `/api/v1/users/${c1.id}`, { password: 'new-password-1' }, A), 400, 'unknown_field', 'password');
      await rejected(bytes('PATCH', `/api/v1/users/${c1.id}`, '{"a":', A), 400, 'malformed_json');
      await rejected(json('POST', `/api/v1/users/${c1.id}/password`, { new_password: 'short' }, A), 400, 'invalid_field', 'new_password');
      await rejected(json('POST', `/api/v1/users/${c1.id}/password`, {}, A), 400, 'missing_field', 'new_password');
      await rejected(json('POST', `/api/v1/users/${c1.id}/password`, { new_password: 'long-enough-pw', old: 1 }, A), 400, 'unknown_field', 'old');
      await rejected(json('POST', '/api/v1/auth/password', { current_password: c1.password, new_password: 'short' }, c1.token),
        400, 'invalid_field', 'new_password');
      await rejected(json('POST', '/api/v1/auth/password', { new_password: 'long-enough-pw' }, c1.token), 400, 'missing_field', 'current_password');
      assertStatus(await call(base, 'GET', '/api/v1/auth/me', { token: c1.token }), 200, 'the clinician is still logged in');
    });
  });

  // ---------------------------------------------------------------------------------------- sessions
  describe('POST /sessions and PATCH /sessions/{id}: wrong types and invalid values', () => {
    const valid = () => ({ patient_id: PA.id, protocol: 'passive-rom' });
    const cases = () => [
      ['patient_id is a string', () => ({ patient_id: String(PA.id) }), 'patient_id', 'post only'],
      ['patient_id is a fraction', { patient_id: 1.5 }, 'patient_id', 'post only'],
      ['patient_id is 0', { patient_id: 0 }, 'patient_id', 'post only'],
      ['patient_id is negative', { patient_id: -3 }, 'patient_id', 'post only'],
      ['patient_id is huge', { patient_id: 1e300 }, 'patient_id', 'post only'],
      ['protocol is a number', { protocol: 5 }, 'protocol'],
      ['protocol is empty', { protocol: '' }, 'protocol'],
      ['notes too long', { notes: 'n'.repeat(10001) }, 'notes'],
      ['notes is a number', { notes: 5 }, 'notes'],
      ['scheduled_at is a number', { scheduled_at: 5 }, 'scheduled_at'],
      ['scheduled_at is text', { scheduled_at: 'tomorrow' }, 'scheduled_at'],
      ['scheduled_at on February 30', { scheduled_at: '2030-02-30T09:00:00Z' }, 'scheduled_at'],
      ['scheduled_at without a zone', { scheduled_at: '2030-01-01T09:00:00' }, 'scheduled_at'],
      ['scheduled_at a date only', { scheduled_at: '2030-01-01' }, 'scheduled_at'],
      ['scheduled_at at 25:00', { scheduled_at: '2030-01-01T25:00:00Z' }, 'scheduled_at'],
      ['teleoperator_id is a string', { teleoperator_id: 'x' }, 'teleoperator_id'],
      ['teleoperator_id of a clinician', () => ({ teleoperator_id: c1.id }), 'teleoperator_id'],
      ['teleoperator_id unknown', { teleoperator_id: 999999 }, 'teleoperator_id'],
      ['clinician_id is a boolean', { clinician_id: true }, 'clinician_id'],
      ['clinician_id of a teleoperator', () => ({ clinician_id: t1.id }), 'clinician_id'],
      ['clinician_id unknown', { clinician_id: 999999 }, 'clinician_id'],
    ];
    for (const [label, patch, field] of cases()) {
      test(`POST: ${label} → 400 invalid_field (${field})`, async () => {
        const p = typeof patch === 'function' ? patch() : patch;
        await rejected(json('POST', '/api/v1/sessions', { ...valid(), ...p }, A), 400, 'invalid_field', field);
      });
    }
    for (const [label, patch, field] of cases().filter((c) => c[3] !== 'post only')) {
      test(`PATCH: ${label} → 400 invalid_field (${field})`, async () => {
        const p = typeof patch === 'function' ? patch() : patch;
        await rejected(json('PATCH', `/api/v1/sessions/${SA.id}`, p, A), 400, 'invalid_field', field);
      });
    }
    test('POST with an unknown patient → 400 (invalid patient_id) or 404, nothing created', async () => {
      const before = snapshot(ctx.dbFile);
      const r = await call(base, 'POST', '/api/v1/sessions', { token: A, body: { ...valid(), patient_id: 999999 } });
      assert.ok(r.status === 400 || r.status === 404, `got ${r.status} ${r.text}`);
      assertErrorShape(r);
      if (r.status === 400) assert.equal(r.body.error.field, 'patient_id');
      assert.equal(snapshot(ctx.dbFile), before);
    });
    test('PATCH: server-managed fields → 400 unknown_field; a stale version → 409', async () => {
      for (const f of ['status', 'started_at', 'finished_at', 'patient_id', 'archived'])
        await rejected(json('PATCH', `/api/v1/sessions/${SA.id}`, { [f]: f === 'patient_id' ? PB.id : 'x' }, A), 400, 'unknown_field', f);
      await rejected(json('PATCH', `/api/v1/sessions/${SA.id}`, { protocol: 'new', version: 99 }, A), 409, 'conflict');
      await rejected(json('PATCH', `/api/v1/sessions/${SA.id}`, { protocol: 'new', version: 'one' }, A), 400, 'invalid_field', 'version');
    });
    test('transitions with a body that is not an empty object → 400; invalid transitions → 409', async () => {
      await rejected(json('POST', `/api/v1/sessions/${SA.id}/start`, { force: true }, A), 400, 'unknown_field', 'force');
      await rejected(bytes('POST', `/api/v1/sessions/${SA.id}/start`, '{"a":', A), 400, 'malformed_json');
      await rejected(bytes('POST', `/api/v1/sessions/${SA.id}/start`, '{}', A, 'text/plain'), 415, 'unsupported_media_type');
      await rejected(json('POST', `/api/v1/sessions/${SA.id}/finish`, undefined, A), 409, 'conflict');
      await rejected(json('POST', `/api/v1/patients/${PA.id}/archive`, { archived: false }, A), 400, 'unknown_field', 'archived');
    });
  });

  describe('POST /service-tokens: wrong types and invalid values', () => {
    test('bad bodies → 400, no token created', async () => {
      const url = '/api/v1/service-tokens';
      await rejected(bytes('POST', url, '{"a":', A), 400, 'malformed_json');
      await rejected(bytes('POST', url, '[]', A), 400, NON_OBJECT);
      await rejected(json('POST', url, { role: 'device' }, A), 400, 'missing_field', 'name');
      await rejected(json('POST', url, { name: 'x' }, A), 400, 'missing_field', 'role');
      await rejected(json('POST', url, { name: 5, role: 'device' }, A), 400, 'invalid_field', 'name');
      await rejected(json('POST', url, { name: '', role: 'device' }, A), 400, 'invalid_field', 'name');
      await rejected(json('POST', url, { name: 'x'.repeat(101), role: 'device' }, A), 400, 'invalid_field', 'name');
      await rejected(json('POST', url, { name: 'x\u0000y', role: 'device' }, A), 400, 'invalid_field', 'name');
      await rejected(json('POST', url, { name: 'x', role: 'root' }, A), 400, 'invalid_field', 'role');
      await rejected(json('POST', url, { name: 'x', role: 'device', expires_at: '2020-01-01T00:00:00Z' }, A), 400, 'invalid_field', 'expires_at');
      await rejected(json('POST', url, { name: 'x', role: 'device', expires_at: 'next week' }, A), 400, 'invalid_field', 'expires_at');
      await rejected(json('POST', url, { name: 'x', role: 'device', expires_at: 5 }, A), 400, 'invalid_field', 'expires_at');
      await rejected(json('POST', url, { name: 'x', role: 'device', user_id: '1' }, A), 400, 'invalid_field', 'user_id');
      await rejected(json('POST', url, { name: 'x', role: 'device', user_id: 999999 }, A), 400, 'invalid_field', 'user_id');
      await rejected(json('POST', url, { name: 'x', role: 'device', token: 'cws_chosen' }, A), 400, 'unknown_field', 'token');
      await rejected(json('POST', url, { name: 'x', role: 'admin' }, t1.token), 400, 'invalid_field', 'role');
      await rejected(bytes('POST', url, JSON.stringify({ name: 'x', role: 'device' }), A, 'text/plain'), 415, 'unsupported_media_type');
    });
    test('DELETE of a session token id or an unknown id → 404', async () => {
      const sessionTokenId = Number(sql(ctx.dbFile, "SELECT MIN(id) FROM tokens WHERE kind = 'session'"));
      await rejected(() => call(base, 'DELETE', `/api/v1/service-tokens/${sessionTokenId}`, { token: A }), 404, 'not_found');
      await rejected(() => call(base, 'DELETE', '/api/v1/service-tokens/999999', { token: A }), 404, 'not_found');
    });
  });

  // ------------------------------------------------------------------------------------ login & auth
  describe('POST /auth/login: wrong types and values', () => {
    test('wrong types → 400 invalid_field', async () => {
      await rejected(json('POST', '/api/v1/auth/login', { username: 5, password: 'x-password-1' }), 400, 'invalid_field', 'username');
      await rejected(json('POST', '/api/v1/auth/login', { username: 'admin', password: 5 }), 400, 'invalid_field', 'password');
      await rejected(json('POST', '/api/v1/auth/login', { username: null, password: 'x-password-1' }), 400, 'invalid_field', 'username');
      await rejected(json('POST', '/api/v1/auth/login', { username: 'admin', password: ['x'] }), 400, 'invalid_field', 'password');
      await rejected(json('POST', '/api/v1/auth/login', { username: '', password: 'x-password-1' }), 400, 'invalid_field', 'username');
      await rejected(json('POST', '/api/v1/auth/login', { username: 'admin', password: '' }), 400, 'invalid_field', 'password');
    });
    test('a wrong password → 401 invalid_credentials, no token issued', async () => {
      const tokens = count(ctx.dbFile, 'tokens');
      assertError(await call(base, 'POST', '/api/v1/auth/login', { body: { username: 'admin', password: 'wrong-password-1' } }),
        401, 'invalid_credentials');
      assertError(await call(base, 'POST', '/api/v1/auth/login', { body: { username: "admin' --", password: "' OR '1'='1" } }),
        401, 'invalid_credentials');
      assert.equal(count(ctx.dbFile, 'tokens'), tokens);
    });
  });

  describe('authentication: missing, garbage, revoked and foreign tokens → 401', () => {
    const protectedRequests = () => [
      ['GET', '/api/v1/auth/me'], ['POST', '/api/v1/auth/logout'], ['GET', '/api/v1/users'], ['GET', `/api/v1/users/${c1.id}`],
      ['GET', '/api/v1/patients'], ['GET', `/api/v1/patients/${PA.id}`], ['GET', `/api/v1/patients/${PA.id}/sessions`],
      ['GET', '/api/v1/sessions'], ['GET', `/api/v1/sessions/${SA.id}`], ['GET', '/api/v1/audit'], ['GET', '/api/v1/clinicians'],
      ['GET', '/api/v1/service-tokens'], ['DELETE', '/api/v1/service-tokens/1'],
      ['POST', '/api/v1/patients', patientBody()], ['PATCH', `/api/v1/patients/${PA.id}`, { name: 'No Auth' }],
      ['POST', `/api/v1/patients/${PA.id}/archive`], ['POST', '/api/v1/users', { username: 'noauth', password: 'noauth-password', role: 'admin' }],
      ['PATCH', `/api/v1/users/${c1.id}`, { disabled: true }], ['POST', `/api/v1/users/${c1.id}/password`, { new_password: 'noauth-password' }],
      ['POST', '/api/v1/auth/password', { current_password: 'x-password-1', new_password: 'noauth-password' }],
      ['POST', '/api/v1/sessions', { patient_id: PA.id, protocol: 'x' }], ['PATCH', `/api/v1/sessions/${SA.id}`, { notes: 'x' }],
      ['POST', `/api/v1/sessions/${SA.id}/start`], ['POST', '/api/v1/service-tokens', { name: 'x', role: 'admin' }],
    ];
    const badHeaders = () => [
      ['no Authorization header', undefined],
      ['Bearer garbage', 'Bearer garbage'],
      ['a well-formed unknown token', `Bearer cw_${'A'.repeat(43)}`],
      ['an unknown service token', `Bearer cws_${'B'.repeat(43)}`],
      ['Basic credentials', `Basic ${Buffer.from(`admin:${ctx.server.adminPassword}`).toString('base64')}`],
      ['a valid token without the scheme', A],
      ['a valid token with another scheme', `Token ${A}`],
      ['the scheme alone', 'Bearer'],
      ['Bearer and a space', 'Bearer '],
      ['a valid token with a suffix', `Bearer ${A}x`],
      ['a truncated valid token', `Bearer ${A.slice(0, -1)}`],
    ];
    test('every protected endpoint refuses every bad Authorization header with 401 unauthorized', async () => {
      const before = snapshot(ctx.dbFile);
      for (const [label, h] of badHeaders()) {
        for (const [method, url, body] of protectedRequests()) {
          const headers = h === undefined ? {} : { Authorization: h };
          const res = await call(base, method, url, { body, headers });
          assertError(res, 401, 'unauthorized');
          assert.ok(!res.text.includes(A), `${label}: the token is not echoed`);
        }
      }
      assert.equal(snapshot(ctx.dbFile), before, 'refused requests must not change the database');
    });
    test('a logged-out token → 401 unauthorized', async () => {
      const tok = await login(base, c1.username, c1.password);
      assertStatus(await call(base, 'POST', '/api/v1/auth/logout', { token: tok }), 204);
      for (const [method, url, body] of protectedRequests())
        await rejected(() => call(base, method, url, { token: tok, body }), 401, 'unauthorized');
    });
  });

  describe('access rules: a clinician and a teleoperator on records that are not theirs', () => {
    test('a clinician reading another clinician\'s patient → 403 forbidden', async () => {
      await rejected(() => call(base, 'GET', `/api/v1/patients/${PB.id}`, { token: c1.token }), 403, 'forbidden');
      await rejected(() => call(base, 'GET', `/api/v1/patients/${PB.id}/sessions`, { token: c1.token }), 403, 'forbidden');
      const list = await call(base, 'GET', '/api/v1/patients?archived=all&limit=200', { token: c1.token });
      assert.ok(!list.body.items.some((p) => p.id === PB.id));
    });
    test('a clinician PATCHing / archiving another clinician\'s patient → 403 forbidden, no change', async () => {
      await rejected(json('PATCH', `/api/v1/patients/${PB.id}`, { name: 'Hijacked', clinician_ids: [c1.id] }, c1.token), 403, 'forbidden');
      await rejected(json('PATCH', `/api/v1/patients/${PB.id}`, { notes: 'x', version: PB.version }, c1.token), 403, 'forbidden');
      await rejected(json('POST', `/api/v1/patients/${PB.id}/archive`, undefined, c1.token), 403, 'forbidden');
      await rejected(json('POST', '/api/v1/sessions', { patient_id: PB.id, protocol: 'x' }, c1.token), 403, 'forbidden');
      // even invalid fields get 403 (or 400), never a change
      const r = await call(base, 'PATCH', `/api/v1/patients/${PB.id}`, { token: c1.token, body: { name: 42 } });
      assert.ok(r.status === 403 || r.status === 400, `got ${r.status}`);
      assertErrorShape(r);
    });
    test('a teleoperator writing a patient → 403 forbidden, no change', async () => {
      await rejected(json('PATCH', `/api/v1/patients/${PA.id}`, { name: 'Teleop Edit' }, t1.token), 403, 'forbidden');
      await rejected(json('POST', '/api/v1/patients', patientBody(), t1.token), 403, 'forbidden');
      await rejected(json('POST', `/api/v1/patients/${PA.id}/unarchive`, undefined, t1.token), 403, 'forbidden');
      await rejected(() => call(base, 'GET', `/api/v1/patients/${PB.id}`, { token: t1.token }), 403, 'forbidden');
    });
    test('a clinician on admin-only endpoints → 403 forbidden, no change', async () => {
      await rejected(json('POST', '/api/v1/users', { username: 'escalate', password: 'escalate-password', role: 'admin' }, c1.token), 403, 'forbidden');
      await rejected(json('PATCH', `/api/v1/users/${c1.id}`, { role: 'admin' }, c1.token), 403, 'forbidden');
      await rejected(json('POST', `/api/v1/users/${c2.id}/password`, { new_password: 'taken-over-pw' }, c1.token), 403, 'forbidden');
      await rejected(() => call(base, 'GET', '/api/v1/audit', { token: c1.token }), 403, 'forbidden');
    });
  });

  // ---------------------------------------------------------------------------------- query strings
  describe('query strings', () => {
    const lists = () => ['/api/v1/patients', '/api/v1/users', '/api/v1/sessions', '/api/v1/audit', '/api/v1/service-tokens',
      `/api/v1/patients/${PA.id}/sessions`];
    const q = (url, extra) => `${url}${url.includes('?') ? '&' : '?'}${extra}`;

    test('limit=0, limit=1000, limit=abc and other bad limits → 400 invalid_query (limit)', async () => {
      for (const url of lists())
        for (const limit of ['0', '1000', 'abc', '-1', '1.5', '201', '', '1e2', '%201', '0x10', '99999999999999999999'])
          await rejected(() => call(base, 'GET', q(url, `limit=${limit}`), { token: A }), 400, 'invalid_query', 'limit');
      for (const url of lists()) {
        assertStatus(await call(base, 'GET', q(url, 'limit=1'), { token: A }), 200, `${url} limit=1`);
        assertStatus(await call(base, 'GET', q(url, 'limit=200'), { token: A }), 200, `${url} limit=200`);
      }
    });

    test('garbage cursors → 400 invalid_cursor', async () => {
      const garbage = ['!!!', 'a', 'zzzzzzzzzzzzzzzz', '....', 'AAAA====', b64url('junk'), b64url('\u0000\u0001\u0002'),
        b64url('{"s":"patients:pseudonym"}'), b64url('{"s":"patients:pseudonym","k":"x","i":0}'),
        b64url('{"s":"patients:pseudonym","k":5,"i":1}'), b64url('[1,2,3]'), b64url('null'), ''];
      for (const url of lists())
        for (const c of garbage)
          await rejected(() => call(base, 'GET', q(url, `cursor=${encodeURIComponent(c)}`), { token: A }), 400, 'invalid_cursor', 'cursor');
    });

    test('an over-long garbage cursor → 400 invalid_cursor', async () => {
      for (const url of lists())
        await rejected(() => call(base, 'GET', q(url, `cursor=${'x'.repeat(2000)}`), { token: A }), 400, 'invalid_cursor', 'cursor');
    });

    test('a cursor from a different sort or a different list → 400 invalid_cursor', async () => {
      const page = await call(base, 'GET', '/api/v1/patients?limit=1&sort=pseudonym', { token: A });
      const cur = page.body.next_cursor;
      assert.equal(typeof cur, 'string', 'need at least two patients');
      assertStatus(await call(base, 'GET', `/api/v1/patients?limit=1&sort=pseudonym&cursor=${cur}`, { token: A }), 200, 'same sort');
      assertStatus(await call(base, 'GET', `/api/v1/patients?limit=1&cursor=${cur}`, { token: A }), 200, 'default sort is pseudonym');
      for (const sort of ['-pseudonym', 'name', '-name', 'created_at', '-created_at'])
        await rejected(() => call(base, 'GET', `/api/v1/patients?limit=1&sort=${sort}&cursor=${cur}`, { token: A }), 400, 'invalid_cursor', 'cursor');
      for (const url of ['/api/v1/users', '/api/v1/sessions', '/api/v1/audit', '/api/v1/service-tokens'])
        await rejected(() => call(base, 'GET', `${url}?cursor=${cur}`, { token: A }), 400, 'invalid_cursor', 'cursor');
      const users = await call(base, 'GET', '/api/v1/users?limit=1', { token: A });
      await rejected(() => call(base, 'GET', `/api/v1/patients?cursor=${users.body.next_cursor}`, { token: A }), 400, 'invalid_cursor', 'cursor');
      await createSession(ctx, A, { patient_id: PA.id });
      const sess = await call(base, 'GET', '/api/v1/sessions?limit=1&sort=created_at', { token: A });
      assert.equal(typeof sess.body.next_cursor, 'string');
      await rejected(() => call(base, 'GET', `/api/v1/sessions?sort=-created_at&cursor=${sess.body.next_cursor}`, { token: A }),
        400, 'invalid_cursor', 'cursor');
      await rejected(() => call(base, 'GET', `/api/v1/sessions?sort=scheduled_at&cursor=${sess.body.next_cursor}`, { token: A }),
        400, 'invalid_cursor', 'cursor');
    });

    test('unknown query parameters → 400 invalid_query naming the parameter', async () => {
      const cases = [
        ['/api/v1/patients?foo=bar', 'foo'], ['/api/v1/patients?page=2', 'page'], ['/api/v1/users?sort=username', 'sort'],
        ['/api/v1/users?q=adm', 'q'], ['/api/v1/sessions?q=x', 'q'], ['/api/v1/audit?limit=5&page=2', 'page'],
        [`/api/v1/patients/${PA.id}?expand=all`, 'expand'], ['/api/v1/health?verbose=1', 'verbose'], ['/api/v1/auth/me?x=1', 'x'],
        ['/api/v1/clinicians?role=admin', 'role'], ['/api/v1/service-tokens?user_id=1', 'user_id'],
        [`/api/v1/patients/${PA.id}/sessions?patient_id=${PB.id}`, 'patient_id'], ['/api/v1/patients?Q=x', 'Q'],
      ];
      for (const [url, field] of cases) await rejected(() => call(base, 'GET', url, { token: A }), 400, 'invalid_query', field);
    });

    test('bad values of known parameters → 400 invalid_query', async () => {
      const cases = [
        ['/api/v1/patients?archived=maybe', 'archived'], ['/api/v1/patients?archived=1', 'archived'],
        ['/api/v1/patients?sort=age', 'sort'], ['/api/v1/patients?sort=-', 'sort'], ['/api/v1/patients?sort=', 'sort'],
        ['/api/v1/patients?sort=pseudonym%3BDROP%20TABLE%20patients', 'sort'], ['/api/v1/patients?sort=--name', 'sort'],
        ['/api/v1/patients?clinician_id=abc', 'clinician_id'], ['/api/v1/patients?clinician_id=0', 'clinician_id'],
        ['/api/v1/patients?clinician_id=1%20OR%201%3D1', 'clinician_id'], [`/api/v1/patients?q=${'x'.repeat(201)}`, 'q'],
        ['/api/v1/patients?limit=1&limit=2', 'limit'], ['/api/v1/users?role=root', 'role'], ['/api/v1/users?disabled=yes', 'disabled'],
        ['/api/v1/sessions?status=done', 'status'], ['/api/v1/sessions?status=PLANNED', 'status'], ['/api/v1/sessions?from=yesterday', 'from'],
        ['/api/v1/sessions?to=2031-13-01T00:00:00Z', 'to'], ['/api/v1/sessions?from=2031-01-01', 'from'],
        ['/api/v1/sessions?patient_id=-1', 'patient_id'], ['/api/v1/sessions?sort=name', 'sort'],
        ['/api/v1/audit?actor_id=x', 'actor_id'], ['/api/v1/audit?from=2031-02-30T00:00:00Z', 'from'],
      ];
      for (const [url, field] of cases) await rejected(() => call(base, 'GET', url, { token: A }), 400, 'invalid_query', field);
    });

    test('a query string that is not valid percent-encoding → 400', async () => {
      for (const url of ['/api/v1/patients?q=%zz', '/api/v1/patients?q=%', '/api/v1/patients?q=%00'])
        await rejected(() => raw(base, { path: url, headers: { Authorization: `Bearer ${A}` } }), 400);
    });
  });

  // -------------------------------------------------------------------- valid but nasty: stored verbatim
  describe('SQL metacharacters are data, stored and returned verbatim', () => {
    const NASTY = ["'; DROP TABLE patients; --", '" OR 1=1 --', "Robert'); DROP TABLE users;--", "1' OR '1'='1",
      "%_\\%' ESCAPE '\\", "x\\'; SELECT * FROM users; --", "' UNION SELECT password_hash, 1 FROM users --", '`; DELETE FROM audit_log; /*'];

    test('patients named with SQL round-trip exactly and every table survives', async () => {
      const tables = tableNames(ctx.dbFile);
      for (const t of ['users', 'tokens', 'patients', 'patient_clinicians', 'therapy_sessions', 'audit_log']) assert.ok(tables.includes(t), t);
      const counts = { users: count(ctx.dbFile, 'users'), audit: count(ctx.dbFile, 'audit_log') };
      for (const name of NASTY) {
        const n = count(ctx.dbFile, 'patients');
        const r = await call(base, 'POST', '/api/v1/patients', { token: c1.token, body: patientBody({ name, notes: name }) });
        assertStatus(r, 201, JSON.stringify(name));
        assert.equal(r.body.name, name);
        assert.equal(r.body.notes, name);
        const g = await call(base, 'GET', `/api/v1/patients/${r.body.id}`, { token: c1.token });
        assert.equal(g.body.name, name);
        assert.equal(storedHex(ctx.dbFile, 'patients', 'name', r.body.id), hexOf(name), 'stored byte for byte');
        assert.equal(storedHex(ctx.dbFile, 'patients', 'notes', r.body.id), hexOf(name));
        assert.equal(count(ctx.dbFile, 'patients'), n + 1);
        // the name as a search term finds exactly this patient
        const s = await call(base, 'GET', `/api/v1/patients?limit=200&q=${encodeURIComponent(name)}`, { token: c1.token });
        assertStatus(s, 200);
        assert.deepEqual(s.body.items.map((p) => p.name), [name], `q=${name}`);
        // and as a PATCH value
        const renamed = `${name} (2)`;
        const p = await call(base, 'PATCH', `/api/v1/patients/${r.body.id}`, { token: c1.token, body: { name: renamed } });
        assertStatus(p, 200);
        assert.equal(p.body.name, renamed);
        assert.equal(storedHex(ctx.dbFile, 'patients', 'name', r.body.id), hexOf(renamed));
      }
      assert.deepEqual(tableNames(ctx.dbFile), tables, 'no table was dropped or added');
      assert.equal(count(ctx.dbFile, 'users'), counts.users);
      assert.ok(count(ctx.dbFile, 'audit_log') > counts.audit, 'audit entries were appended, none deleted');
      assertStatus(await call(base, 'GET', '/api/v1/health'), 200);
    });

    test('LIKE wildcards in q match literally', async () => {
      const pct = await createPatient(ctx, A, { name: 'Fifty % Off' });
      const und = await createPatient(ctx, A, { name: 'Under_Score' });
      const names = async (term) => (await call(base, 'GET', `/api/v1/patients?limit=200&q=${encodeURIComponent(term)}`, { token: A }))
        .body.items.map((p) => p.id);
      const withPct = sql(ctx.dbFile, "SELECT id FROM patients WHERE archived = 0 AND (instr(name, '%') > 0 OR instr(pseudonym, '%') > 0) ORDER BY pseudonym")
        .split('\n').filter(Boolean).map(Number);
      assert.ok(withPct.includes(pct.id));
      assert.deepEqual((await names('%')).sort(), withPct.sort());
      const withUnd = sql(ctx.dbFile, "SELECT id FROM patients WHERE archived = 0 AND (instr(name, '_') > 0 OR instr(pseudonym, '_') > 0)")
        .split('\n').filter(Boolean).map(Number);
      assert.ok(withUnd.includes(und.id));
      assert.deepEqual((await names('_')).sort(), withUnd.sort());
      assert.deepEqual(await names('Under_'), [und.id]);
      assert.deepEqual(await names('Unde%'), []);
    });

    test('users, sessions and service tokens keep SQL metacharacters verbatim too', async () => {
      for (const text of NASTY.slice(0, 4)) {
        const u = await call(base, 'POST', '/api/v1/users',
          { token: A, body: { username: uniq('sq').toLowerCase(), password: 'sql-password-1', role: 'teleoperator', display_name: text } });
        assertStatus(u, 201);
        assert.equal(u.body.display_name, text);
        assert.equal(storedHex(ctx.dbFile, 'users', 'display_name', u.body.id), hexOf(text));
        const s = await call(base, 'POST', '/api/v1/sessions', { token: A, body: { patient_id: PA.id, protocol: text, notes: text } });
        assertStatus(s, 201);
        assert.equal(s.body.protocol, text);
        assert.equal(s.body.notes, text);
        assert.equal(storedHex(ctx.dbFile, 'therapy_sessions', 'protocol', s.body.id), hexOf(text));
        const t = await call(base, 'POST', '/api/v1/service-tokens', { token: A, body: { name: text, role: 'device' } });
        assertStatus(t, 201);
        assert.equal(t.body.name, text);
      }
      // the admin login still works: the users table is intact
      assertStatus(await call(base, 'GET', '/api/v1/auth/me', { token: A }), 200);
      assert.ok(tableNames(ctx.dbFile).includes('users'));
    });

    test('SQL in a search term of a clinician does not widen what they see', async () => {
      for (const term of ["' OR '1'='1", '" OR 1=1 --', "%' OR 1=1 --", "') OR 1=1 --"]) {
        const r = await call(base, 'GET', `/api/v1/patients?archived=all&limit=200&q=${encodeURIComponent(term)}`, { token: c2.token });
        assertStatus(r, 200);
        assert.ok(r.body.items.every((p) => p.clinician_ids.includes(c2.id)), term);
        assert.ok(r.body.items.every((p) => p.name.toLowerCase().includes(term.toLowerCase()) || p.pseudonym.toLowerCase().includes(term.toLowerCase())), term);
      }
    });
  });

  describe('unicode round-trips exactly', () => {
    const NAMES = [
      ['emoji with ZWJ, skin tone and variation selector', '🦾🧑‍⚕️ Émilie 💪🏽'],
      ['ZWJ family', '👩‍👩‍👧‍👦 Family'],
      ['CJK', '王小明'],
      ['Japanese', '山田 太郎'],
      ['Hangul', '김민준'],
      ['astral CJK (4-byte UTF-8)', '𠜎𠜱𠝹𠱓'],
      ['combining marks (NFD, must not be normalised)', 'Zoe\u0308 Ame\u0301lie'],
      ['NFC counterpart', 'Zoë Amélie'],
      ['stacked combining marks', 'Z̴̡a̷l̸g̵o̶'],
      ['Arabic (RTL)', 'مريم عبد الله'],
      ['Hebrew (RTL) with direction marks', '\u200Fדוד כהן\u200E Smith'],
      ['RTL override character', 'abc\u202Edef'],
      ['mathematical alphanumerics', '𝔄𝔫𝔫𝔞 𝕭𝖊𝖗𝖌'],
      ['Devanagari', 'अनुराधा शर्मा'],
      ['Greek and Cyrillic', 'Αλέξανδρος Ковалёв'],
      ['byte order mark inside', 'a\uFEFFb'],
    ];

    test('patient names in many scripts come back byte for byte (response, GET, list, DB)', async () => {
      for (const [label, name] of NAMES) {
        const r = await call(base, 'POST', '/api/v1/patients', { token: c1.token, body: patientBody({ name, notes: `${name}\n${name}` }) });
        assertStatus(r, 201, label);
        assert.equal(r.body.name, name, `${label}: response`);
        assert.equal(r.body.notes, `${name}\n${name}`, `${label}: notes`);
        const g = await call(base, 'GET', `/api/v1/patients/${r.body.id}`, { token: c1.token });
        assert.equal(g.body.name, name, `${label}: GET`);
        assert.equal(storedHex(ctx.dbFile, 'patients', 'name', r.body.id), hexOf(name), `${label}: stored bytes`);
        const l = await call(base, 'GET', `/api/v1/patients?limit=200&q=${encodeURIComponent(r.body.pseudonym)}`, { token: c1.token });
        assert.deepEqual(l.body.items.map((p) => p.name), [name], `${label}: list`);
      }
    });

    test('a unicode substring search finds the patient', async () => {
      const p = await createPatient(ctx, A, { name: '李小龍 Bruce' });
      const r = await call(base, 'GET', `/api/v1/patients?q=${encodeURIComponent('小龍')}`, { token: A });
      assertStatus(r, 200);
      assert.deepEqual(r.body.items.map((x) => x.id), [p.id]);
    });

    test('JSON \\u escapes (including surrogate pairs) decode to the same characters', async () => {
      const body = JSON.stringify(patientBody({ name: 'PLACEHOLDER' })).replace('PLACEHOLDER', 'Caf\\u00e9 \\ud83d\\ude00 \\u738b');
      const r = await call(base, 'POST', '/api/v1/patients', { token: A, raw: body, headers: { 'Content-Type': 'application/json' } });
      assertStatus(r, 201);
      assert.equal(r.body.name, 'Café 😀 王');
      assert.equal(storedHex(ctx.dbFile, 'patients', 'name', r.body.id), hexOf('Café 😀 王'));
    });

    test('Content-Type application/json with a charset parameter is accepted', async () => {
      const r = await call(base, 'POST', '/api/v1/patients',
        { token: A, raw: JSON.stringify(patientBody({ name: 'Charset Ok' })), headers: { 'Content-Type': 'application/json; charset=utf-8' } });
      assertStatus(r, 201);
    });

    test('PATCH to a unicode name and display names / protocols in other scripts round-trip', async () => {
      const name = '𠜎 Ünïcödé 王 مريم 👩‍👩‍👧';
      const r = await call(base, 'PATCH', `/api/v1/patients/${PA.id}`, { token: A, body: { name } });
      assertStatus(r, 200);
      assert.equal(r.body.name, name);
      assert.equal(storedHex(ctx.dbFile, 'patients', 'name', PA.id), hexOf(name));
      const u = await call(base, 'PATCH', `/api/v1/users/${c1.id}`, { token: A, body: { display_name: 'Dr. 김민준 🩺' } });
      assertStatus(u, 200);
      assert.equal(u.body.display_name, 'Dr. 김민준 🩺');
      const s = await call(base, 'PATCH', `/api/v1/sessions/${SA.id}`, { token: A, body: { protocol: 'Übung Ⅱ — 肩', notes: 'نهاية' } });
      assertStatus(s, 200);
      assert.equal(s.body.protocol, 'Übung Ⅱ — 肩');
      assert.equal(s.body.notes, 'نهاية');
    });
  });

  describe('a pathological body does not hurt the server', () => {
    test('deeply nested JSON → 400, and the server keeps answering', async () => {
      const depth = 200000;
      const nested = `{"name":${'['.repeat(depth)}${']'.repeat(depth)},"pseudonym":"DEEP-1","date_of_birth":"1960-01-01","sex":"male","affected_side":"left"}`;
      await rejected(bytes('POST', '/api/v1/patients', nested, A), 400);
      const unclosed = `{"name":${'['.repeat(500000)}`;
      await rejected(bytes('POST', '/api/v1/patients', unclosed, A), 400, 'malformed_json');
      assertStatus(await call(base, 'GET', '/api/v1/health'), 200);
    });
    test('headers over the limit → 431 headers_too_large', async () => {
      const r = await raw(base, { path: '/api/v1/health', headers: { 'X-Fill': 'a'.repeat(20000) } });
      assertError(r, 431, 'headers_too_large');
      assertStatus(await call(base, 'GET', '/api/v1/health'), 200);
    });
  });

  // ---------------------------------------------------------------------------------------- routing
  describe('routing', () => {
    test('unknown routes → 404 not_found as JSON', async () => {
      for (const url of ['/api/v1/nope', '/api/v1/patients/abc', '/api/v1/patients/0', '/api/v1/patients/01', '/api/v1/patients/-1',
        '/api/v1/patients/1.5', '/api/v1/patients/99999999999999999999', '/api/v1/patients/', '/api/v2/health', '/api',
        '/api/v1', '/api/v1/patients/1/delete', '/api/v1/users/me', '/api/v1/admin', '/api/v1/health/'])
        for (const token of [undefined, A]) await rejected(() => call(base, 'GET', url, { token }), 404, 'not_found');
      await rejected(json('POST', '/api/v1/patients/import', [patientBody()], A), 404, 'not_found');
      await rejected(() => call(base, 'GET', '/api/v1/patients/999999', { token: A }), 404, 'not_found');
      await rejected(() => call(base, 'GET', '/api/v1/sessions/999999', { token: A }), 404, 'not_found');
      await rejected(() => call(base, 'GET', '/api/v1/users/999999', { token: A }), 404, 'not_found');
    });

    test('wrong methods → 405 method_not_allowed with an Allow header', async () => {
      const cases = [
        ['DELETE', '/api/v1/patients', ['GET', 'POST']], ['PUT', '/api/v1/patients', ['GET', 'POST']],
        ['DELETE', `/api/v1/patients/${PA.id}`, ['GET', 'PATCH']], ['PUT', `/api/v1/patients/${PA.id}`, ['GET', 'PATCH']],
        ['PUT', '/api/v1/health', ['GET']], ['POST', '/api/v1/health', ['GET']], ['GET', '/api/v1/auth/login', ['POST']],
        ['GET', '/api/v1/auth/logout', ['POST']], ['POST', '/api/v1/auth/me', ['GET']], ['PUT', `/api/v1/users/${c1.id}`, ['GET', 'PATCH']],
        ['DELETE', `/api/v1/users/${c1.id}`, ['GET', 'PATCH']], ['POST', '/api/v1/audit', ['GET']], ['PATCH', '/api/v1/sessions', ['GET', 'POST']],
        ['GET', `/api/v1/sessions/${SA.id}/start`, ['POST']], ['GET', '/api/v1/service-tokens/1', ['DELETE']],
        ['DELETE', '/api/v1/clinicians', ['GET']],
      ];
      for (const [method, url, allow] of cases) {
        const res = await rejected(() => call(base, method, url, { token: A }), 405, 'method_not_allowed');
        const h = header(res, 'allow');
        assert.ok(h, `${method} ${url}: Allow header missing`);
        assert.deepEqual(h.split(',').map((s) => s.trim()).sort(), [...allow].sort(), `${method} ${url}: Allow`);
      }
      const st = await rejected(() => call(base, 'POST', '/', { raw: 'x', headers: { 'Content-Type': 'text/plain' } }), 405, 'method_not_allowed');
      assert.ok(/GET/.test(header(st, 'allow') || ''), 'static files: Allow: GET, HEAD');
      assert.equal(count(ctx.dbFile, 'patients', `id = ${PA.id}`), 1);
    });

    test('the static UI is served (so the traversal checks below test something)', async () => {
      const index = await raw(base, { path: '/' });
      assertStatus(index, 200);
      assert.match(header(index, 'content-type'), /^text\/html/);
      assertSecurityHeaders(index);
      const js = await raw(base, { path: '/js/app.js' });
      assertStatus(js, 200);
      const missing = await raw(base, { path: '/no-such-page.html' });
      assertError(missing, 404);
    });

    test('path traversal in static URLs → 400 or 404, JSON, never a file from outside web/', async () => {
      const paths = ['/../../etc/passwd', '/%2e%2e/%2e%2e/etc/passwd', '/..%2fetc%2fpasswd', '/js/../../CMakeLists.txt', '/%00',
        '/../../../../../../../../etc/passwd', '/%2e%2e%2f%2e%2e%2f%2e%2e%2fetc%2fpasswd', '/..%2f..%2f..%2fCMakeLists.txt',
        '/js/%2e%2e/%2e%2e/CMakeLists.txt', '/js/..%2f..%2fserver%2fmain.cpp', '/css/..%5c..%5cCMakeLists.txt', '/..\\..\\CMakeLists.txt',
        '//etc/passwd', '/%2fetc%2fpasswd', '/.git/config', '/../.git/config', '/js/%2e%2e%2f%2e%2e%2f.git%2fconfig',
        '/index.html%00.txt', '/%c0%ae%c0%ae/%c0%ae%c0%ae/etc/passwd', '/%252e%252e/%252e%252e/etc/passwd', '/./../CMakeLists.txt',
        '/js/./../../package.json', '/api/../../etc/passwd', '/api/v1/../../../etc/passwd', '/../web/index.html', '/proc/self/environ',
        '/%2e%2e/%2e%2e/proc/self/environ'];
      const leaks = [/root:.*:0:0:/, /cmake_minimum_required/i, /#include/, /\[core\]/, /"devDependencies"/, /CUFFWATCH_/, /PATH=/];
      for (const p of paths) {
        const res = await raw(base, { path: p });
        assert.ok(res.status === 400 || res.status === 404, `${p}: expected 400 or 404, got ${res.status}`);
        assertErrorShape(res);
        for (const re of leaks) assert.ok(!re.test(res.text), `${p}: response leaks ${re}`);
      }
      for (const p of ['/../../etc/passwd', '/js/../../CMakeLists.txt'])
        for (const method of ['HEAD']) {
          const res = await raw(base, { method, path: p });
          assert.ok(res.status === 400 || res.status === 404, `${method} ${p}: got ${res.status}`);
        }
    });
  });

  test('no request answered with a 5xx', () => {
    assert.deepEqual(serverErrors, []);
  });
});

describe('expired tokens', () => {
  let ctx;
  before(async () => { ctx = await bootServer({ env: { CUFFWATCH_AUTH_TOKEN_TTL_SECONDS: '1' } }); });
  after(async () => { await shutdown(ctx); });

  test('a session token past its TTL → 401 token_expired, and nothing is written with it', async () => {
    const r = await call(ctx.base, 'POST', '/api/v1/auth/login', { body: { username: 'admin', password: ctx.server.adminPassword } });
    assertStatus(r, 200);
    const ttl = Date.parse(r.body.expires_at) - Date.now();
    assert.ok(ttl <= 1100 && ttl > -1000, `expires_at is about 1 s ahead (${ttl} ms)`);
    const tok = r.body.token;
    const st = await call(ctx.base, 'POST', '/api/v1/service-tokens',
      { token: tok, body: { name: 'short-lived', role: 'admin', expires_at: new Date(Date.now() + 1000).toISOString() } });
    assertStatus(st, 201);
    await sleep(1500);
    assertError(await call(ctx.base, 'GET', '/api/v1/auth/me', { token: st.body.token }), 401, 'token_expired');
    assertError(await call(ctx.base, 'GET', '/api/v1/auth/me', { token: tok }), 401, 'token_expired');
    assertError(await call(ctx.base, 'GET', '/api/v1/patients', { token: tok }), 401, 'token_expired');
    const before = snapshot(ctx.dbFile);
    assertError(await call(ctx.base, 'POST', '/api/v1/patients', { token: tok, body: patientBody() }), 401, 'token_expired');
    assertError(await call(ctx.base, 'POST', '/api/v1/users',
      { token: tok, body: { username: 'late.user', password: 'late-password-1', role: 'admin' } }), 401, 'token_expired');
    assert.equal(snapshot(ctx.dbFile), before);
    // the admin token from bootServer() has expired as well; a fresh login works
    assertError(await call(ctx.base, 'GET', '/api/v1/auth/me', { token: ctx.adminToken }), 401, 'token_expired');
    const fresh = await login(ctx.base, 'admin', ctx.server.adminPassword);
    assertStatus(await call(ctx.base, 'GET', '/api/v1/auth/me', { token: fresh }), 200);
  });

  test('no request answered with a 5xx', () => {
    assert.deepEqual(serverErrors, []);
  });
});
