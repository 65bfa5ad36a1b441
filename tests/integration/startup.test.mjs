// Start-up and shutdown behaviour of the real server binary: the "listening on" line, first-start
// bootstrap (admin password, demo data), configuration errors, schema migrations and a too-new schema,
// graceful shutdown on SIGTERM, and the health endpoint.
import { describe, test, before, after } from 'node:test';
import assert from 'node:assert/strict';
import { spawnSync, execFileSync } from 'node:child_process';
import { createHash } from 'node:crypto';
import { existsSync, mkdtempSync, readFileSync, rmSync, statSync, writeFileSync } from 'node:fs';
import { tmpdir } from 'node:os';
import path from 'node:path';
import { setTimeout as sleep } from 'node:timers/promises';
import { startServer, api, login, ADMIN_PASSWORD, serverBinary, SCHEMA_VERSION, MIGRATION_NAMES } from '../support/server.mjs';

const tempDirs = [];
const running = new Set();

function tempDir(tag = 'startup') {
  const d = mkdtempSync(path.join(tmpdir(), `cuffwatch-${tag}-`));
  tempDirs.push(d);
  return d;
}

/** startServer, remembered so that `after` stops it even if the test failed half-way. */
async function start(options = {}) {
  const s = await startServer(options);
  running.add(s);
  return s;
}

async function stop(s) {
  if (!s) return null;
  const r = await s.stop({ keepData: true });
  running.delete(s);
  return r;
}

function cleanEnv(extra = {}) {
  const env = { ...process.env };
  for (const k of Object.keys(env)) if (k.startsWith('CUFFWATCH_')) delete env[k];
  return { ...env, ...extra };
}

/** Runs the binary to completion (for start-ups that must fail before listening). */
function runBinary(args, { env = {}, dataDir = tempDir('fail') } = {}) {
  const r = spawnSync(serverBinary, ['--host', '127.0.0.1', '--port', '0', '--data-dir', dataDir, ...args], {
    env: cleanEnv({ CUFFWATCH_ADMIN_PASSWORD: ADMIN_PASSWORD, ...env }),
    encoding: 'utf8',
    timeout: 15000,
  });
  return { status: r.status, signal: r.signal, stdout: r.stdout || '', stderr: r.stderr || '', error: r.error };
}

function assertFailedStart(r, what) {
  const detail = `${what}\nstatus ${r.status} signal ${r.signal}\nstdout:\n${r.stdout}\nstderr:\n${r.stderr}`;
  assert.equal(r.signal, null, `the server did not exit by itself (probably it started): ${detail}`);
  assert.notEqual(r.status, 0, `exit status should be non-zero: ${detail}`);
  assert.doesNotMatch(r.stdout, /listening on/, `the server reached "listening": ${detail}`);
}

function sql(db, query) {
  return execFileSync('sqlite3', [db, query], { encoding: 'utf8' }).trim();
}

const dbOf = (dataDir) => path.join(dataDir, 'cuffwatch.sqlite3');

async function waitForBinary() {
  // Another engineer may be relinking it; give them a minute.
  for (let i = 0; i < 60 && !existsSync(serverBinary); i++) await sleep(1000);
  assert.ok(existsSync(serverBinary), `server binary missing: ${serverBinary}`);
}

before(waitForBinary);

after(async () => {
  for (const s of running) await s.kill().catch(() => {});
  for (const d of tempDirs) rmSync(d, { recursive: true, force: true });
});

describe('listening line', () => {
  test('--port 0 prints exactly one "listening on http://127.0.0.1:PORT" line on stdout', async () => {
    const s = await start({ dataDir: tempDir() });
    try {
      await sleep(200);
      const lines = s.stdout().split('\n');
      const matching = lines.filter((l) => /^listening on http:\/\/127\.0\.0\.1:\d+$/.test(l));
      assert.equal(matching.length, 1, `stdout:\n${s.stdout()}`);
      assert.equal(lines.filter((l) => l.includes('listening on')).length, 1, `stdout:\n${s.stdout()}`);
      const port = Number(matching[0].split(':').pop());
      assert.ok(port > 0 && port <= 65535, `port ${port}`);
      assert.equal(port, s.port);
      const r = await api(s.base, 'GET', '/api/v1/health');
      assert.equal(r.status, 200);
    } finally {
      await stop(s);
    }
  });
});

describe('first-start bootstrap', () => {
  test('without CUFFWATCH_ADMIN_PASSWORD: a 0600 initial-admin-password file holds a working password that is never printed', async () => {
    const dataDir = tempDir();
    const s = await start({ dataDir, adminPassword: null });
    try {
      const file = path.join(dataDir, 'initial-admin-password');
      assert.ok(existsSync(file), 'initial-admin-password was not written');
      assert.equal(statSync(file).mode & 0o777, 0o600, `mode is ${(statSync(file).mode & 0o777).toString(8)}`);
      const password = readFileSync(file, 'utf8').trim();
      assert.ok(password.length >= 10, `generated password too short: ${password.length} chars`);
      const token = await login(s.base, 'admin', password);
      const me = await api(s.base, 'GET', '/api/v1/auth/me', { token });
      assert.equal(me.status, 200);
      assert.equal(me.body.username, 'admin');
      assert.equal(me.body.role, 'admin');
      await sleep(200);
      const output = s.stdout() + s.stderr();
      assert.ok(output.includes(file), `output does not name ${file}:\n${output}`);
      assert.ok(!output.includes(password), 'the generated admin password appears in stdout/stderr');
    } finally {
      await stop(s);
    }
  });

  test('with CUFFWATCH_ADMIN_PASSWORD: it is the admin password, no file; a second start creates no admin and keeps the password', async () => {
    const dataDir = tempDir();
    const db = dbOf(dataDir);
    let s = await start({ dataDir, adminPassword: ADMIN_PASSWORD });
    let usersBefore;
    try {
      await login(s.base, 'admin', ADMIN_PASSWORD);
      assert.ok(!existsSync(path.join(dataDir, 'initial-admin-password')), 'initial-admin-password written although the password was given');
      assert.ok(!(s.stdout() + s.stderr()).includes(ADMIN_PASSWORD), 'the admin password appears in stdout/stderr');
    } finally {
      await stop(s);
    }
    usersBefore = sql(db, 'SELECT id, username, role, password_hash FROM users ORDER BY id');

    const other = 'a-different-admin-password';
    s = await start({ dataDir, adminPassword: other });
    try {
      assert.doesNotMatch(s.stdout(), /created account/, `second start bootstrapped again:\n${s.stdout()}`);
      const token = await login(s.base, 'admin', ADMIN_PASSWORD);
      const bad = await api(s.base, 'POST', '/api/v1/auth/login', { body: { username: 'admin', password: other } });
      assert.equal(bad.status, 401, 'the new CUFFWATCH_ADMIN_PASSWORD replaced the existing password');
      const admins = await api(s.base, 'GET', '/api/v1/users?role=admin', { token });
      assert.equal(admins.status, 200);
      assert.deepEqual(admins.body.items.map((u) => u.username), ['admin']);
      assert.ok(!existsSync(path.join(dataDir, 'initial-admin-password')));
    } finally {
      await stop(s);
    }
    assert.equal(sql(db, 'SELECT id, username, role, password_hash FROM users ORDER BY id'), usersBefore,
      'the users table changed on the second start');
    assert.equal(sql(db, "SELECT COUNT(*) FROM users WHERE role = 'admin'"), '1');
  });

  test('demo data by default: demo-clinician and patient DEMO-001', async () => {
    const s = await start({ dataDir: tempDir() });
    try {
      const token = await login(s.base, 'admin', ADMIN_PASSWORD);
      const users = await api(s.base, 'GET', '/api/v1/users', { token });
      assert.equal(users.status, 200);
      const demo = users.body.items.find((u) => u.username === 'demo-clinician');
      assert.ok(demo, `no demo-clinician in ${users.text}`);
      assert.equal(demo.role, 'clinician');
      const patients = await api(s.base, 'GET', '/api/v1/patients?archived=all', { token });
      assert.equal(patients.status, 200);
      const p = patients.body.items.find((x) => x.pseudonym === 'DEMO-001');
      assert.ok(p, `no DEMO-001 in ${patients.text}`);
      assert.ok(p.clinician_ids.includes(demo.id), 'DEMO-001 is not assigned to demo-clinician');
    } finally {
      await stop(s);
    }
  });

  test('--no-demo: only the admin, no patients', async () => {
    const dataDir = tempDir();
    const s = await start({ dataDir, args: ['--no-demo'] });
    try {
      const token = await login(s.base, 'admin', ADMIN_PASSWORD);
      const users = await api(s.base, 'GET', '/api/v1/users', { token });
      assert.equal(users.status, 200);
      assert.deepEqual(users.body.items.map((u) => u.username), ['admin']);
      const patients = await api(s.base, 'GET', '/api/v1/patients?archived=all', { token });
      assert.equal(patients.status, 200);
      assert.deepEqual(patients.body.items, []);
      assert.ok(!existsSync(path.join(dataDir, 'demo-clinician-password')), 'demo-clinician-password written with --no-demo');
    } finally {
      await stop(s);
    }
    assert.equal(sql(dbOf(dataDir), 'SELECT COUNT(*) FROM patients'), '0');
    assert.equal(sql(dbOf(dataDir), 'SELECT COUNT(*) FROM therapy_sessions'), '0');
  });
});

describe('configuration errors stop start-up', () => {
  const configFile = (content) => {
    const f = path.join(tempDir('config'), 'config.json');
    writeFileSync(f, typeof content === 'string' ? content : JSON.stringify(content));
    return f;
  };

  test('unknown key in a --config file names the key', () => {
    const r = runBinary(['--config', configFile({ server: { prot: 1 } })]);
    assertFailedStart(r, 'unknown key server.prot');
    assert.match(r.stderr, /server\.prot/, r.stderr);
  });

  test('wrong type in a --config file names the key', () => {
    const r = runBinary(['--config', configFile({ server: { port: 'eighty' } })]);
    assertFailedStart(r, 'server.port "eighty"');
    assert.match(r.stderr, /server\.port/, r.stderr);
  });

  test('unknown CUFFWATCH_ environment variable is named', () => {
    const r = runBinary([], { env: { CUFFWATCH_SERVER_PROT: '1' } });
    assertFailedStart(r, 'CUFFWATCH_SERVER_PROT=1');
    assert.match(r.stderr, /CUFFWATCH_SERVER_PROT/, r.stderr);
  });

  test('CUFFWATCH_SERVER_PORT=abc is an error naming the variable', () => {
    const r = runBinary([], { env: { CUFFWATCH_SERVER_PORT: 'abc' } });
    assertFailedStart(r, 'CUFFWATCH_SERVER_PORT=abc');
    assert.match(r.stderr, /CUFFWATCH_SERVER_PORT/, r.stderr);
  });

  test('a --config file that is not JSON is an error naming the file', () => {
    const f = configFile('{ "server": { "port": 8080, }  # not json');
    const r = runBinary(['--config', f]);
    assertFailedStart(r, 'invalid JSON');
    assert.ok(r.stderr.includes(f), `stderr does not name ${f}:\n${r.stderr}`);
  });

  test('a missing --config file is an error naming the file', () => {
    const f = path.join(tempDir('config'), 'does-not-exist.json');
    const r = runBinary(['--config', f]);
    assertFailedStart(r, 'missing config file');
    assert.ok(r.stderr.includes(f), `stderr does not name ${f}:\n${r.stderr}`);
  });

  test('an unknown flag exits with status 2', () => {
    const r = runBinary(['--bogus']);
    assertFailedStart(r, '--bogus');
    assert.equal(r.status, 2, `status ${r.status}\n${r.stderr}`);
    assert.match(r.stderr, /--bogus/, r.stderr);
  });

  test('a valid --config file is honoured (log.requests=false: no request log lines)', async () => {
    const f = configFile({ log: { requests: false } });
    const quiet = await start({ dataDir: tempDir(), args: ['--config', f] });
    const chatty = await start({ dataDir: tempDir() });
    try {
      for (const s of [quiet, chatty]) {
        const r = await api(s.base, 'GET', '/api/v1/health');
        assert.equal(r.status, 200);
      }
      await sleep(300);
      const isRequestLog = (l) => { try { return JSON.parse(l).msg === 'request'; } catch { return false; } };
      assert.ok(chatty.stderr().split('\n').some(isRequestLog), `control: default config logs no requests:\n${chatty.stderr()}`);
      assert.ok(!quiet.stderr().split('\n').some(isRequestLog), `log.requests=false still logs requests:\n${quiet.stderr()}`);
    } finally {
      await stop(quiet);
      await stop(chatty);
    }
  });
});

describe('schema migrations', () => {
  test('every migration is recorded once, a restart applies nothing, journal_mode is wal', async () => {
    const applied = MIGRATION_NAMES.map((n) => `${Number(n.slice(0, 4))}|${n}`).join('\n');
    const dataDir = tempDir();
    const db = dbOf(dataDir);
    let s = await start({ dataDir });
    await stop(s);
    assert.equal(sql(db, 'SELECT version, name FROM schema_migrations ORDER BY version'), applied);
    assert.equal(sql(db, 'PRAGMA journal_mode'), 'wal');
    assert.equal(sql(db, 'PRAGMA user_version'), String(SCHEMA_VERSION));
    s = await start({ dataDir });
    try {
      await sleep(100);
      assert.doesNotMatch(s.stderr(), /migration applied/, `restart applied a migration:\n${s.stderr()}`);
      const h = await api(s.base, 'GET', '/api/v1/health');
      assert.equal(h.body?.database?.schema_version, SCHEMA_VERSION);
    } finally {
      await stop(s);
    }
    assert.equal(sql(db, 'SELECT version, name FROM schema_migrations ORDER BY version'), applied);
    assert.equal(sql(db, 'PRAGMA journal_mode'), 'wal');
  });

  test('a database of a newer schema version is refused and left unchanged', async () => {
    const dataDir = tempDir();
    const db = dbOf(dataDir);
    const s = await start({ dataDir });
    await stop(s);
    sql(db, "INSERT INTO schema_migrations VALUES (9999, '9999_future', '2030-01-01T00:00:00.000Z')");
    const sha = () => createHash('sha256').update(readFileSync(db)).digest('hex');
    const dumpBefore = sql(db, '.dump');
    const shaBefore = sha();

    const r = runBinary([], { dataDir });
    assertFailedStart(r, 'schema version 9999');
    assert.match(r.stderr, /schema version/i, r.stderr);
    assert.match(r.stderr, /9999/, r.stderr);

    assert.equal(sha(), shaBefore, 'the database file changed');
    assert.equal(sql(db, '.dump'), dumpBefore, 'the database content changed');
    assert.equal(sql(db, 'SELECT version FROM schema_migrations ORDER BY version'), [...MIGRATION_NAMES.map((n) => Number(n.slice(0, 4))), 9999].join('\n'));
    assert.equal(sql(db, 'PRAGMA integrity_check'), 'ok');
  });
});

describe('graceful shutdown', () => {
  test('SIGTERM lets in-flight logins finish, exits 0, and checkpoints the WAL', async (t) => {
    const dataDir = tempDir();
    const db = dbOf(dataDir);
    const s = await start({ dataDir });
    try {
      const N = 6;
      let answeredBeforeSignal = 0;
      let signalled = false;
      const logins = Array.from({ length: N }, () =>
        fetch(`${s.base}/api/v1/auth/login`, {
          method: 'POST',
          headers: { 'Content-Type': 'application/json' },
          body: JSON.stringify({ username: 'admin', password: ADMIN_PASSWORD }),
        }).then(async (res) => {
          if (!signalled) answeredBeforeSignal++;
          return { status: res.status, type: res.headers.get('content-type') || '', text: await res.text() };
        }));
      // Long enough for every request to be read by the server, much shorter than N argon2id hashes.
      await sleep(40);
      const t0 = Date.now();
      signalled = true;
      s.proc.kill('SIGTERM');
      const results = await Promise.allSettled(logins);
      const exit = await s.wait();
      const seconds = (Date.now() - t0) / 1000;

      t.diagnostic(`${answeredBeforeSignal} of ${N} answered before SIGTERM; statuses ` +
        `${JSON.stringify(results.map((r) => r.value?.status ?? 'reset'))}; exit after ${seconds} s`);
      assert.ok(answeredBeforeSignal < N, 'every login finished before SIGTERM; the test did not exercise draining');
      const problems = results.filter((r) => r.status === 'rejected').map((r) => String(r.reason?.cause?.code || r.reason));
      assert.deepEqual(problems, [], `in-flight requests were reset by the shutdown\n${s.stderr()}`);
      for (const { value } of results) {
        if (value.status === 200) {
          assert.match(JSON.parse(value.text).token, /^cw_/);
        } else {
          assert.equal(value.status, 503, `in-flight login answered ${value.status}: ${value.text}`);
          assert.match(value.type, /application\/json/);
          assert.equal(JSON.parse(value.text).error.code, 'unavailable');
        }
      }
      assert.ok(results.some((r) => r.value.status === 200), 'no in-flight login completed with 200');
      assert.deepEqual(exit, { code: 0, signal: null }, `exit after SIGTERM: ${JSON.stringify(exit)}\n${s.stderr()}`);
      assert.ok(seconds < 10, `shutdown took ${seconds} s (grace period 10 s)`);
    } finally {
      await stop(s);
    }
    assert.equal(sql(db, 'PRAGMA integrity_check'), 'ok');
    const wal = `${db}-wal`;
    assert.ok(!existsSync(wal) || statSync(wal).size === 0, `${wal} holds ${existsSync(wal) && statSync(wal).size} bytes after shutdown`);
  });
});

describe('health', () => {
  test('GET /api/v1/health needs no auth and reports status, version, uptime and the database', async () => {
    const s = await start({ dataDir: tempDir() });
    try {
      const r = await api(s.base, 'GET', '/api/v1/health');
      assert.equal(r.status, 200, r.text);
      assert.match(r.headers.get('content-type') || '', /^application\/json/);
      assert.equal(r.body.status, 'ok');
      assert.equal(typeof r.body.version, 'string');
      assert.match(r.body.version, /^\d+\.\d+\.\d+/);
      const v = spawnSync(serverBinary, ['--version'], { encoding: 'utf8', env: cleanEnv() });
      assert.ok(v.stdout.includes(r.body.version), `--version says ${v.stdout}, health says ${r.body.version}`);
      assert.equal(typeof r.body.uptime_seconds, 'number');
      assert.ok(Number.isFinite(r.body.uptime_seconds) && r.body.uptime_seconds >= 0);
      assert.deepEqual(r.body.database, { status: 'ok', schema_version: SCHEMA_VERSION });
      await sleep(1100);
      const later = await api(s.base, 'GET', '/api/v1/health');
      assert.ok(later.body.uptime_seconds > r.body.uptime_seconds, 'uptime_seconds does not advance');
    } finally {
      await stop(s);
    }
  });
});
