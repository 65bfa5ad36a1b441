// cuffwatch-rmr end to end (issue 6): a synthesised loaded abduction (2 s at 100 Hz, 200 frames: plane_elv 20°,
// shoulder_elv raised 15° → 95°, axial_rot 0; 2 kg at the elbow brace, 19.6 N down on the ulna, sampled at 50 Hz)
// through the CLI writes the three .sto files (columns, 200 frames, no NaN) and exports the frames; the SciPy SLSQP
// script (tools/rmr_slsqp.py, the authors' formulation) solves the same frames. Where both converge on the same
// problem: with the authors' ftol 1e-6 every frame that differs by more than 1e-3 has a higher SciPy objective (it
// stopped early), and with ftol 1e-10 the activations agree within 1e-3 everywhere (issue 6, must-show 4). Both
// solvers' convergence counts and total times are printed.
// Bad input: a missing file, a missing coordinate column, a bad loads file or load body, bad flags give exit 1 or 2
// and a message naming what is wrong; a NaN in the motion is a status on its frame, not a failed run.
import { test, before, after } from 'node:test';
import assert from 'node:assert/strict';
import { spawnSync } from 'node:child_process';
import { existsSync, mkdtempSync, readFileSync, rmSync, writeFileSync } from 'node:fs';
import { tmpdir } from 'node:os';
import path from 'node:path';
import { repoRoot, serverBinary } from '../support/server.mjs';
import { readTable } from '../support/files.mjs';

const tool = path.join(path.dirname(serverBinary), '..', 'tools', 'cuffwatch-rmr');
const model = path.join(repoRoot, '..', 'shared', 'models', 'right_arm_GH_full_scaled_preservingMass_muscles.osim');
const productModel = path.join(repoRoot, 'data', 'models', 'right_arm_scaled_muscles.cwmodel.json');
const script = path.join(repoRoot, 'tools', 'rmr_slsqp.py');

function run(args) {
  return spawnSync(tool, args, { encoding: 'utf8' });
}

// A .sto (version 1) with the given columns; rows of numbers (or strings such as 'nan').
function writeSto(file, name, columns, rows, inDegrees) {
  const header = `${name}\nversion=1\nnRows=${rows.length}\nnColumns=${columns.length + 1}\ninDegrees=${inDegrees ? 'yes' : 'no'}\nendheader\n`;
  writeFileSync(file, header + ['time', ...columns].join('\t') + '\n' + rows.map((r) => r.join('\t')).join('\n') + '\n');
}

const FRAMES = 200, RATE = 100;
function abductionRows({ drop, nanAt } = {}) {
  const rows = [];
  for (let k = 0; k < FRAMES; ++k) {
    const t = k / RATE;
    const se = 15 + 80 * (1 - Math.cos((Math.PI * t) / 2)) / 2;
    const row = [t, 20, se, 0];
    if (nanAt === k) row[2] = 'nan';
    rows.push(row);
  }
  const columns = ['plane_elv', 'shoulder_elv', 'axial_rot'];
  if (drop) {
    const i = columns.indexOf(drop);
    columns.splice(i, 1);
    rows.forEach((r) => r.splice(i + 1, 1));
  }
  return { columns, rows };
}
function writeMotion(file, options) {
  const { columns, rows } = abductionRows(options);
  writeSto(file, 'abduction', columns, rows, true);
}
function writeLoads(file, { until = 2.0, columns = ['force_x', 'force_y', 'force_z', 'point_x', 'point_y', 'point_z'] } = {}) {
  const rows = [];
  for (let k = 0; k * 0.02 <= until + 1e-12; ++k) {
    const all = { force_x: 0, force_y: -2 * 9.80665, force_z: 0, point_x: 0, point_y: -0.02, point_z: 0 };
    rows.push([k * 0.02, ...columns.map((c) => all[c])]);
  }
  writeSto(file, 'brace', columns, rows, false);
}

let dir, motion, loads;
before(() => {
  assert.ok(existsSync(tool), `cuffwatch-rmr not built at ${tool}`);
  dir = mkdtempSync(path.join(tmpdir(), 'cuffwatch-rmr-cli-'));
  motion = path.join(dir, 'abduction.sto');
  loads = path.join(dir, 'brace.sto');
  writeMotion(motion);
  writeLoads(loads);
});
after(() => rmSync(dir, { recursive: true, force: true }));

test('loaded abduction: the three files, the frame export, and SciPy SLSQP agreeing within 1e-3', (t) => {
  const prefix = path.join(dir, 'abd');
  const frames = path.join(dir, 'frames.jsonl');
  const r = run([model, '--motion', motion, '--loads', loads, '--load-body', 'ulna', '--out-prefix', prefix, '--export-frames', frames]);
  assert.ok(r.status === 0 || r.status === 3, `exit ${r.status}: ${r.stderr}`);
  assert.match(r.stdout, /wrote 22 activations, 3 reserves and the GH reaction at 200 frames \(t = 0 \.\. 1\.99 s\)/);
  console.log(r.stdout.trim());

  const exported = readFileSync(frames, 'utf8').trim().split('\n').map((l) => JSON.parse(l));
  assert.equal(exported.length, FRAMES);
  const columns = exported[0].columns;
  assert.equal(columns.length, 25);
  const muscles = columns.slice(0, exported[0].num_muscles);
  assert.equal(muscles.length, 22);
  for (const f of exported) {
    assert.equal(f.status, 'ok', `frame ${f.frame}: ${f.message}`);
    assert.equal(f.A_acc.length, 3);
    assert.equal(f.A_acc[0].length, 25);
    assert.equal(f.A_F.length, 3);
    assert.ok(Math.abs(f.theta_max * 180 / Math.PI - 19.03) < 0.01, `theta_max ${f.theta_max}`);
  }

  const act = readTable(`${prefix}_activation.sto`);
  assert.deepEqual(act.columns, ['time', ...muscles]);
  const res = readTable(`${prefix}_reserves.sto`);
  assert.deepEqual(res.columns, ['time', ...columns.slice(22)]);
  const gh = readTable(`${prefix}_gh.sto`);
  assert.deepEqual(gh.columns, ['time', 'gh_force_x', 'gh_force_y', 'gh_force_z', 'cone_angle_deg', 'cone_limit_deg', 'frame_status', 'outcome',
    'iterations', 'solve_ms', 'build_ms']);
  const ghText = readFileSync(`${prefix}_gh.sto`, 'utf8');
  assert.match(ghText, /frame_status: 0 ok, 1 invalid_state/);
  assert.match(ghText, /outcome: 0 solved, 1 solved_retry, 2 kept_previous, 3 refused/);
  for (const table of [act, res, gh]) {
    assert.equal(table.rows.length, FRAMES);
    table.rows.forEach((row, k) => {
      assert.ok(Math.abs(row[0] - k / RATE) < 1e-12, `time of frame ${k}: ${row[0]}`);
      assert.ok(row.every(Number.isFinite), `frame ${k} has a value that is not finite: ${row}`);
    });
  }
  for (const row of act.rows) for (const a of row.slice(1)) assert.ok(a >= 0 && a <= 1, `activation ${a}`);
  // Where our solve converged with the cone on, the GH reaction is inside the cone (0.1°, must-show 2's bar).
  for (const row of gh.rows) if (row[7] <= 1) assert.ok(row[4] <= row[5] + 0.1, `cone angle ${row[4]}° > limit ${row[5]}° at t = ${row[0]}`);

  // The SciPy script with the authors' settings (ftol 1e-6), then converged tightly (ftol 1e-10).
  const slsqp = (name, extra) => {
    const out = path.join(dir, name);
    const py = spawnSync('/usr/bin/python3', [script, frames, '--out', out, ...extra], { encoding: 'utf8' });
    assert.equal(py.status, 0, py.stderr);
    const theirs = readFileSync(out, 'utf8').trim().split('\n').map((l) => JSON.parse(l));
    assert.equal(theirs.length, FRAMES);
    return { summary: JSON.parse(py.stdout), theirs };
  };
  // Our own comparison, frame by frame, where both converged on the same problem (a frame one of them solved only
  // with the retry band has a band five times wider: a different problem, counted apart).
  const converged = (f) => ['solved', 'solved_retry'].includes(f.ours.outcome);
  const objective = (f, x) => f.weights.reduce((s, w, i) => s + w * x[i] * x[i], 0);
  const compare = ({ theirs }) => {
    const c = { both: 0, otherBand: 0, worst: 0, worstFrame: -1, beyond: [] };
    exported.forEach((f, k) => {
      const s = theirs[k];
      assert.equal(s.frame, f.frame);
      if (!s.success || !converged(f)) return;
      if (s.retry !== (f.ours.outcome === 'solved_retry')) return void ++c.otherBand;
      ++c.both;
      let d = 0;
      for (let i = 0; i < 22; ++i) d = Math.max(d, Math.abs(s.x[i] - f.ours.x[i]));
      if (d > c.worst) [c.worst, c.worstFrame] = [d, f.frame];
      if (d > 1e-3) c.beyond.push({ frame: f.frame, d, dObjective: objective(f, s.x) - objective(f, f.ours.x) });
    });
    return c;
  };
  const authors = slsqp('scipy.jsonl', []);
  const a = compare(authors);
  const oursConverged = exported.filter(converged).length;
  const oursSeconds = exported.reduce((s, f) => s + f.ours.solve_seconds, 0);
  const scipySeconds = authors.theirs.reduce((s, f) => s + (f.seconds ?? 0), 0);
  const line = `RMR cross-check on ${FRAMES} frames (loaded abduction, cone on): converged ours ${oursConverged} ` +
    `(${exported.filter((f) => f.ours.outcome === 'solved_retry').length} with the retry band), SciPy SLSQP ${authors.summary.scipy.converged} ` +
    `(${authors.summary.scipy.solved_retry} with the retry band); same problem in both ${a.both}, max |Δa| ${a.worst.toExponential(2)} ` +
    `(frame ${a.worstFrame}), ${a.beyond.length} beyond 1e-3 [${a.beyond.map((b) => `${b.frame}: ${b.d.toExponential(2)}, SciPy's objective ` +
    `${b.dObjective > 0 ? '+' : ''}${b.dObjective.toExponential(1)}`).join('; ')}]; total solve time ours ${(oursSeconds * 1e3).toFixed(1)} ms, ` +
    `SciPy ${(scipySeconds * 1e3).toFixed(1)} ms (×${(scipySeconds / oursSeconds).toFixed(0)})`;
  console.log(line);
  t.diagnostic(line);
  assert.equal(authors.summary.both_converged, a.both);
  assert.ok(a.both >= FRAMES / 2, `only ${a.both} frames converged on the same problem in both solvers: too few to compare`);
  // With ftol 1e-6 SLSQP may stop a few iterations early: where it differs from us by more than 1e-3 it must be
  // because its objective is higher than ours (ours the better minimiser of the same convex problem), ...
  for (const b of a.beyond) assert.ok(b.dObjective > 0, `frame ${b.frame}: |Δa| ${b.d} with SciPy's objective not above ours (${b.dObjective})`);
  // ... and converged tightly, SLSQP lands on our solution within 1e-3 on every such frame (issue 6, must-show 4).
  const tight = compare(slsqp('scipy_tight.jsonl', ['--ftol', '1e-10']));
  const tightLine = `SciPy SLSQP with ftol 1e-10: same problem in both ${tight.both}, max |Δa| ${tight.worst.toExponential(2)} (frame ${tight.worstFrame})`;
  console.log(tightLine);
  t.diagnostic(tightLine);
  assert.ok(tight.both >= FRAMES / 2, `only ${tight.both} frames to compare at ftol 1e-10`);
  assert.ok(tight.worst < 1e-3, `activations differ by ${tight.worst} at frame ${tight.worstFrame} (bar 1e-3, issue 6 must-show 4)`);
});

test('without --loads and with --no-cone on the product model file: runs, cone off in the header', () => {
  const prefix = path.join(dir, 'nocone');
  const r = run([productModel, '--motion', motion, '--no-cone', '--lowpass', '-1', '--out-prefix', prefix]);
  assert.ok(r.status === 0 || r.status === 3, `exit ${r.status}: ${r.stderr}`);
  assert.match(r.stdout, /cone off/);
  assert.match(readFileSync(`${prefix}_gh.sto`, 'utf8'), /cone: off/);
  assert.equal(readTable(`${prefix}_activation.sto`).rows.length, FRAMES);
});

test('a NaN in the motion is a status on its frame; the run goes on and writes no NaN', () => {
  const nanMotion = path.join(dir, 'nan.sto');
  writeMotion(nanMotion, { nanAt: 57 });
  const prefix = path.join(dir, 'nan');
  const r = run([model, '--motion', nanMotion, '--out-prefix', prefix]);
  assert.equal(r.status, 3, r.stderr);
  assert.match(r.stderr, /t = 0\.57 s: refused: .*invalid_state.*shoulder_elv/);
  const gh = readTable(`${prefix}_gh.sto`);
  assert.equal(gh.rows.length, FRAMES);
  const status = gh.columns.indexOf('frame_status'), outcome = gh.columns.indexOf('outcome');
  gh.rows.forEach((row, k) => {
    assert.equal(row[status], k === 57 ? 1 : 0, `frame_status of frame ${k}`);
    if (k === 57) assert.equal(row[outcome], 3);
  });
  for (const file of ['activation', 'reserves', 'gh'])
    for (const row of readTable(`${prefix}_${file}.sto`).rows) assert.ok(row.every(Number.isFinite), `${file}: ${row}`);
});

test('bad input: exit 1 or 2 with a message naming the file, column or body', () => {
  const prefix = path.join(dir, 'bad');
  const missingModel = run([path.join(dir, 'nope.osim'), '--motion', motion, '--out-prefix', prefix]);
  assert.equal(missingModel.status, 1);
  assert.match(missingModel.stderr, /nope\.osim/);
  const missingMotion = run([model, '--motion', path.join(dir, 'nope.sto'), '--out-prefix', prefix]);
  assert.equal(missingMotion.status, 1);
  assert.match(missingMotion.stderr, /nope\.sto/);

  const noAxial = path.join(dir, 'no_axial.sto');
  writeMotion(noAxial, { drop: 'axial_rot' });
  const column = run([model, '--motion', noAxial, '--out-prefix', prefix]);
  assert.equal(column.status, 1);
  assert.match(column.stderr, /no_axial\.sto: no column for the free coordinate 'axial_rot'/);

  const noForceZ = path.join(dir, 'no_fz.sto');
  writeLoads(noForceZ, { columns: ['force_x', 'force_y'] });
  const fz = run([model, '--motion', motion, '--loads', noForceZ, '--load-body', 'ulna', '--out-prefix', prefix]);
  assert.equal(fz.status, 1);
  assert.match(fz.stderr, /no_fz\.sto: no column force_z/);
  const partial = path.join(dir, 'partial.sto');
  writeLoads(partial, { columns: ['force_x', 'force_y', 'force_z', 'point_x'] });
  const pt = run([model, '--motion', motion, '--loads', partial, '--load-body', 'ulna', '--out-prefix', prefix]);
  assert.equal(pt.status, 1);
  assert.match(pt.stderr, /partial\.sto: no column point_y, point_z \(point_x\/_y\/_z come all three or not at all\)/);
  const short = path.join(dir, 'short.sto');
  writeLoads(short, { until: 1.0 });
  const cover = run([model, '--motion', motion, '--loads', short, '--load-body', 'ulna', '--out-prefix', prefix]);
  assert.equal(cover.status, 1);
  assert.match(cover.stderr, /short\.sto: the load covers t = 0 \.\. 1 s, the motion t = 0 \.\. 1\.99 s/);
  const body = run([model, '--motion', motion, '--loads', loads, '--load-body', 'elbow', '--out-prefix', prefix]);
  assert.equal(body.status, 1);
  assert.match(body.stderr, /the load's body 'elbow' is not in model .*\(bodies: thorax, clavicle, scapula, humerus, ulna, radius, hand\)/);
  assert.ok(!existsSync(`${prefix}_activation.sto`), 'a refused run wrote files');

  const noBody = run([model, '--motion', motion, '--loads', loads, '--out-prefix', prefix]);
  assert.equal(noBody.status, 2);
  assert.match(noBody.stderr, /--loads and --load-body go together/);
  const lowpass = run([model, '--motion', motion, '--lowpass', 'fast', '--out-prefix', prefix]);
  assert.equal(lowpass.status, 2);
  assert.match(lowpass.stderr, /--lowpass needs a number of Hz/);
  const usage = run([model, '--motion', motion]);
  assert.equal(usage.status, 2);
  assert.match(usage.stderr, /usage: cuffwatch-rmr MODEL --motion FILE/);
});
