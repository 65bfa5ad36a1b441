// Crash durability: the server is SIGKILLed while 200 patient creations are in flight. Every creation that
// was acknowledged with a 2xx must survive the crash, the database must stay intact, and every stored
// patient must have its patient.create audit row (the audit is written in the same transaction).
// The kill/restart cycle runs three times on the same data directory.
import { test, after } from 'node:test';
import assert from 'node:assert/strict';
import { mkdtempSync, rmSync } from 'node:fs';
import { execFileSync } from 'node:child_process';
import { tmpdir } from 'node:os';
import path from 'node:path';
import { startServer, api, login, ADMIN_PASSWORD } from '../support/server.mjs';

const CYCLES = 3;
const REQUESTS = 200;

const dataDir = mkdtempSync(path.join(tmpdir(), 'cuffwatch-durability-'));
const dbPath = path.join(dataDir, 'cuffwatch.sqlite3');
const running = new Set();

after(async () => {
  for (const s of running) await s.kill().catch(() => {});
  rmSync(dataDir, { recursive: true, force: true });
});

async function start() {
  const s = await startServer({ dataDir, adminPassword: ADMIN_PASSWORD, args: ['--no-demo'] });
  running.add(s);
  return s;
}

async function stopGracefully(s) {
  const r = await s.stop({ keepData: true });
  running.delete(s);
  return r;
}

async function killHard(s) {
  const r = await s.kill();
  running.delete(s);
  return r;
}

function sql(query) {
  return execFileSync('sqlite3', [dbPath, query], { encoding: 'utf8' }).trim();
}

async function allPseudonyms(base, token) {
  const seen = new Set();
  let cursor = null;
  for (let page = 0; page < 1000; page++) {
    const qs = new URLSearchParams({ limit: '200', archived: 'all' });
    if (cursor) qs.set('cursor', cursor);
    const r = await api(base, 'GET', `/api/v1/patients?${qs}`, { token });
    assert.equal(r.status, 200, `listing patients failed: ${r.status} ${r.text}`);
    for (const p of r.body.items) seen.add(p.pseudonym);
    cursor = r.body.next_cursor;
    if (!cursor) return seen;
  }
  throw new Error('patient list did not end');
}

function patientBody(pseudonym, i) {
  return {
    pseudonym,
    name: `Durability Patient ${i}`,
    date_of_birth: '1970-01-01',
    sex: ['female', 'male', 'other', 'unknown'][i % 4],
    affected_side: ['left', 'right', 'both'][i % 3],
  };
}

test(`acknowledged patient creations survive SIGKILL (${CYCLES} kill/restart cycles)`, { timeout: 120000 }, async (t) => {
  const runId = Date.now().toString(36);
  let totalAcknowledged = 0;

  // A kill is triggered by the Nth acknowledgement, but responses already buffered in the client still
  // arrive afterwards; now and then every request has been answered by then. Such an attempt is still
  // checked for durability, but does not count as one of the CYCLES crash cycles (at most MAX_ATTEMPTS).
  const MAX_ATTEMPTS = 3 * CYCLES;
  let landed = 0;
  for (let cycle = 1; landed < CYCLES; cycle++) {
    assert.ok(cycle <= MAX_ATTEMPTS,
      `the kill landed while requests were in flight in only ${landed} of ${MAX_ATTEMPTS} attempts (needed ${CYCLES})`);
    const prefix = `D${cycle}-${runId}-`;
    const server = await start();
    const token = await login(server.base, 'admin', ADMIN_PASSWORD);

    // Kill after a random number of acknowledgements between 50 and 100.
    const killAfter = 50 + Math.floor(Math.random() * 51);
    const acknowledged = [];
    const otherStatuses = [];
    let killing = null;
    const pseudonyms = Array.from({ length: REQUESTS }, (_, i) => `${prefix}${i}`);
    const results = await Promise.allSettled(pseudonyms.map(async (pseudonym, i) => {
      const res = await fetch(`${server.base}/api/v1/patients`, {
        method: 'POST',
        headers: { Authorization: `Bearer ${token}`, 'Content-Type': 'application/json' },
        body: JSON.stringify(patientBody(pseudonym, i)),
      });
      // The status line arrived: for a 2xx the server has acknowledged (committed) the creation.
      if (res.status >= 200 && res.status < 300) {
        acknowledged.push(pseudonym);
        if (acknowledged.length >= killAfter && !killing) killing = killHard(server);
      } else {
        otherStatuses.push(res.status);
      }
      await res.text().catch(() => {});
      return res.status;
    }));
    if (!killing) killing = killHard(server);
    const exit = await killing;
    assert.equal(exit.signal, 'SIGKILL', `cycle ${cycle}: the server was not killed by SIGKILL: ${JSON.stringify(exit)}`);

    const failed = results.filter((r) => r.status === 'rejected').length;
    assert.ok(acknowledged.length >= 1, `cycle ${cycle}: no request succeeded before the kill`);
    // The kill landed while requests were in flight: at least one was never answered.
    if (failed >= 1) landed++;
    else t.diagnostic(`cycle ${cycle}: all ${REQUESTS} requests were answered before the kill took effect; not counted`);
    assert.deepEqual(otherStatuses.filter((s) => s >= 500 && s !== 503), [],
      `cycle ${cycle}: unexpected server errors before the kill`);
    totalAcknowledged += acknowledged.length;
    t.diagnostic(`cycle ${cycle}: kill after ${killAfter} acks; ${acknowledged.length} acknowledged, ${failed} unanswered, ` +
      `other statuses ${JSON.stringify(otherStatuses)}`);

    // Restart on the same data directory: the admin exists already, the same password works.
    const restarted = await start();
    try {
      const token2 = await login(restarted.base, 'admin', ADMIN_PASSWORD);
      const present = await allPseudonyms(restarted.base, token2);
      const lost = acknowledged.filter((p) => !present.has(p));
      assert.deepEqual(lost, [], `cycle ${cycle}: ${lost.length} acknowledged creations were lost by the crash`);
      for (const p of acknowledged.slice(0, 5)) {
        const r = await api(restarted.base, 'GET', `/api/v1/patients?q=${encodeURIComponent(p)}&archived=all&limit=200`, { token: token2 });
        assert.equal(r.status, 200);
        assert.ok(r.body.items.some((x) => x.pseudonym === p), `cycle ${cycle}: search for ${p} does not find it`);
      }
      // All earlier cycles' acknowledged patients are still there too.
      const allMine = [...present].filter((p) => p.includes(`-${runId}-`)).length;
      assert.ok(allMine >= totalAcknowledged, `only ${allMine} patients of this run stored, ${totalAcknowledged} acknowledged`);

      // Readable while the server runs (WAL readers do not block).
      assert.equal(sql('PRAGMA integrity_check'), 'ok', `cycle ${cycle}: integrity_check failed with the restarted server running`);
      const rows = Number(sql(`SELECT COUNT(*) FROM patients WHERE pseudonym LIKE '${prefix}%'`));
      assert.ok(rows >= acknowledged.length, `cycle ${cycle}: ${rows} patient rows < ${acknowledged.length} acknowledged`);
      t.diagnostic(`cycle ${cycle}: ${rows} rows stored`);
      assert.ok(rows <= REQUESTS, `cycle ${cycle}: ${rows} patient rows for ${REQUESTS} requests`);
      const withoutAudit = Number(sql(
        `SELECT COUNT(*) FROM patients p WHERE p.pseudonym LIKE '${prefix}%' AND NOT EXISTS (` +
        `SELECT 1 FROM audit_log a WHERE a.action = 'patient.create' AND a.target_type = 'patient' AND a.target_id = p.id)`));
      assert.equal(withoutAudit, 0, `cycle ${cycle}: ${withoutAudit} of ${rows} stored patients have no patient.create audit row`);
      const auditRows = Number(sql(
        `SELECT COUNT(*) FROM audit_log WHERE action = 'patient.create' AND target_ref LIKE '${prefix}%'`));
      assert.equal(auditRows, rows, `cycle ${cycle}: ${auditRows} patient.create audit rows for ${rows} stored patients`);
      const orphanAudit = Number(sql(
        `SELECT COUNT(*) FROM audit_log a WHERE a.action = 'patient.create' AND a.target_ref LIKE '${prefix}%' ` +
        `AND NOT EXISTS (SELECT 1 FROM patients p WHERE p.id = a.target_id AND p.pseudonym = a.target_ref)`));
      assert.equal(orphanAudit, 0, `cycle ${cycle}: patient.create audit rows without their patient`);
    } finally {
      const r = await stopGracefully(restarted);
      assert.equal(r.code, 0, `cycle ${cycle}: restarted server did not exit cleanly: ${JSON.stringify(r)}\n${restarted.stderr()}`);
    }
    assert.equal(sql('PRAGMA integrity_check'), 'ok', `cycle ${cycle}: integrity_check failed after stopping the server`);
  }
  assert.equal(landed, CYCLES);
});
