// cuffwatch-model inverse-dynamics end to end: arm26 with the settings of arm26_Setup_InverseDynamics.xml
// (0 .. 1 s, 6 Hz low-pass) writes OpenSim's columns and frames, within the bar (1 % of each column's
// range) of OpenSim's std_arm26_InverseDynamics.sto; bad flags get a clear message and a non-zero exit.
import { test } from 'node:test';
import assert from 'node:assert/strict';
import { spawnSync } from 'node:child_process';
import { existsSync, mkdtempSync, readFileSync, rmSync } from 'node:fs';
import { tmpdir } from 'node:os';
import path from 'node:path';
import { repoRoot, serverBinary } from '../support/server.mjs';
import { readTable } from '../support/files.mjs';

const tool = path.join(path.dirname(serverBinary), '..', 'tools', 'cuffwatch-model');
const arm26 = path.join(repoRoot, '..', 'shared', 'opensim-reference', 'arm26');

function run(args) {
  return spawnSync(tool, args, { encoding: 'utf8' });
}

test('inverse-dynamics on arm26 matches OpenSim within 1 % of range', () => {
  assert.ok(existsSync(tool), `cuffwatch-model not built at ${tool}`);
  const dir = mkdtempSync(path.join(tmpdir(), 'cuffwatch-id-'));
  try {
    const out = path.join(dir, 'id.sto');
    const r = run(['inverse-dynamics', path.join(arm26, 'arm26.osim'), '--motion', path.join(arm26, 'arm26_InverseKinematics.mot'),
      '--lowpass', '6', '--start', '0', '--end', '1', '--out', out]);
    assert.equal(r.status, 0, r.stderr);
    assert.match(r.stdout, /wrote 2 generalised forces at 121 frames/);
    const ours = readTable(out);
    const std = readTable(path.join(arm26, 'std_arm26_InverseDynamics.sto'));
    assert.deepEqual(ours.columns, std.columns);   // time, r_shoulder_elev_moment, r_elbow_flex_moment
    assert.equal(ours.rows.length, std.rows.length);
    for (let c = 1; c < std.columns.length; ++c) {
      const col = std.rows.map((row) => row[c]);
      const range = Math.max(...col) - Math.min(...col);
      let worst = 0;
      std.rows.forEach((row, f) => {
        assert.ok(Math.abs(ours.rows[f][0] - row[0]) < 1e-12, `time of frame ${f}: ${ours.rows[f][0]} vs ${row[0]}`);
        worst = Math.max(worst, Math.abs(ours.rows[f][c] - row[c]));
      });
      assert.ok(worst <= 0.01 * range, `${std.columns[c]}: ${worst} N·m off, ${(100 * worst / range).toFixed(3)} % of range`);
    }
  } finally {
    rmSync(dir, { recursive: true, force: true });
  }
});

test('inverse-dynamics refuses bad flags with a clear message', () => {
  const dir = mkdtempSync(path.join(tmpdir(), 'cuffwatch-id-'));
  try {
    const base = ['inverse-dynamics', path.join(arm26, 'arm26.osim'), '--motion', path.join(arm26, 'arm26_InverseKinematics.mot')];
    const nyquist = run([...base, '--lowpass', '70', '--out', path.join(dir, 'a.sto')]);
    assert.equal(nyquist.status, 1);
    assert.match(nyquist.stderr, /low-pass cutoff 70 Hz is not below the Nyquist frequency/);
    assert.ok(!existsSync(path.join(dir, 'a.sto')));
    const word = run([...base, '--lowpass', 'six', '--out', path.join(dir, 'b.sto')]);
    assert.equal(word.status, 2);
    assert.match(word.stderr, /--lowpass needs a number, not 'six'/);
    const noOut = run(base);
    assert.equal(noOut.status, 2);
    assert.match(noOut.stderr, /usage: .*inverse-dynamics MODEL --motion FILE/s);
    const backwards = run([...base, '--start', '0.8', '--end', '0.2', '--out', path.join(dir, 'c.sto')]);
    assert.equal(backwards.status, 1);
    assert.match(backwards.stderr, /start time 0.8 s is after end time 0.2 s/);
  } finally {
    rmSync(dir, { recursive: true, force: true });
  }
});
