// cuffwatch-model strain end to end: tendon strain of every muscle of the generic shoulder model at a few poses
// of the map grid, against OpenSim's passive supraspinatus map (../shared/opensim-reference/strain-maps/SS_0.npy:
// the maximum over Supraspinatus_A/P, a slack tendon stored as 0). Bar: 0.25 pp at each pose — the largest
// difference anywhere on the map is 0.22 pp (tests/unit/strain_reference_test.cpp, RMSE 0.03 pp). Activation
// raises the strain; bad flags get a clear message and a non-zero exit.
import { test } from 'node:test';
import assert from 'node:assert/strict';
import { spawnSync } from 'node:child_process';
import { existsSync, mkdtempSync, readFileSync, rmSync, writeFileSync } from 'node:fs';
import { tmpdir } from 'node:os';
import path from 'node:path';
import { repoRoot, serverBinary } from '../support/server.mjs';
import { readTable, readNpy } from '../support/files.mjs';

const tool = path.join(path.dirname(serverBinary), '..', 'tools', 'cuffwatch-model');
const shared = path.join(repoRoot, '..', 'shared');
const model = path.join(shared, 'models', 'ThoracoscapularShoulderModel.osim');

// Grid nodes [AR index, PE index, SE index]: AR = −90 + 4i, PE = −20 + 4j, SE = 4k degrees.
const nodes = [[22, 15, 23], [30, 24, 6], [10, 5, 30], [40, 30, 12], [24, 10, 2], [35, 40, 33]];

function writeMotion(file) {
  const rows = nodes.map(([i, j, k], f) => `${(f * 0.1).toFixed(1)}\t${-20 + 4 * j}\t${4 * k}\t${-90 + 4 * i}`);
  writeFileSync(file, ['grid_poses', 'version=1', `nRows=${rows.length}`, 'nColumns=4', 'inDegrees=yes', 'endheader',
    'time\tplane_elv\tshoulder_elv\taxial_rot', ...rows, ''].join('\n'));
}

function run(args) {
  return spawnSync(tool, args, { encoding: 'utf8' });
}

test('strain at grid poses matches OpenSim\'s passive supraspinatus map', () => {
  assert.ok(existsSync(tool), `cuffwatch-model not built at ${tool}`);
  const dir = mkdtempSync(path.join(tmpdir(), 'cuffwatch-strain-'));
  try {
    const motion = path.join(dir, 'poses.mot');
    writeMotion(motion);
    const out = path.join(dir, 'strain.sto');
    const r = run(['strain', model, '--motion', motion, '--out', out]);
    assert.equal(r.status, 0, r.stderr);
    assert.match(r.stdout, /tendon strain \(percent\) of 31 muscles at 6 frames/);
    // The generic model's two rigid-tendon serratus elements have a tendon slack length of 0: no strain, said so.
    assert.match(r.stderr, /SerratusAnterior_I left out: .*tendon_slack_length must be positive/);
    const table = readTable(out);
    const a = table.columns.indexOf('/forceset/Supraspinatus_A|tendon_strain_percent');
    const p = table.columns.indexOf('/forceset/Supraspinatus_P|tendon_strain_percent');
    assert.ok(a > 0 && p > 0, table.columns.join(' '));
    const ss = readNpy(path.join(shared, 'opensim-reference', 'strain-maps', 'SS_0.npy'));
    assert.deepEqual(ss.shape, [48, 45, 36]);
    nodes.forEach(([i, j, k], f) => {
      const ours = Math.max(0, table.rows[f][a], table.rows[f][p]);   // the map's convention: slack stored as 0
      const theirs = ss.at(i, j, k);
      assert.ok(Math.abs(ours - theirs) <= 0.25, `AR ${-90 + 4 * i} PE ${-20 + 4 * j} SE ${4 * k}: ${ours} % vs OpenSim ${theirs} %`);
    });
  } finally {
    rmSync(dir, { recursive: true, force: true });
  }
});

test('strain grows with activation, and bad flags are refused', () => {
  const dir = mkdtempSync(path.join(tmpdir(), 'cuffwatch-strain-'));
  try {
    const motion = path.join(dir, 'poses.mot');
    writeMotion(motion);
    const passive = path.join(dir, 'passive.sto'), active = path.join(dir, 'active.sto');
    assert.equal(run(['strain', model, '--motion', motion, '--out', passive]).status, 0);
    assert.equal(run(['strain', model, '--motion', motion, '--activation', '0.3', '--out', active]).status, 0);
    const lo = readTable(passive), hi = readTable(active);
    const c = lo.columns.indexOf('/forceset/Infraspinatus_I|tendon_strain_percent');
    let grew = 0;
    lo.rows.forEach((row, f) => {
      assert.ok(hi.rows[f][c] >= row[c] - 1e-9, `frame ${f}: ${hi.rows[f][c]} < ${row[c]}`);
      if (hi.rows[f][c] > row[c] + 0.1) ++grew;
    });
    assert.ok(grew >= 3, `activation 0.3 raised the infraspinatus strain at only ${grew} of 6 poses`);

    const bad = run(['strain', model, '--motion', motion, '--activation', '2', '--out', path.join(dir, 'x.sto')]);
    assert.equal(bad.status, 2);
    assert.match(bad.stderr, /--activation needs a number in \[0, 1\]/);
    assert.ok(!existsSync(path.join(dir, 'x.sto')));
    const noOut = run(['strain', model, '--motion', motion]);
    assert.equal(noOut.status, 2);
    assert.match(noOut.stderr, /usage: cuffwatch-model/);
    const thelen = run(['strain', path.join(shared, 'opensim-reference', 'arm26', 'arm26.osim'), '--motion', motion, '--out', path.join(dir, 'y.sto')]);
    assert.equal(thelen.status, 1);
    assert.match(thelen.stderr, /Thelen2003Muscle/);
  } finally {
    rmSync(dir, { recursive: true, force: true });
  }
});
