// cuffwatch-model static-optimization end to end: arm26 with the settings of arm26_Setup_StaticOptimization.xml
// (0.25 .. 0.75 s, 6 Hz low-pass, exponent 2, Thelen muscles read as Millard as OpenSim's test reads them) writes
// OpenSim's two files with its columns and frames, within OpenSim's own criterion (per-column RMS difference below
// 0.04 for activations and 5 N for forces) of its standard; bad flags get a clear message and a non-zero exit.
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

const base = () => ['static-optimization', path.join(arm26, 'arm26.osim'), '--motion', path.join(arm26, 'arm26_InverseKinematics.mot')];

test('static-optimization on arm26 meets OpenSim\'s criterion against its standard', () => {
  assert.ok(existsSync(tool), `cuffwatch-model not built at ${tool}`);
  const dir = mkdtempSync(path.join(tmpdir(), 'cuffwatch-so-'));
  try {
    const prefix = path.join(dir, 'arm26');
    const r = run([...base(), '--lowpass', '6', '--start', '0.25', '--end', '0.75', '--exponent', '2', '--renamed-thelen', '--out-prefix', prefix]);
    assert.equal(r.status, 0, r.stderr);
    assert.match(r.stdout, /wrote 6 activations and forces at 61 frames .*0 not converged/);
    for (const [kind, tol] of [['activation', 0.04], ['force', 5]]) {
      const ours = readTable(`${prefix}_${kind}.sto`);
      const std = readTable(path.join(arm26, `std_Millard2012EquilibriumMuscle_arm26_StaticOptimization_${kind}.sto`));
      assert.deepEqual(ours.columns, std.columns);   // time, TRIlong, TRIlat, TRImed, BIClong, BICshort, BRA
      assert.equal(ours.rows.length, std.rows.length);
      for (let c = 1; c < std.columns.length; ++c) {
        let sq = 0;
        std.rows.forEach((row, f) => {
          assert.ok(Math.abs(ours.rows[f][0] - row[0]) < 1e-12, `time of frame ${f}: ${ours.rows[f][0]} vs ${row[0]}`);
          sq += (ours.rows[f][c] - row[c]) ** 2;
        });
        const rms = Math.sqrt(sq / std.rows.length);
        assert.ok(rms < tol, `${kind} ${std.columns[c]}: RMS difference ${rms} (OpenSim's tolerance ${tol})`);
      }
    }
  } finally {
    rmSync(dir, { recursive: true, force: true });
  }
});

test('static-optimization refuses bad flags and models with a clear message', () => {
  const dir = mkdtempSync(path.join(tmpdir(), 'cuffwatch-so-'));
  try {
    const prefix = path.join(dir, 'x');
    const thelen = run([...base(), '--out-prefix', prefix]);
    assert.equal(thelen.status, 1);
    assert.match(thelen.stderr, /muscle 'TRIlong' \(Thelen2003Muscle\): is not a Millard2012EquilibriumMuscle/);
    assert.ok(!existsSync(`${prefix}_activation.sto`));
    const exponent = run([...base(), '--renamed-thelen', '--exponent', '0.5', '--out-prefix', prefix]);
    assert.equal(exponent.status, 1);
    assert.match(exponent.stderr, /activation exponent 0.5 must be finite and at least 1/);
    const word = run([...base(), '--renamed-thelen', '--exponent', 'two', '--out-prefix', prefix]);
    assert.equal(word.status, 2);
    assert.match(word.stderr, /--exponent needs a number, not 'two'/);
    const noPrefix = run([...base(), '--renamed-thelen']);
    assert.equal(noPrefix.status, 2);
    assert.match(noPrefix.stderr, /usage: .*static-optimization MODEL --motion FILE/s);
  } finally {
    rmSync(dir, { recursive: true, force: true });
  }
});
