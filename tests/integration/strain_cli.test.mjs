// cuffwatch-strain end to end (issue 5): build the generic model's supraspinatus maps and compare the exported
// .npy with OpenSim's passive map (../shared/opensim-reference/strain-maps/SS_0.npy; issue item 1: RMSE ≤ 0.05
// percentage points over the whole grid); render slices to PNG; on a full build, whether the seed's BATON route
// (PE/SE 50,100 → 100,100 → 60,60 → 60,110 at AR −2°) can be joined through cuff cells below 2 % (issue item 4),
// with every printed path checked against the exported cuff map; bad arguments get exit 2 (usage) or 1 (clear
// message) and write nothing; `--aggregate sum` makes a tendon map the sum of its element maps; `fit` stores a
// Gaussian fit per AR slice with an unchanged map.
import { test, before, after } from 'node:test';
import assert from 'node:assert/strict';
import { spawn, spawnSync } from 'node:child_process';
import { existsSync, mkdirSync, mkdtempSync, readFileSync, rmSync, statSync } from 'node:fs';
import { tmpdir } from 'node:os';
import path from 'node:path';
import { repoRoot, serverBinary } from '../support/server.mjs';
import { readNpy } from '../support/files.mjs';

const tool = path.join(path.dirname(serverBinary), '..', 'tools', 'cuffwatch-strain');
const shared = path.join(repoRoot, '..', 'shared');
const model = path.join(shared, 'models', 'ThoracoscapularShoulderModel.osim');

function run(args) {
  return spawnSync(tool, args, { encoding: 'utf8' });
}

const pngSignature = Buffer.from([0x89, 0x50, 0x4e, 0x47, 0x0d, 0x0a, 0x1a, 0x0a]);
function pngSize(bytes) {
  assert.ok(bytes.subarray(0, 8).equals(pngSignature), 'not a PNG signature');
  assert.equal(bytes.subarray(12, 16).toString('latin1'), 'IHDR');
  return { width: bytes.readUInt32BE(16), height: bytes.readUInt32BE(20) };
}

let dir, ssDir, cuffDir;
before(() => {
  assert.ok(existsSync(tool), `cuffwatch-strain not built at ${tool}`);
  dir = mkdtempSync(path.join(tmpdir(), 'cuffwatch-strain-cli-'));
  ssDir = path.join(dir, 'ss');
  cuffDir = path.join(dir, 'cuff');
});
after(() => rmSync(dir, { recursive: true, force: true }));

test('build + export-npy: the supraspinatus map equals OpenSim\'s within 0.05 pp RMSE', () => {
  const r = run(['build', model, '--out', ssDir, '--elements', 'Supraspinatus_A,Supraspinatus_P', '--threads', '2']);
  assert.equal(r.status, 0, r.stderr);
  assert.match(r.stderr, /100\.0 %/);             // the progress report reached the end
  assert.match(r.stderr, /poses\/s/);
  assert.match(r.stdout, /built 3 maps \(77760 poses, 2 threads/);
  const index = JSON.parse(readFileSync(path.join(ssDir, 'index.json'), 'utf8'));
  assert.deepEqual(index.maps.map((m) => m.name), ['Supraspinatus_A', 'Supraspinatus_P', 'supraspinatus']);
  for (const m of index.maps) {
    assert.match(m.cache_key, /^[0-9a-f]{64}$/);
    assert.ok(existsSync(path.join(ssDir, m.file)), m.file);
  }
  assert.match(index.model_sha256, /^[0-9a-f]{64}$/);

  const npy = path.join(dir, 'supraspinatus.npy');
  const e = run(['export-npy', ssDir, '--element', 'supraspinatus', '--out', npy]);
  assert.equal(e.status, 0, e.stderr);
  const ours = readNpy(npy);
  const theirs = readNpy(path.join(shared, 'opensim-reference', 'strain-maps', 'SS_0.npy'));
  assert.deepEqual(ours.shape, [48, 45, 36]);
  assert.deepEqual(theirs.shape, [48, 45, 36]);
  let sq = 0, maxDiff = 0, where = 0;
  for (let n = 0; n < ours.data.length; ++n) {
    const d = Math.abs(ours.data[n] - theirs.data[n]);
    assert.ok(Number.isFinite(ours.data[n]), `value ${n} not finite`);
    sq += d * d;
    if (d > maxDiff) maxDiff = d, where = n;
  }
  const rmse = Math.sqrt(sq / ours.data.length);
  const [i, j, k] = [Math.floor(where / (45 * 36)), Math.floor(where / 36) % 45, where % 36];
  console.log(`supraspinatus vs OpenSim SS_0.npy: RMSE ${rmse.toFixed(4)} pp, max ${maxDiff.toFixed(3)} pp at AR ${-90 + 4 * i}, PE ${-20 + 4 * j}, SE ${4 * k}`);
  assert.ok(rmse <= 0.05, `RMSE ${rmse} pp > 0.05 pp (issue 5 item 1)`);
});

test('render: a PNG of the plot size; another AR gives another picture; off-node AR snaps and says so', () => {
  const a = path.join(dir, 'ss_m2.png'), b = path.join(dir, 'ss_50.png'), c = path.join(dir, 'ss_0.png');
  assert.equal(run(['render', ssDir, '--element', 'supraspinatus', '--ar', '-2', '--out', a]).status, 0);
  assert.equal(run(['render', ssDir, '--element', 'supraspinatus', '--ar', '50', '--out', b]).status, 0);
  const snapped = run(['render', ssDir, '--element', 'supraspinatus', '--ar', '0', '--out', c]);
  assert.equal(snapped.status, 0, snapped.stderr);
  assert.match(snapped.stderr, /AR 0 deg is not a grid node; using the nearest, -2 deg/);
  const pa = readFileSync(a), pb = readFileSync(b);
  // 45 × 36 cells of 8 px plus the margins for title, ticks and legend (src/maps/render.cpp).
  assert.deepEqual(pngSize(pa), { width: 46 + 45 * 8 + 92, height: 36 + 36 * 8 + 38 });
  assert.ok(pa.length > 5000 && pa.length < 500000, `PNG of ${pa.length} bytes`);
  assert.ok(!pa.equals(pb), 'AR -2 and AR 50 rendered the same bytes');
  assert.ok(pa.equals(readFileSync(c)), 'AR 0 did not render the AR -2 node');
  // A fixed colour scale is another picture of the same slice.
  const fixed = path.join(dir, 'ss_fixed.png');
  assert.equal(run(['render', ssDir, '--element', 'supraspinatus', '--ar', '-2', '--scale', '0,10', '--out', fixed]).status, 0);
  assert.ok(!readFileSync(fixed).equals(pa));
});

test('route: the seed\'s BATON waypoints at AR -2 on the passive cuff map, below 2 %', () => {
  const r = run(['build', model, '--out', cuffDir, '--threads', '2']);
  assert.equal(r.status, 0, r.stderr);
  assert.match(r.stdout, /built 13 maps/);
  const npy = path.join(dir, 'cuff.npy');
  assert.equal(run(['export-npy', cuffDir, '--element', 'cuff', '--out', npy]).status, 0);
  const cuff = readNpy(npy);
  let lo = Infinity, hi = -Infinity;
  for (const v of cuff.data) lo = Math.min(lo, v), hi = Math.max(hi, v);
  console.log(`passive cuff map (max over 8 elements): ${lo.toFixed(3)} … ${hi.toFixed(3)} %`);
  // The authors' sum-of-tendons map spans ≈ 1.1–10.9 % (issue 5 item 4): ours, the sum of the four tendon maps.
  const tendons = ['supraspinatus', 'infraspinatus', 'subscapularis', 'teres_minor'].map((t) => {
    const f = path.join(dir, `${t}.npy`);
    assert.equal(run(['export-npy', cuffDir, '--element', t, '--out', f]).status, 0);
    return readNpy(f);
  });
  let slo = Infinity, shi = -Infinity;
  for (let n = 0; n < cuff.data.length; ++n) {
    const sum = tendons.reduce((acc, t) => acc + t.data[n], 0);
    // The cuff map is the maximum over the elements, so it never exceeds the sum of the tendons' maxima.
    assert.ok(cuff.data[n] <= sum + 1e-12 && cuff.data[n] >= Math.max(...tendons.map((t) => t.data[n])) - 1e-12, `value ${n}`);
    slo = Math.min(slo, sum), shi = Math.max(shi, sum);
  }
  console.log(`sum over the four tendon maps: ${slo.toFixed(3)} … ${shi.toFixed(3)} % (authors' sum-of-tendons map ≈ 1.1–10.9 %)`);

  const route = run(['route', cuffDir, '--ar', '-2', '--waypoints', '50,100;100,100;60,60;60,110', '--threshold', '2']);
  console.log(route.stdout + route.stderr);
  assert.ok(route.status === 0 || route.status === 3, route.stderr);
  assert.match(route.stdout, new RegExp(`over the whole map`));
  // Off-node waypoints snap to the nearest node (a tie goes to the lower node, numpy's argmin rule).
  assert.match(route.stderr, /waypoint \(50,100\) snapped to the nearest node \(48, 100\)/);
  const legs = route.stdout.split('\n').filter((l) => l.startsWith('leg '));
  assert.equal(legs.length, 3);
  const iAr = (-2 + 90) / 4;
  for (const leg of legs) {
    if (/NOT joined/.test(leg)) {
      assert.match(leg, /every path peaks at >= [\d.]+ % \(at PE -?\d+, SE \d+ deg\)/);
      continue;
    }
    // Every printed cell is below 2 % on the exported map, and consecutive cells are 4-neighbours.
    const cells = [...leg.matchAll(/\((-?\d+),(\d+)\)/g)].map((m) => [Number(m[1]), Number(m[2])]);
    assert.ok(cells.length >= 2, leg);
    cells.forEach(([pe, se], n) => {
      const v = cuff.at(iAr, (pe + 20) / 4, se / 4);
      assert.ok(v < 2, `PE ${pe} SE ${se}: ${v} % on the path`);
      if (n > 0) assert.equal(Math.abs(pe - cells[n - 1][0]) + Math.abs(se - cells[n - 1][1]), 4, `step to (${pe},${se})`);
    });
  }
  assert.equal(route.status === 0, /route: joined/.test(route.stdout));
});

test('bad arguments: usage errors exit 2, bad values exit 1 with a clear message, and nothing is written', () => {
  const out = path.join(dir, 'never.png');
  const unknown = run(['render', ssDir, '--element', 'Supraspinatus_X', '--ar', '-2', '--out', out]);
  assert.equal(unknown.status, 1);
  assert.match(unknown.stderr, /unknown element.*'Supraspinatus_X'.*Supraspinatus_A/);
  const farAr = run(['render', ssDir, '--element', 'supraspinatus', '--ar', '120', '--out', out]);
  assert.equal(farAr.status, 1);
  assert.match(farAr.stderr, /AR 120 deg is outside the map's grid \(-90 \.\.\. 98 deg\)/);
  const notBuilt = run(['render', ssDir, '--element', 'cuff', '--ar', '-2', '--out', out]);
  assert.equal(notBuilt.status, 1);
  assert.match(notBuilt.stderr, /cuff\.cwmap not found \(maps in .*: .*supraspinatus/);
  const noDir = run(['export-npy', path.join(dir, 'missing'), '--element', 'cuff', '--out', path.join(dir, 'x.npy')]);
  assert.equal(noDir.status, 1);
  assert.match(noDir.stderr, /map directory .*missing not found/);
  const passiveActivation = run(['render', ssDir, '--element', 'supraspinatus', '--ar', '-2', '--activation', '0.2', '--out', out]);
  assert.equal(passiveActivation.status, 1);
  assert.match(passiveActivation.stderr, /passive map/);
  const noModel = run(['build', path.join(dir, 'nope.osim'), '--out', path.join(dir, 'nope')]);
  assert.equal(noModel.status, 1);
  assert.match(noModel.stderr, /model file .*nope\.osim not found/);
  assert.ok(!existsSync(path.join(dir, 'nope')));
  const unknownElementBuild = run(['build', model, '--out', path.join(dir, 'nope'), '--elements', 'Deltoid']);
  assert.equal(unknownElementBuild.status, 1);
  assert.match(unknownElementBuild.stderr, /'Deltoid'/);
  assert.ok(!existsSync(path.join(dir, 'nope')));

  for (const args of [['render', ssDir, '--element', 'supraspinatus', '--out', out],        // no --ar
    ['render', ssDir, '--element', 'supraspinatus', '--ar', 'x', '--out', out],             // not a number
    ['export-npy', ssDir, '--element', 'supraspinatus'],                                    // no --out
    ['build', model, '--out', path.join(dir, 'nope'), '--threads', '0'],
    ['route', ssDir, '--ar', '-2', '--waypoints', '50;100'],                               // checked before the map is read
    ['render', ssDir, '--element', 'supraspinatus', '--ar', '-2', '--out', out, '--colour', 'red'],
    ['frobnicate', ssDir], []]) {
    const r = run(args);
    assert.equal(r.status, 2, `${args.join(' ')}: ${r.stderr}`);
    assert.match(r.stderr, /usage: cuffwatch-strain/);
  }
  assert.ok(!existsSync(out));
  assert.ok(!existsSync(path.join(dir, 'nope')));
});

// A .cwmap's JSON header and where its float64 block starts (docs/maps.md, "The map file").
function readMapHeader(file) {
  const b = readFileSync(file);
  const length = Number(b.readBigUInt64LE(12));
  return { header: JSON.parse(b.subarray(20, 20 + length).toString('utf8')), bytes: b, dataStart: 20 + length };
}

test('build --aggregate sum: the tendon map is the sum of its element maps, and the stored map says sum', () => {
  const sumDir = path.join(dir, 'ss_sum');
  const r = run(['build', model, '--out', sumDir, '--elements', 'supraspinatus', '--aggregate', 'sum', '--threads', '2']);
  assert.equal(r.status, 0, r.stderr);
  assert.match(r.stdout, /supraspinatus\s+sum\s/);
  const index = JSON.parse(readFileSync(path.join(sumDir, 'index.json'), 'utf8'));
  assert.deepEqual(index.maps.map((m) => [m.name, m.aggregate]),
    [['Supraspinatus_A', 'element'], ['Supraspinatus_P', 'element'], ['supraspinatus', 'sum']]);
  assert.equal(readMapHeader(path.join(sumDir, 'supraspinatus.cwmap')).header.info.aggregate, 'sum');
  const maps = ['Supraspinatus_A', 'Supraspinatus_P', 'supraspinatus'].map((n) => {
    const f = path.join(dir, `sum_${n}.npy`);
    assert.equal(run(['export-npy', sumDir, '--element', n, '--out', f]).status, 0);
    return readNpy(f).data;
  });
  let strictlyAbove = 0;
  for (let n = 0; n < maps[2].length; ++n) {
    // The builder adds in element order, A then P: the same double as A + P here, bit for bit.
    assert.equal(maps[2][n], maps[0][n] + maps[1][n], `value ${n}`);
    if (maps[2][n] > Math.max(maps[0][n], maps[1][n])) ++strictlyAbove;
  }
  assert.ok(strictlyAbove > 0, 'the sum map equals the max map everywhere: not a sum');
  // The default is still the maximum: the tendon map of the first build is max(A, P).
  const maxIndex = JSON.parse(readFileSync(path.join(ssDir, 'index.json'), 'utf8'));
  assert.equal(maxIndex.maps.find((m) => m.name === 'supraspinatus').aggregate, 'max');
  // An aggregate outside the vocabulary is refused with the accepted names; nothing is written.
  const bad = run(['build', model, '--out', path.join(dir, 'nope'), '--elements', 'supraspinatus', '--aggregate', 'mean']);
  assert.equal(bad.status, 1);
  assert.match(bad.stderr, /unknown aggregate 'mean' \(accepted: max, sum\)/);
  assert.ok(!existsSync(path.join(dir, 'nope')));
});

test('build --cache: the second run reuses the cached map set (no rebuild) and writes identical files', () => {
  const cache = path.join(dir, 'cache');
  const args = (out) => ['build', model, '--out', out, '--elements', 'supraspinatus', '--threads', '2', '--cache', cache];
  const first = run(args(path.join(dir, 'cached_1')));
  assert.equal(first.status, 0, first.stderr);
  assert.match(first.stderr, /100\.0 %/);   // built, through a build job, with the progress report
  const built = first.stderr.match(/map set ([0-9a-f]{64}) built into the cache/);
  assert.ok(built, first.stderr);
  const key = built[1];
  // The set in the cache (docs/strain.md): <cache>/<key>/ with one file per map and the manifest, written last.
  const manifest = JSON.parse(readFileSync(path.join(cache, key, 'manifest.json'), 'utf8'));
  assert.equal(manifest.key, key);
  assert.deepEqual(manifest.maps.map((m) => m.name), ['Supraspinatus_A', 'Supraspinatus_P', 'supraspinatus']);
  const second = run(args(path.join(dir, 'cached_2')));
  assert.equal(second.status, 0, second.stderr);
  assert.match(second.stderr, new RegExp(`map set ${key} is in the cache .*: reused, not rebuilt`));
  assert.doesNotMatch(second.stderr, /progress|poses\/s\s+ETA/);
  for (const f of ['Supraspinatus_A.cwmap', 'Supraspinatus_P.cwmap', 'supraspinatus.cwmap', 'index.json'])
    assert.ok(readFileSync(path.join(dir, 'cached_1', f)).equals(readFileSync(path.join(dir, 'cached_2', f))), `${f} differs`);
  // The maps equal a build without the cache, byte for byte (index.json differs there: its timing is the run's).
  for (const f of ['Supraspinatus_A.cwmap', 'Supraspinatus_P.cwmap', 'supraspinatus.cwmap'])
    assert.ok(readFileSync(path.join(ssDir, f)).equals(readFileSync(path.join(dir, 'cached_2', f))), `${f} differs from the direct build`);
  // Another spec (the sum aggregate) is another set: built, not reused.
  const sum = run([...args(path.join(dir, 'cached_sum')), '--aggregate', 'sum']);
  assert.equal(sum.status, 0, sum.stderr);
  assert.doesNotMatch(sum.stderr, /reused/);
  assert.doesNotMatch(sum.stderr, new RegExp(key));
});

test('build --cache --fit: the set\'s fit phase in the cache, one fit file per map listed in fits.json; the maps untouched', () => {
  // The teres minor: its element and its tendon's map (2 maps × 48 AR slices on the standard grid).
  const cache = path.join(dir, 'cache_fit');
  const args = (out) => ['build', model, '--out', out, '--elements', 'TeresMinor', '--threads', '2', '--cache', cache];
  const plain = run(args(path.join(dir, 'fit_plain')));
  assert.equal(plain.status, 0, plain.stderr);
  const key = plain.stderr.match(/map set ([0-9a-f]{64}) built into the cache/)[1];
  assert.ok(!existsSync(path.join(cache, key, 'fits.json')), 'without --fit the maps alone are stored');
  const manifestBefore = readFileSync(path.join(cache, key, 'manifest.json'));
  const fitted = run([...args(path.join(dir, 'fit_after')), '--fit']);
  assert.equal(fitted.status, 0, fitted.stderr);
  assert.match(fitted.stderr, /reused, not rebuilt/);
  assert.match(fitted.stderr, /fits ready \(2\/2 maps\)/);
  const fits = JSON.parse(readFileSync(path.join(cache, key, 'fits.json'), 'utf8'));
  assert.equal(fits.format, 'cuffwatch.map_set_fits');
  assert.deepEqual(fits.maps.map((m) => m.name).sort(), ['TeresMinor', 'teres_minor']);
  for (const m of fits.maps) {
    assert.equal(m.K, 3);
    assert.equal(m.file, `${m.name}.cwfit`);
    assert.equal(statSync(path.join(cache, key, m.file)).size, m.bytes);
    // The fit alone, not a second copy of the map beside it.
    const mapBytes = statSync(path.join(cache, key, `${m.name}.cwmap`)).size;
    assert.ok(m.bytes * 50 < mapBytes, `${m.name}: fit file ${m.bytes} bytes, map file ${mapBytes}`);
    assert.ok(m.max_rmse > 0 && m.max_rmse <= 0.3, `${m.name}: max RMSE ${m.max_rmse} pp`);
  }
  assert.ok(readFileSync(path.join(cache, key, 'manifest.json')).equals(manifestBefore), 'the set\'s maps are the ones stored first');
  // --out gets each map with its stored fit (what the API serves for the set); the map's values are unchanged.
  const outIndex = JSON.parse(readFileSync(path.join(dir, 'fit_after', 'index.json'), 'utf8'));
  assert.deepEqual(outIndex.maps.map((m) => m.fit_K), [3, 3]);
  assert.match(fitted.stderr, /2 of 2 maps written with their Gaussian fits/);
  for (const name of ['TeresMinor', 'teres_minor']) {
    const withFit = readMapHeader(path.join(dir, 'fit_after', `${name}.cwmap`));
    const plainMap = readMapHeader(path.join(dir, 'fit_plain', `${name}.cwmap`));
    assert.equal(plainMap.header.fit, undefined, 'before the fit phase the maps are written without one');
    assert.equal(withFit.header.fit.K, 3);
    assert.equal(withFit.header.fit.slice_count, 48);
    const n = 48 * 45 * 36 * 8;
    assert.ok(withFit.bytes.subarray(withFit.dataStart, withFit.dataStart + n)
      .equals(plainMap.bytes.subarray(plainMap.dataStart, plainMap.dataStart + n)), `${name}: values differ`);
  }
  // Fitted already: a second --fit has nothing to do.
  const again = run([...args(path.join(dir, 'fit_again')), '--fit']);
  assert.equal(again.status, 0, again.stderr);
  assert.match(again.stderr, /fits ready \(2\/2 maps\)/);
});

test('fit: every AR slice of a map file fitted, progress shown, the fit stored with the unchanged map', () => {
  const input = path.join(ssDir, 'Supraspinatus_A.cwmap');
  const fitDir = path.join(dir, 'fitted');
  mkdirSync(fitDir);
  const out = path.join(fitDir, 'Supraspinatus_A.cwmap');
  const r = run(['fit', input, '--k', '1', '--threads', '2', '--out', out]);
  assert.equal(r.status, 0, r.stderr);
  assert.match(r.stderr, /fit pass 0: +100\.0 %/);
  assert.match(r.stdout, /Supraspinatus_A: K = 1, 48 slices, RMSE per slice max [\d.]+ percent \(AR -?\d+ deg\), mean [\d.]+ percent/);
  console.log(r.stdout.trim());
  const before = readMapHeader(input), after = readMapHeader(out);
  assert.equal(before.header.fit, undefined);
  assert.equal(after.header.fit.K, 1);
  assert.equal(after.header.fit.slice_count, 48);
  assert.deepEqual(after.header.fit.normalisation, { pe_scale_deg: 160, se_scale_deg: 144 });
  assert.equal(after.header.fit.value_count, 48 * 10);
  // The map's values are the input's bytes; the fit's rows follow them, then the 32-byte checksum.
  const n = 48 * 45 * 36 * 8;
  assert.ok(after.bytes.subarray(after.dataStart, after.dataStart + n).equals(before.bytes.subarray(before.dataStart, before.dataStart + n)));
  assert.equal(after.bytes.length - after.dataStart - n - 32, 48 * 10 * 8);
  // Each slice's stored RMSE (column 'rmse') is a finite, small, non-negative error; max |err| ≥ RMSE.
  const cols = after.header.fit.columns;
  const rows = new Float64Array(after.bytes.buffer.slice(after.bytes.byteOffset + after.dataStart + n, after.bytes.byteOffset + after.bytes.length - 32));
  for (let s = 0; s < 48; ++s) {
    const rmse = rows[s * cols.length + cols.indexOf('rmse')], maxAbs = rows[s * cols.length + cols.indexOf('max_abs')];
    assert.ok(Number.isFinite(rmse) && rmse >= 0 && rmse < 1 && maxAbs >= rmse, `slice ${s}: rmse ${rmse}, max ${maxAbs}`);
  }
  // The file with its fit is still a map to every other command: its export equals the unfitted map's.
  const [fitted, plain] = [[fitDir, 'ssa_fitted.npy'], [ssDir, 'ssa_plain.npy']].map(([d, f]) => {
    assert.equal(run(['export-npy', d, '--element', 'Supraspinatus_A', '--out', path.join(dir, f)]).status, 0);
    return readFileSync(path.join(dir, f));
  });
  assert.ok(fitted.equals(plain));
  for (const args of [['fit', input, '--k', '0', '--out', out], ['fit', input, '--k', '2.5', '--out', out], ['fit', input]]) {
    const bad = run(args);
    assert.equal(bad.status, 2, `${args.join(' ')}: ${bad.stderr}`);
  }
  const missing = run(['fit', path.join(dir, 'none.cwmap'), '--out', path.join(dir, 'none_fit.cwmap')]);
  assert.equal(missing.status, 1);
  assert.match(missing.stderr, /none\.cwmap: cannot open the file/);
  assert.ok(!existsSync(path.join(dir, 'none_fit.cwmap')));
});

test('Ctrl-C cancels a build: exit 130, said on stderr, nothing written', async () => {
  const out = path.join(dir, 'cancelled');
  const child = spawn(tool, ['build', model, '--out', out, '--threads', '2']);
  let stderr = '';
  child.stderr.on('data', (d) => { stderr += d; });
  // The full build takes ~2.5 s on 2 threads: interrupt it once the first progress line shows it is under way.
  await new Promise((resolve) => {
    const check = () => (/progress/.test(stderr) ? resolve() : setTimeout(check, 20));
    check();
  });
  child.kill('SIGINT');
  const code = await new Promise((resolve) => child.on('close', resolve));
  assert.equal(code, 130, stderr);
  assert.match(stderr, /build cancelled after \d+ of 77760 poses; nothing written/);
  assert.ok(!existsSync(out), 'a cancelled build created its output directory');
});

test('Ctrl-C cancels a build through --cache: exit 130, nothing in the cache that looks like a set', async () => {
  const out = path.join(dir, 'cancelled_cached'), cache = path.join(dir, 'cancel_cache');
  const child = spawn(tool, ['build', model, '--out', out, '--threads', '2', '--cache', cache]);
  let stderr = '';
  child.stderr.on('data', (d) => { stderr += d; });
  await new Promise((resolve) => {
    const check = () => (/progress/.test(stderr) ? resolve() : setTimeout(check, 20));
    check();
  });
  child.kill('SIGINT');
  const code = await new Promise((resolve) => child.on('close', resolve));
  assert.equal(code, 130, stderr);
  assert.match(stderr, /build cancelled after \d+ of 77760 poses; nothing written/);
  assert.ok(!existsSync(out), 'a cancelled build created its output directory');
  // The staging directory is gone and no <key>/ was made (docs/strain.md, "Crash behaviour").
  const { readdirSync } = await import('node:fs');
  assert.deepEqual(readdirSync(cache), []);
});
