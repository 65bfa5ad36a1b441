// The README's run command (scripts/run) starts a server that serves the login page and the health check.
// Extra flags after scripts/run go to the server, so the test picks a free port and its own data dir.
import { test } from 'node:test';
import assert from 'node:assert/strict';
import { spawn } from 'node:child_process';
import { mkdtempSync, rmSync, statSync } from 'node:fs';
import { tmpdir } from 'node:os';
import path from 'node:path';
import { repoRoot } from '../support/server.mjs';

test('scripts/run serves the login page and /api/v1/health', { timeout: 300000 }, async () => {
  const dataDir = mkdtempSync(path.join(tmpdir(), 'cuffwatch-run-'));
  const env = { ...process.env };
  for (const k of Object.keys(env)) if (k.startsWith('CUFFWATCH_')) delete env[k];
  const proc = spawn('bash', [path.join(repoRoot, 'scripts', 'run'), '--port', '0', '--data-dir', dataDir],
    { cwd: repoRoot, env, stdio: ['ignore', 'pipe', 'pipe'] });
  let out = '', err = '';
  proc.stdout.on('data', (d) => { out += d; });
  proc.stderr.on('data', (d) => { err += d; });
  const exited = new Promise((r) => proc.on('exit', (code, signal) => r({ code, signal })));
  try {
    const base = await new Promise((resolve, reject) => {
      const timer = setTimeout(() => reject(new Error(`no listening line\n${out}\n${err}`)), 240000);
      proc.stdout.on('data', () => {
        const m = out.match(/^listening on (http:\/\/\S+)$/m);
        if (m) { clearTimeout(timer); resolve(m[1]); }
      });
      exited.then((e) => { clearTimeout(timer); reject(new Error(`scripts/run exited ${JSON.stringify(e)}\n${out}\n${err}`)); });
    });
    const page = await fetch(base + '/');
    assert.equal(page.status, 200);
    assert.match(page.headers.get('content-type'), /^text\/html/);
    const html = await page.text();
    assert.match(html, /<script type="module" src="\/js\/app\.js"><\/script>/);
    assert.match(html, /cuffwatch/i);
    const health = await fetch(base + '/api/v1/health');
    assert.equal(health.status, 200);
    const body = await health.json();
    assert.equal(body.status, 'ok');
    assert.equal(body.database.status, 'ok');
    // First start without CUFFWATCH_ADMIN_PASSWORD: the generated password is in a file only its owner reads.
    assert.match(out, new RegExp(`password is in ${path.join(dataDir, 'initial-admin-password')}`));
    assert.equal(statSync(path.join(dataDir, 'initial-admin-password')).mode & 0o777, 0o600);
  } finally {
    proc.kill('SIGTERM');
    const r = await exited;
    rmSync(dataDir, { recursive: true, force: true });
    assert.equal(r.code, 0, `server exit ${JSON.stringify(r)}\n${err.slice(-2000)}`);
  }
});
