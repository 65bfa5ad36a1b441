// Starts the real cuffwatch server on a free loopback port with its own temporary data directory,
// and stops it again (also when a test fails: call stop() from an after/finally hook).
import { spawn } from 'node:child_process';
import { mkdtempSync, rmSync, existsSync, readdirSync } from 'node:fs';
import { tmpdir } from 'node:os';
import path from 'node:path';
import { fileURLToPath } from 'node:url';

export const repoRoot = path.resolve(path.dirname(fileURLToPath(import.meta.url)), '..', '..');
export const serverBinary = process.env.CUFFWATCH_BIN || path.join(repoRoot, 'build', 'server', 'cuffwatch');
export const artifactsDir = path.join(repoRoot, 'tests', 'artifacts');

export const ADMIN_PASSWORD = 'admin-password-for-tests';

/** The migrations a fresh server applies (migrations/NNNN_name.sql, names without .sql, in order) and the schema
 * version it then reports (the number of the last one). */
export const MIGRATION_NAMES = readdirSync(path.join(repoRoot, 'migrations'))
  .filter((f) => /^\d{4}_.*\.sql$/.test(f)).sort().map((f) => f.slice(0, -4));
export const SCHEMA_VERSION = Number(MIGRATION_NAMES[MIGRATION_NAMES.length - 1].slice(0, 4));

/**
 * options.dataDir: reuse a directory (for restart tests); default: a fresh temp dir.
 * options.env: extra environment variables (e.g. CUFFWATCH_AUTH_TOKEN_TTL_SECONDS).
 * options.args: extra command-line flags (e.g. ['--no-demo']).
 * options.adminPassword: CUFFWATCH_ADMIN_PASSWORD; null to let the server generate one.
 * Returns { base, port, dataDir, adminPassword, proc, stdout(), stderr(), stop(), kill(), wait() }.
 */
export async function startServer(options = {}) {
  if (!existsSync(serverBinary)) throw new Error(`server binary not found at ${serverBinary}: build first`);
  const dataDir = options.dataDir || mkdtempSync(path.join(tmpdir(), 'cuffwatch-test-'));
  const ownsDir = !options.dataDir;
  const adminPassword = options.adminPassword === undefined ? ADMIN_PASSWORD : options.adminPassword;
  const env = { ...process.env, ...(options.env || {}) };
  for (const k of Object.keys(env)) if (k.startsWith('CUFFWATCH_') && !(options.env && k in options.env)) delete env[k];
  if (adminPassword !== null) env.CUFFWATCH_ADMIN_PASSWORD = adminPassword;
  const args = ['--host', '127.0.0.1', '--port', '0', '--data-dir', dataDir, ...(options.args || [])];
  const proc = spawn(serverBinary, args, { env, stdio: ['ignore', 'pipe', 'pipe'] });
  let out = '', err = '';
  proc.stdout.on('data', (d) => { out += d; });
  proc.stderr.on('data', (d) => { err += d; });
  const exited = new Promise((resolve) => proc.on('exit', (code, signal) => resolve({ code, signal })));

  const base = await new Promise((resolve, reject) => {
    const timer = setTimeout(() => reject(new Error(`server did not start in 20 s\nstdout:\n${out}\nstderr:\n${err}`)), 20000);
    const check = () => {
      const m = out.match(/^listening on (http:\/\/[^\s]+)$/m);
      if (m) { clearTimeout(timer); resolve(m[1]); }
    };
    proc.stdout.on('data', check);
    exited.then(({ code, signal }) => { clearTimeout(timer); reject(new Error(`server exited (${code ?? signal}) before listening\nstdout:\n${out}\nstderr:\n${err}`)); });
  });
  const port = Number(new URL(base).port);
  let stopped = false;
  const finish = async (signal) => {
    if (!stopped && proc.exitCode === null && proc.signalCode === null) proc.kill(signal);
    stopped = true;
    const timer = setTimeout(() => proc.kill('SIGKILL'), 15000);
    const result = await exited;
    clearTimeout(timer);
    return result;
  };
  return {
    base, port, dataDir, adminPassword, proc,
    stdout: () => out, stderr: () => err,
    /** graceful stop (SIGTERM); removes a temp data dir this call created unless keepData */
    async stop({ keepData = false } = {}) {
      const r = await finish('SIGTERM');
      if (ownsDir && !keepData) rmSync(dataDir, { recursive: true, force: true });
      return r;
    },
    /** SIGKILL, keeps the data dir */
    kill: () => finish('SIGKILL'),
    wait: () => exited,
  };
}

/** JSON request helper: returns { status, headers, body (parsed JSON or null), text }. */
export async function api(base, method, url, { token, body, headers = {}, raw } = {}) {
  const h = { ...headers };
  if (token) h.Authorization = `Bearer ${token}`;
  let payload;
  if (raw !== undefined) payload = raw;
  else if (body !== undefined) { payload = JSON.stringify(body); h['Content-Type'] ??= 'application/json'; }
  const res = await fetch(base + url, { method, headers: h, body: payload });
  const text = await res.text();
  let parsed = null;
  try { parsed = text ? JSON.parse(text) : null; } catch { parsed = null; }
  return { status: res.status, headers: res.headers, body: parsed, text };
}

export async function login(base, username, password) {
  const r = await api(base, 'POST', '/api/v1/auth/login', { body: { username, password } });
  if (r.status !== 200) throw new Error(`login ${username} failed: ${r.status} ${r.text}`);
  return r.body.token;
}
