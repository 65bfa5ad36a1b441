// Shared helpers for the integration tests: a server with a logged-in admin, HTTP helpers that record
// every response (so a test can assert that nothing answered 5xx), raw HTTP (paths that fetch would
// normalise, bodies it would re-encode), error-shape assertions and read-only looks into the SQLite file.
import assert from 'node:assert/strict';
import { execFileSync, spawnSync } from 'node:child_process';
import http from 'node:http';
import path from 'node:path';
import { setTimeout as sleep } from 'node:timers/promises';
import { startServer, api, login } from '../../support/server.mjs';

export { sleep };

/** Every response seen by call()/raw() with status >= 500: `METHOD url -> status text`. */
export const serverErrors = [];

function note(method, url, res) {
  if (res.status >= 500) serverErrors.push(`${method} ${url} -> ${res.status} ${String(res.text).slice(0, 300)}`);
  return res;
}

/**
 * Starts the real server (no demo data unless options.args says otherwise) and logs the admin in.
 * Retries a few times when the binary is briefly missing (it may be rebuilt concurrently).
 */
export async function bootServer(options = {}) {
  let server;
  for (let attempt = 0; ; attempt++) {
    try {
      server = await startServer({ args: ['--no-demo'], ...options });
      break;
    } catch (e) {
      const msg = String(e.message);
      if ((attempt < 40 && /binary not found|ETXTBSY/.test(msg)) || (attempt < 5 && /exited \(/.test(msg))) {
        await sleep(500);
        continue;
      }
      throw e;
    }
  }
  const dbFile = path.join(server.dataDir, 'cuffwatch.sqlite3');
  let adminToken;
  try {
    adminToken = await login(server.base, 'admin', server.adminPassword);
  } catch (e) {
    await server.stop();
    throw e;
  }
  const me = await api(server.base, 'GET', '/api/v1/auth/me', { token: adminToken });
  return { server, base: server.base, dbFile, adminToken, adminId: me.body.id };
}

/** Stops the server; if it died on its own, prints its output to help whoever reads the failure. */
export async function shutdown(ctx) {
  if (!ctx?.server) return;
  const { server } = ctx;
  if (server.proc.exitCode !== null || server.proc.signalCode !== null) {
    console.error(`cuffwatch exited during the tests (${server.proc.exitCode ?? server.proc.signalCode})\n` +
      `--- stderr ---\n${server.stderr().slice(-5000)}\n--- stdout (tail) ---\n${server.stdout().slice(-5000)}`);
  }
  await server.stop();
}

/** api() that records 5xx answers. */
export async function call(base, method, url, opts = {}) {
  return note(method, url, await api(base, method, url, opts));
}

/**
 * A request through node:http with the path exactly as given (no URL normalisation) and a raw body
 * (string or Buffer; Content-Length is set unless chunked). Resolves { status, headers (lower-case object), text, body }.
 */
export function raw(base, { method = 'GET', path: rawPath, headers = {}, body, chunked = false } = {}) {
  const url = new URL(base);
  return new Promise((resolve, reject) => {
    const h = { ...headers };
    if (body !== undefined && !chunked) h['Content-Length'] = Buffer.byteLength(body);
    let responded = false;
    const req = http.request({ host: url.hostname, port: url.port, method, path: rawPath, headers: h, agent: false }, (res) => {
      responded = true;
      const chunks = [];
      res.on('data', (c) => chunks.push(c));
      res.on('end', () => {
        const text = Buffer.concat(chunks).toString('utf8');
        let parsed = null;
        try { parsed = text ? JSON.parse(text) : null; } catch { parsed = null; }
        resolve(note(method, rawPath, { status: res.statusCode, headers: res.headers, text, body: parsed }));
      });
      res.on('error', reject);
    });
    // The server may answer (413) before it has read all of a big body; a write error after that is expected.
    req.on('error', (e) => { if (!responded) reject(e); });
    if (body === undefined) req.end();
    else if (!chunked) req.end(body);
    else {
      // Transfer-Encoding: chunked, in 64 KiB pieces
      const buf = Buffer.from(body);
      for (let i = 0; i < buf.length; i += 65536) req.write(buf.subarray(i, i + 65536));
      req.end();
    }
  });
}

export function header(res, name) {
  if (typeof res.headers?.get === 'function') return res.headers.get(name);
  const v = res.headers?.[name.toLowerCase()];
  return Array.isArray(v) ? v.join(', ') : v ?? null;
}

/** The security headers every response (API, static, error) must carry. */
export function assertSecurityHeaders(res) {
  const csp = header(res, 'content-security-policy');
  assert.ok(csp && /default-src/.test(csp), `missing Content-Security-Policy (status ${res.status})`);
  assert.equal(header(res, 'x-content-type-options'), 'nosniff', `missing X-Content-Type-Options: nosniff (status ${res.status})`);
}

/** A JSON error body {error:{code,message,field?}} with the security headers. */
export function assertErrorShape(res) {
  const ctx = `${res.status} ${String(res.text).slice(0, 300)}`;
  assert.match(header(res, 'content-type') || '', /^application\/json/, `error response is not JSON: ${ctx}`);
  assert.ok(res.body && typeof res.body === 'object' && !Array.isArray(res.body), `error body is not a JSON object: ${ctx}`);
  assert.deepEqual(Object.keys(res.body), ['error'], `error body must be {"error": {...}}: ${ctx}`);
  const e = res.body.error;
  assert.ok(e && typeof e === 'object', `error.error is not an object: ${ctx}`);
  assert.equal(typeof e.code, 'string', `error.code missing: ${ctx}`);
  assert.ok(e.code.length > 0, `error.code empty: ${ctx}`);
  assert.equal(typeof e.message, 'string', `error.message missing: ${ctx}`);
  assert.ok(e.message.length > 0, `error.message empty: ${ctx}`);
  // fits_pending also says how far the set's fit phase is (docs/api.md, "Fit of a slice").
  const allowed = e.code === 'fits_pending' ? ['code', 'message', 'field', 'fits'] : ['code', 'message', 'field'];
  for (const k of Object.keys(e)) assert.ok(allowed.includes(k), `unexpected key error.${k}: ${ctx}`);
  if ('field' in e) assert.equal(typeof e.field, 'string', `error.field must be a string: ${ctx}`);
  assertSecurityHeaders(res);
}

/**
 * Asserts status, error shape, and (when given) code — a string or an array of acceptable codes — and
 * field (a string, or null for "no field").
 */
export function assertError(res, status, code, field) {
  const ctx = `${res.status} ${String(res.text).slice(0, 400)}`;
  assert.equal(res.status, status, `expected ${status} ${code ?? ''}, got ${ctx}`);
  assertErrorShape(res);
  if (code !== undefined) {
    if (Array.isArray(code)) assert.ok(code.includes(res.body.error.code), `expected code in ${code.join('|')}, got ${ctx}`);
    else assert.equal(res.body.error.code, code, `expected code ${code}, got ${ctx}`);
  }
  if (field === null) assert.equal(res.body.error.field, undefined, `expected no error.field: ${ctx}`);
  else if (field !== undefined) assert.equal(res.body.error.field, field, `expected error.field ${field}: ${ctx}`);
}

export function assertStatus(res, status, what = '') {
  assert.equal(res.status, status, `${what} expected ${status}, got ${res.status} ${String(res.text).slice(0, 400)}`);
}

// ---------------------------------------------------------------------------------------------- SQLite

/** Runs SQL with the sqlite3 CLI (waits on a busy database); returns stdout without the last newline. */
export function sql(dbFile, query) {
  return execFileSync('sqlite3', ['-cmd', '.timeout 5000', dbFile, query], { encoding: 'utf8' }).replace(/\n$/, '');
}

/** { status, stdout, stderr } of a sqlite3 CLI run that may fail. */
export function sqlTry(dbFile, query) {
  const r = spawnSync('sqlite3', ['-cmd', '.timeout 5000', dbFile, query], { encoding: 'utf8' });
  return { status: r.status, stdout: r.stdout, stderr: r.stderr };
}

export function count(dbFile, table, where = '') {
  return Number(sql(dbFile, `SELECT COUNT(*) FROM ${table}${where ? ` WHERE ${where}` : ''}`));
}

export const TABLES = ['users', 'tokens', 'patients', 'patient_clinicians', 'therapy_sessions', 'audit_log'];

/**
 * Row counts of every table plus the full content of the records a bad request could touch, read with
 * one sqlite3 run. Compare two snapshots with assert.equal (the diff shows what changed).
 */
export function snapshot(dbFile) {
  const q = [
    ...TABLES.map((t) => `SELECT 'count ${t}', COUNT(*) FROM ${t};`),
    "SELECT 'count revoked tokens', COUNT(*) FROM tokens WHERE revoked_at IS NOT NULL;",
    "SELECT 'user', id, username, hex(display_name), role, password_hash, disabled, updated_at FROM users ORDER BY id;",
    "SELECT 'patient', id, hex(pseudonym), hex(name), date_of_birth, sex, affected_side, diagnosis_tendon, diagnosis_condition," +
      ' quote(surgery_date), hex(notes), archived, updated_at, version FROM patients ORDER BY id;',
    "SELECT 'assignment', patient_id, clinician_id FROM patient_clinicians ORDER BY 2, 3;",
    "SELECT 'session', id, patient_id, quote(clinician_id), quote(teleoperator_id), status, hex(protocol), hex(notes)," +
      ' quote(scheduled_at), quote(started_at), quote(finished_at), archived, updated_at, version FROM therapy_sessions ORDER BY id;',
  ].join('\n');
  return sql(dbFile, q);
}

export function tableNames(dbFile) {
  return sql(dbFile, "SELECT name FROM sqlite_master WHERE type = 'table' ORDER BY name").split('\n');
}

/** The exact bytes stored in a TEXT column, as upper-case hex (compare with hexOf()). */
export function storedHex(dbFile, table, column, id) {
  return sql(dbFile, `SELECT hex(${column}) FROM ${table} WHERE id = ${Number(id)}`);
}

export const hexOf = (s) => Buffer.from(s, 'utf8').toString('hex').toUpperCase();

// ------------------------------------------------------------------------------------------- fixtures

let seq = 0;
/** A unique pseudonym-safe string ([A-Za-z0-9-], at most 32 characters). */
export function uniq(prefix = 'P') {
  seq += 1;
  return `${prefix}-${process.pid.toString(36)}-${seq.toString(36)}`.slice(0, 32);
}

export function patientBody(overrides = {}) {
  return {
    pseudonym: uniq('PT'),
    name: `Test Patient ${seq}`,
    date_of_birth: '1960-05-01',
    sex: 'female',
    affected_side: 'right',
    ...overrides,
  };
}

/** Creates an account through the admin API; returns the User plus its password. */
export async function createUser(ctx, { username, role, password, display_name }) {
  const pw = password ?? `pw-${username}-0123456789`;
  const body = { username, password: pw, role };
  if (display_name !== undefined) body.display_name = display_name;
  const r = await call(ctx.base, 'POST', '/api/v1/users', { token: ctx.adminToken, body });
  if (r.status !== 201) throw new Error(`creating user ${username} failed: ${r.status} ${r.text}`);
  return { ...r.body, password: pw };
}

/** Creates the user and logs it in: { ...User, password, token }. */
export async function userWithToken(ctx, spec) {
  const u = await createUser(ctx, spec);
  return { ...u, token: await login(ctx.base, u.username, u.password) };
}

export async function createPatient(ctx, token, overrides = {}) {
  const r = await call(ctx.base, 'POST', '/api/v1/patients', { token, body: patientBody(overrides) });
  if (r.status !== 201) throw new Error(`creating a patient failed: ${r.status} ${r.text}`);
  return r.body;
}

export async function createSession(ctx, token, body) {
  const r = await call(ctx.base, 'POST', '/api/v1/sessions', { token, body: { protocol: 'passive-range-of-motion', ...body } });
  if (r.status !== 201) throw new Error(`creating a session failed: ${r.status} ${r.text}`);
  return r.body;
}

/** Follows next_cursor from `url` (which must not carry a cursor) and returns every item, asserting each page's shape. */
export async function walk(base, url, token, { maxPages = 1000 } = {}) {
  const items = [];
  let cursor = null;
  for (let page = 0; page < maxPages; page++) {
    const sep = url.includes('?') ? '&' : '?';
    const r = await call(base, 'GET', cursor ? `${url}${sep}cursor=${encodeURIComponent(cursor)}` : url, { token });
    assertStatus(r, 200, `GET ${url} page ${page}`);
    assert.ok(Array.isArray(r.body.items), 'list response needs items[]');
    assert.ok('next_cursor' in r.body, 'list response needs next_cursor');
    items.push(...r.body.items);
    cursor = r.body.next_cursor;
    if (cursor === null) return items;
    assert.equal(typeof cursor, 'string');
    assert.ok(r.body.items.length > 0, 'a page with a next_cursor must not be empty');
  }
  throw new Error(`more than ${maxPages} pages at ${url}`);
}

export const ISO_MS = /^\d{4}-\d{2}-\d{2}T\d{2}:\d{2}:\d{2}\.\d{3}Z$/;
