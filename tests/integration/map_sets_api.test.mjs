// Strain-map sets over the API (issue 5): a build is a background job with progress; two identical requests share
// one job; a ready set serves PE × SE slices as JSON, float32 and PNG and the zones of a slice; the slices are the
// model core's maps (the supraspinatus slice matches OpenSim's published SS_0 map); a cancelled build leaves
// nothing; a server killed mid-build finishes the build after restart, and a finished set is found again without
// rebuilding. Every map of a set is stored with its Gaussian fit, served per slice (the fit's value at the nodes is
// the slice's within the fit's stated max error; a patient's fit is the stored one × the tendon's multiplier).
// Bad requests get clear 4xx answers and change nothing.
import { test, describe, before, after } from 'node:test';
import assert from 'node:assert/strict';
import path from 'node:path';
import { rmSync } from 'node:fs';
import { readNpy } from '../support/files.mjs';
import { repoRoot } from '../support/server.mjs';
import { bootServer, shutdown, call, serverErrors, assertError, sleep, sql, count, createPatient, userWithToken, uniq, header } from './lib/fixtures.mjs';

const GENERIC = 'thoracoscapular_generic.cwmodel.json';
// A coarse grid (AR −90, −2, 86; PE/SE every 16°) keeps the job tests to a second or two; the OpenSim check
// uses the standard grid.
const COARSE = { ar: { start_deg: -90, step_deg: 88, count: 3 }, pe: { start_deg: -20, step_deg: 16, count: 12 }, se: { start_deg: 0, step_deg: 16, count: 9 } };

let ctx;
let generic;
const leftovers = [];   // data dirs of killed servers (a killed server cannot remove its own)

async function waitFinal(id, { timeoutMs = 120_000 } = {}) {
  const seen = [];
  const t0 = Date.now();
  for (;;) {
    const r = await call(ctx.base, 'GET', `/api/v1/map-sets/${id}`, { token: ctx.adminToken });
    assert.equal(r.status, 200, r.text);
    seen.push(r.body);
    if (!['queued', 'building'].includes(r.body.status)) return { set: r.body, seen };
    if (Date.now() - t0 > timeoutMs) throw new Error(`map set ${id} still ${r.body.status} after ${timeoutMs} ms`);
    await sleep(100);
  }
}

// Polls a ready set until its fit phase is over (docs/api.md: `fits.status`); only the fit tests wait for it.
async function waitFits(id, { timeoutMs = 300_000 } = {}) {
  const t0 = Date.now();
  for (;;) {
    const r = await call(ctx.base, 'GET', `/api/v1/map-sets/${id}`, { token: ctx.adminToken });
    assert.equal(r.status, 200, r.text);
    assert.equal(r.body.status, 'ready', r.text);
    if (!['pending', 'fitting'].includes(r.body.fits.status)) return r.body;
    if (Date.now() - t0 > timeoutMs) throw new Error(`map set ${id} fits still ${r.body.fits.status} after ${timeoutMs} ms`);
    await sleep(250);
  }
}

// The served fit's closed form (docs/api.md, "Fit of a slice"): offset + Σ A·exp(−(x−x0)²/(2σx²) − (y−y0)²/(2σy²)),
// x = PE / axes.x.scale_deg, y = SE / axes.y.scale_deg.
function fitValue(fit, pe, se) {
  const x = pe / fit.axes.x.scale_deg, y = se / fit.axes.y.scale_deg;
  let v = fit.offset;
  for (const c of fit.components) v += c.A * Math.exp(-((x - c.x0) ** 2) / (2 * c.sigma_x ** 2) - ((y - c.y0) ** 2) / (2 * c.sigma_y ** 2));
  return v;
}

// Every `step`-th node of a slice response: |fit − value| within the fit's max error (1e-9 for the rounding of the
// JSON numbers and of the evaluation order).
function assertFitMatchesSlice(fit, slice, step = 3) {
  let checked = 0;
  for (let j = 0; j < slice.pe.count; j += step) {
    for (let k = 0; k < slice.se.count; k += step) {
      const pe = slice.pe.start_deg + j * slice.pe.step_deg, se = slice.se.start_deg + k * slice.se.step_deg;
      const d = Math.abs(fitValue(fit, pe, se) - slice.values[j][k]);
      assert.ok(d <= fit.max_abs_error_pp + 1e-9, `${fit.map} AR ${fit.ar_deg}: PE ${pe} SE ${se}: fit ${fitValue(fit, pe, se)}, slice ${slice.values[j][k]} (max error ${fit.max_abs_error_pp})`);
      checked++;
    }
  }
  assert.ok(checked > 10);
}

function parseF32(buf) {
  const n = buf.readUInt32LE(0);
  const header = JSON.parse(buf.subarray(4, 4 + n).toString('utf8'));
  assert.equal((4 + n) % 4, 0, 'values start 4-byte aligned');
  const values = new Float32Array(buf.buffer.slice(buf.byteOffset + 4 + n, buf.byteOffset + buf.length));
  return { header, values };
}

async function getBinary(url) {
  const res = await fetch(ctx.base + url, { headers: { Authorization: `Bearer ${ctx.adminToken}` } });
  return { status: res.status, type: res.headers.get('content-type'), buf: Buffer.from(await res.arrayBuffer()) };
}

before(async () => {
  ctx = await bootServer();
  const models = await call(ctx.base, 'GET', '/api/v1/models', { token: ctx.adminToken });
  assert.equal(models.status, 200, models.text);
  generic = models.body.items.find((m) => m.file_name === GENERIC);
  assert.ok(generic, `the shipped generic model is listed: ${models.text}`);
});

after(async () => {
  await shutdown(ctx);
  for (const d of leftovers) rmSync(d, { recursive: true, force: true });
  assert.deepEqual(serverErrors, [], 'no request answered 5xx');
});

describe('a passive map set of the generic model', () => {
  let set;

  test('is built as a background job whose progress rises to 100 %; a second identical request joins the job', async () => {
    const first = await call(ctx.base, 'POST', '/api/v1/map-sets', { token: ctx.adminToken, body: { model_id: generic.id } });
    assert.equal(first.status, 202, first.text);
    assert.ok(['queued', 'building'].includes(first.body.status));
    assert.equal(first.headers.get('location'), `/api/v1/map-sets/${first.body.id}`);
    assert.deepEqual(first.body.maps, ['Supraspinatus_A', 'Supraspinatus_P', 'Infraspinatus_S', 'Infraspinatus_I', 'TeresMinor',
      'Subscapularis_S', 'Subscapularis_M', 'Subscapularis_I', 'supraspinatus', 'infraspinatus', 'subscapularis', 'teres_minor', 'cuff']);
    assert.equal(first.body.aggregate, 'max');
    assert.deepEqual(first.body.grid.ar, { start_deg: -90, step_deg: 4, count: 48 });
    const again = await call(ctx.base, 'POST', '/api/v1/map-sets', { token: ctx.adminToken, body: { model_id: generic.id, elements: ['cuff'] } });
    assert.equal(again.body.id, first.body.id, 'the same spec (cuff = all 8 elements) is the same set');
    assert.equal(again.body.cache_key, first.body.cache_key);

    // The maps (≈ 5 s on 2 cores) and then their Gaussian fits (docs/strain.md, "Fits of a set").
    const { set: done, seen } = await waitFinal(first.body.id, { timeoutMs: 600_000 });
    assert.equal(done.status, 'ready', JSON.stringify(done));
    assert.equal(done.progress.percent, 100);
    const percents = seen.map((s) => s.progress.percent);
    for (let i = 1; i < percents.length; i++) assert.ok(percents[i] >= percents[i - 1], `progress never goes back: ${percents}`);
    const fitting = seen.find((s) => s.status === 'building' && s.progress.phase === 'fit' && s.progress.fits_done > 0);
    if (fitting) {
      assert.equal(fitting.progress.poses_done, fitting.progress.poses_total, 'the fit comes after the maps');
      assert.equal(fitting.progress.fits_total, 13 * 48 * 2, '13 maps × 48 AR slices × (greedy + 1 warm pass), docs/strain.md');
      assert.ok(fitting.progress.percent < 100);
      assert.ok(fitting.progress.eta_seconds === null || fitting.progress.eta_seconds >= 0);
    }
    const building = seen.find((s) => s.status === 'building' && s.progress.poses_per_second > 0);
    if (building) {
      assert.ok(building.progress.poses_total === 48 * 45 * 36 * 1 || building.progress.poses_total % (48 * 45 * 36) === 0);
      assert.ok(building.progress.eta_seconds === null || building.progress.eta_seconds >= 0);
    }
    assert.ok(done.started_at && done.finished_at);
    set = done;

    const cached = await call(ctx.base, 'POST', '/api/v1/map-sets', { token: ctx.adminToken, body: { model_id: generic.id } });
    assert.equal(cached.status, 200, 'a ready set is answered at once');
    assert.equal(cached.body.id, set.id);
    const byDefault = await call(ctx.base, 'POST', '/api/v1/map-sets', { token: ctx.adminToken, body: {} });
    assert.equal(byDefault.body.id, set.id, 'no model_id: the default model for strain, the generic one');
  });

  test('its supraspinatus slice at AR −2° is OpenSim\'s SS_0 map there (within the map bar of issue 5)', async () => {
    const r = await call(ctx.base, 'GET', `/api/v1/map-sets/${set.id}/maps/supraspinatus?ar=-2`, { token: ctx.adminToken });
    assert.equal(r.status, 200, r.text);
    assert.equal(r.body.ar_deg, -2);
    assert.equal(r.body.activation, null);
    assert.deepEqual(r.body.pe, { start_deg: -20, step_deg: 4, count: 45 });
    assert.equal(r.body.values.length, 45);
    assert.equal(r.body.values[0].length, 36);
    // ../shared/opensim-reference/strain-maps/SS_0.npy, [AR][PE][SE]; AR −2° is index 22. Over the whole grid the
    // core matches it with RMSE 0.0285 pp and max 0.227 pp (docs/strain.md); one slice must stay inside that max.
    const ref = readNpy(path.join(repoRoot, '..', 'shared', 'opensim-reference', 'strain-maps', 'SS_0.npy'));
    let worst = 0;
    for (let j = 0; j < 45; j++) for (let k = 0; k < 36; k++) worst = Math.max(worst, Math.abs(r.body.values[j][k] - ref.at(22, j, k)));
    assert.ok(worst <= 0.23, `largest difference to OpenSim on this slice: ${worst} pp`);
  });

  test('off-node AR snaps to the nearest node; the float32 and PNG forms carry the same slice', async () => {
    const json = await call(ctx.base, 'GET', `/api/v1/map-sets/${set.id}/maps/cuff?ar=-0.9`, { token: ctx.adminToken });
    assert.equal(json.body.ar_deg, -2, '−0.9° is nearest the node −2°');
    const tie = await call(ctx.base, 'GET', `/api/v1/map-sets/${set.id}/maps/cuff?ar=0`, { token: ctx.adminToken });
    assert.equal(tie.body.ar_deg, -2, '0° lies half-way between −2° and 2°: the lower node');
    const f32 = await getBinary(`/api/v1/map-sets/${set.id}/maps/cuff?ar=-2&format=f32`);
    assert.equal(f32.status, 200);
    assert.equal(f32.type, 'application/octet-stream');
    const { header, values } = parseF32(f32.buf);
    assert.equal(header.format, 'cuffwatch-slice-f32');
    assert.equal(header.layout, '[PE][SE]');
    assert.equal(values.length, 45 * 36);
    for (let j = 0; j < 45; j++) for (let k = 0; k < 36; k++) assert.equal(values[j * 36 + k], Math.fround(json.body.values[j][k]));
    assert.equal(header.max, json.body.max);
    const png = await getBinary(`/api/v1/map-sets/${set.id}/maps/cuff?ar=-2&format=png`);
    assert.equal(png.status, 200);
    assert.equal(png.type, 'image/png');
    assert.deepEqual([...png.buf.subarray(0, 8)], [0x89, 0x50, 0x4e, 0x47, 0x0d, 0x0a, 0x1a, 0x0a]);
    assert.equal(png.buf.readUInt32BE(16), 498, 'PNG width (docs/maps.md: a standard slice is 498 × 362)');
    assert.equal(png.buf.readUInt32BE(20), 362);
  });

  test('each map\'s range over the set is stated (what a viewer colours every slice by)', async () => {
    const r = await call(ctx.base, 'GET', `/api/v1/map-sets/${set.id}`, { token: ctx.adminToken });
    assert.deepEqual(Object.keys(r.body.ranges).sort(), [...r.body.maps].sort());
    let lo = Infinity, hi = -Infinity;
    for (let i = 0; i < 48; i++) {
      const s = await call(ctx.base, 'GET', `/api/v1/map-sets/${set.id}/maps/supraspinatus?ar=${-90 + 4 * i}`, { token: ctx.adminToken });
      lo = Math.min(lo, s.body.min);
      hi = Math.max(hi, s.body.max);
    }
    assert.deepEqual(r.body.ranges.supraspinatus, { min: lo, max: hi }, 'the range is the min/max over all 48 AR slices');
  });

  test('the zones of a slice hold every node above the unsafe threshold', async () => {
    const [slice, zones] = await Promise.all([
      call(ctx.base, 'GET', `/api/v1/map-sets/${set.id}/maps/cuff?ar=-2`, { token: ctx.adminToken }),
      call(ctx.base, 'GET', `/api/v1/map-sets/${set.id}/maps/cuff/zones?ar=-2`, { token: ctx.adminToken }),
    ]);
    assert.equal(zones.status, 200, zones.text);
    assert.deepEqual(zones.body.thresholds, { unsafe: 2, damped: 1.5 });
    let unsafe = 0;
    for (let j = 0; j < 45; j++) {
      for (let k = 0; k < 36; k++) {
        if (slice.body.values[j][k] <= 2) continue;
        unsafe++;
        const pe = -20 + 4 * j, se = 4 * k;
        const inside = zones.body.zones.some(({ ellipse: e }) => {
          const a = (e.angle_deg * Math.PI) / 180;
          const u = (pe - e.centre_pe_deg) * Math.cos(a) + (se - e.centre_se_deg) * Math.sin(a);
          const v = -(pe - e.centre_pe_deg) * Math.sin(a) + (se - e.centre_se_deg) * Math.cos(a);
          return (u / e.semi_axis_a_deg) ** 2 + (v / e.semi_axis_b_deg) ** 2 < 1;
        });
        assert.ok(inside, `node PE ${pe} SE ${se} (${slice.body.values[j][k]} %) lies in a zone`);
      }
    }
    assert.equal(zones.body.unsafe_cells, unsafe);
  });

  test('every map holds its Gaussian fit: the fit of a slice equals the slice at its nodes within its max error', async () => {
    const t = { token: ctx.adminToken };
    const now = await call(ctx.base, 'GET', `/api/v1/map-sets/${set.id}`, t);
    assert.equal(now.body.status, 'ready');
    assert.equal(now.body.progress.percent, 100, 'the top-level progress is the maps\'');
    if (now.body.fits.status !== 'ready') {
      // The maps are served while the fits are made; a fit is refused until it is stored, saying how far the fit is.
      const pending = await call(ctx.base, 'GET', `/api/v1/map-sets/${set.id}/maps/cuff/fit?ar=-2`, t);
      assertError(pending, 409, 'fits_pending');
      assert.ok(Number(header(pending, 'retry-after')) >= 1, 'Retry-After');
      assert.ok(['pending', 'fitting', 'ready'].includes(pending.body.error.fits.status), pending.text);
    }
    const r = { body: await waitFits(set.id) };
    assert.equal(r.body.fits.status, 'ready', JSON.stringify(r.body.fits));
    assert.equal(r.body.fits.percent, 100);
    r.body.fits = r.body.fits.maps;
    assert.deepEqual(Object.keys(r.body.fits).sort(), [...r.body.maps].sort());
    for (const name of r.body.maps) assert.equal(r.body.fits[name].K, 3, 'K = 3 (docs/maps.md: the smallest with max RMSE ≤ 0.3 pp on the passive cuff map)');
    for (const [ar, name] of [[-2, 'cuff'], [-90, 'cuff'], [42, 'supraspinatus'], [86, 'Infraspinatus_I']]) {
      const [fit, slice] = await Promise.all([
        call(ctx.base, 'GET', `/api/v1/map-sets/${set.id}/maps/${name}/fit?ar=${ar}`, t),
        call(ctx.base, 'GET', `/api/v1/map-sets/${set.id}/maps/${name}?ar=${ar}`, t),
      ]);
      assert.equal(fit.status, 200, fit.text);
      assert.equal(fit.body.map, name);
      assert.equal(fit.body.ar_deg, ar);
      assert.equal(fit.body.activation, null);
      assert.equal(fit.body.K, 3);
      assert.equal(fit.body.components.length, 3);
      assert.deepEqual(fit.body.axes, { x: { of: 'pe_deg', scale_deg: 160 }, y: { of: 'se_deg', scale_deg: 144 } });
      assert.ok(fit.body.rmse_pp > 0 && fit.body.rmse_pp <= fit.body.max_abs_error_pp, fit.text);
      assert.ok(fit.body.rmse_pp <= r.body.fits[name].max_rmse_pp);
      assertFitMatchesSlice(fit.body, slice.body, 2);
    }
    // Issue 5, must-show 5: at K = 3 no AR slice of the passive cuff map has an RMSE above 0.3 pp (docs/strain.md,
    // "Fits of a set": 0.258 pp with the fit along AR); the set's summary is the max over the 48 slices served.
    let worst = 0;
    for (let i = 0; i < 48; i++) {
      const f = await call(ctx.base, 'GET', `/api/v1/map-sets/${set.id}/maps/cuff/fit?ar=${-90 + 4 * i}`, t);
      worst = Math.max(worst, f.body.rmse_pp);
    }
    assert.equal(r.body.fits.cuff.max_rmse_pp, worst);
    assert.ok(worst <= 0.3, `max RMSE per slice of the cuff fit: ${worst} pp`);
  });

  test('bad fit requests are refused clearly', async () => {
    const base = `/api/v1/map-sets/${set.id}/maps`;
    const t = { token: ctx.adminToken };
    assertError(await call(ctx.base, 'GET', `${base}/Deltoid/fit?ar=-2`, t), 400, 'unknown_element', 'map');
    assertError(await call(ctx.base, 'GET', `${base}/cuff/fit?ar=120`, t), 400, 'invalid_query', 'ar');
    assertError(await call(ctx.base, 'GET', `${base}/cuff/fit?ar=abc`, t), 400, 'invalid_query', 'ar');
    assertError(await call(ctx.base, 'GET', `${base}/cuff/fit?ar=-2&activation=0.1`, t), 400, 'invalid_query', 'activation');
    assertError(await call(ctx.base, 'GET', `${base}/cuff/fit?ar=-2&format=png`, t), 400, 'invalid_query');
    assertError(await call(ctx.base, 'GET', `/api/v1/map-sets/999999/maps/cuff/fit`, t), 404, 'not_found');
  });

  test('bad slice requests are refused clearly', async () => {
    const base = `/api/v1/map-sets/${set.id}/maps`;
    const t = { token: ctx.adminToken };
    assertError(await call(ctx.base, 'GET', `${base}/Deltoid?ar=-2`, t), 400, 'unknown_element', 'map');
    assertError(await call(ctx.base, 'GET', `${base}/cuff?ar=120`, t), 400, 'invalid_query', 'ar');
    assertError(await call(ctx.base, 'GET', `${base}/cuff?ar=abc`, t), 400, 'invalid_query', 'ar');
    assertError(await call(ctx.base, 'GET', `${base}/cuff?ar=-2&activation=0.1`, t), 400, 'invalid_query', 'activation');
    assertError(await call(ctx.base, 'GET', `${base}/cuff?ar=-2&format=bmp`, t), 400, 'invalid_query', 'format');
    assertError(await call(ctx.base, 'GET', `${base}/cuff?ar=-2&colour=red`, t), 400, 'invalid_query');
    assertError(await call(ctx.base, 'GET', `/api/v1/map-sets/999999/maps/cuff`, t), 404, 'not_found');
  });
});

describe('a patient\'s maps', () => {
  const ELEMENTS = ['Supraspinatus_A', 'Supraspinatus_P', 'Infraspinatus_S', 'Infraspinatus_I', 'TeresMinor',
    'Subscapularis_S', 'Subscapularis_M', 'Subscapularis_I'];
  const TENDON = { Supraspinatus_A: 'supraspinatus', Supraspinatus_P: 'supraspinatus', Infraspinatus_S: 'infraspinatus',
    Infraspinatus_I: 'infraspinatus', TeresMinor: 'teres_minor', Subscapularis_S: 'subscapularis', Subscapularis_M: 'subscapularis',
    Subscapularis_I: 'subscapularis' };
  let patient;
  let modelSet;

  test('a patient without settings sees the default model\'s passive set (the one built above: same spec, same set)', async () => {
    patient = await createPatient(ctx, ctx.adminToken);
    const r = await call(ctx.base, 'GET', `/api/v1/patients/${patient.id}/map-set`, { token: ctx.adminToken });
    assert.equal(r.status, 200, r.text);
    assert.equal(r.body.model.id, generic.id);
    assert.equal(r.body.settings.version, 0);
    assert.deepEqual(r.body.settings.multipliers, { supraspinatus: 1, infraspinatus: 1, subscapularis: 1, teres_minor: 1 });
    assert.equal(r.body.map_set.status, 'ready');
    modelSet = r.body.map_set;
    const built = await call(ctx.base, 'POST', `/api/v1/patients/${patient.id}/map-set`, { token: ctx.adminToken });
    assert.equal(built.status, 200, 'already built: answered at once');
    assert.equal(built.body.map_set.id, modelSet.id);
    // With every multiplier 1 the patient's cuff slice is the set's, bit for bit.
    const [mine, plain] = await Promise.all([
      call(ctx.base, 'GET', `/api/v1/patients/${patient.id}/map-set/maps/cuff?ar=-2`, { token: ctx.adminToken }),
      call(ctx.base, 'GET', `/api/v1/map-sets/${modelSet.id}/maps/cuff?ar=-2`, { token: ctx.adminToken }),
    ]);
    assert.deepEqual(mine.body.values, plain.body.values);
    assert.equal(mine.body.patient_id, patient.id);
    await waitFits(modelSet.id);   // the fit test above waited already: at once
    const [myFit, setFit] = await Promise.all([
      call(ctx.base, 'GET', `/api/v1/patients/${patient.id}/map-set/maps/cuff/fit?ar=-2`, { token: ctx.adminToken }),
      call(ctx.base, 'GET', `/api/v1/map-sets/${modelSet.id}/maps/cuff/fit?ar=-2`, { token: ctx.adminToken }),
    ]);
    assert.equal(myFit.status, 200, myFit.text);
    assert.equal(myFit.body.patient_id, patient.id);
    assert.deepEqual(myFit.body.components, setFit.body.components, 'every multiplier 1: the set\'s own fit');
  });

  test('a tendon multiplier scales that tendon; cuff is the max of the scaled elements; zones use the patient\'s thresholds', async () => {
    const thresholds = { supraspinatus: { unsafe: 1.5, damped: 1 }, infraspinatus: { unsafe: 2, damped: 1.5 },
      subscapularis: { unsafe: 2, damped: 1.5 }, teres_minor: { unsafe: 2, damped: 1.5 } };
    const multipliers = { supraspinatus: 2, infraspinatus: 1, subscapularis: 1, teres_minor: 1 };
    const put = await call(ctx.base, 'PUT', `/api/v1/patients/${patient.id}/strain-settings`,
      { token: ctx.adminToken, body: { model_id: null, thresholds, multipliers, version: 0 } });
    assert.equal(put.status, 200, put.text);
    const t = { token: ctx.adminToken };
    const elementSlices = {};
    for (const e of ELEMENTS) elementSlices[e] = (await call(ctx.base, 'GET', `/api/v1/map-sets/${modelSet.id}/maps/${e}?ar=-2`, t)).body.values;
    const ss = await call(ctx.base, 'GET', `/api/v1/patients/${patient.id}/map-set/maps/supraspinatus?ar=-2`, t);
    const cuff = await call(ctx.base, 'GET', `/api/v1/patients/${patient.id}/map-set/maps/cuff?ar=-2`, t);
    const is = await call(ctx.base, 'GET', `/api/v1/patients/${patient.id}/map-set/maps/infraspinatus?ar=-2`, t);
    for (let j = 0; j < 45; j++) {
      for (let k = 0; k < 36; k++) {
        const scaled = ELEMENTS.map((e) => elementSlices[e][j][k] * multipliers[TENDON[e]]);
        assert.equal(ss.body.values[j][k], Math.max(scaled[0], scaled[1]), `supraspinatus ×2 at PE node ${j} SE node ${k}`);
        assert.equal(is.body.values[j][k], Math.max(scaled[2], scaled[3]), 'infraspinatus unchanged');
        assert.equal(cuff.body.values[j][k], Math.max(...scaled), 'cuff = max of the scaled elements');
      }
    }
    const zones = await call(ctx.base, 'GET', `/api/v1/patients/${patient.id}/map-set/maps/supraspinatus/zones?ar=-2`, t);
    assert.deepEqual(zones.body.thresholds, { unsafe: 1.5, damped: 1 });
    const cuffZones = await call(ctx.base, 'GET', `/api/v1/patients/${patient.id}/map-set/maps/cuff/zones?ar=-2`, t);
    assert.deepEqual(cuffZones.body.thresholds.per_tendon, thresholds);
    // A node is unsafe for this patient where any tendon exceeds its own unsafe threshold.
    let unsafe = 0;
    for (let j = 0; j < 45; j++) for (let k = 0; k < 36; k++) {
      const byTendon = {};
      ELEMENTS.forEach((e) => { byTendon[TENDON[e]] = Math.max(byTendon[TENDON[e]] ?? -Infinity, elementSlices[e][j][k] * multipliers[TENDON[e]]); });
      if (Object.entries(byTendon).some(([tn, v]) => v > thresholds[tn].unsafe)) unsafe++;
    }
    assert.equal(cuffZones.body.unsafe_cells, unsafe);
    const png = await getBinary(`/api/v1/patients/${patient.id}/map-set/maps/cuff?ar=-2&format=png`);
    assert.equal(png.type, 'image/png');
    // The fit of the patient's supraspinatus map is the stored fit with amplitudes, offset and errors × 2, and it
    // matches the patient's (scaled) slice; the cuff mixes multipliers 2 and 1, so it has no scaled fit.
    await waitFits(modelSet.id);
    const [mine, stored] = await Promise.all([
      call(ctx.base, 'GET', `/api/v1/patients/${patient.id}/map-set/maps/supraspinatus/fit?ar=-2`, t),
      call(ctx.base, 'GET', `/api/v1/map-sets/${modelSet.id}/maps/supraspinatus/fit?ar=-2`, t),
    ]);
    assert.equal(mine.status, 200, mine.text);
    mine.body.components.forEach((c, q) => {
      const s = stored.body.components[q];
      assert.equal(c.A, 2 * s.A);
      assert.deepEqual([c.x0, c.y0, c.sigma_x, c.sigma_y], [s.x0, s.y0, s.sigma_x, s.sigma_y]);
    });
    assert.equal(mine.body.offset, 2 * stored.body.offset);
    assert.equal(mine.body.max_abs_error_pp, 2 * stored.body.max_abs_error_pp);
    assertFitMatchesSlice(mine.body, ss.body);
    assertError(await call(ctx.base, 'GET', `/api/v1/patients/${patient.id}/map-set/maps/cuff/fit?ar=-2`, t), 400, 'cuff_needs_elements');
  });

  test('patient access rules hold for the maps too', async () => {
    const other = await userWithToken(ctx, { username: uniq('clin').toLowerCase(), role: 'clinician' });
    assertError(await call(ctx.base, 'GET', `/api/v1/patients/${patient.id}/map-set`, { token: other.token }), 403, 'forbidden');
    assertError(await call(ctx.base, 'GET', `/api/v1/patients/${patient.id}/map-set/maps/cuff`, { token: other.token }), 403, 'forbidden');
    const device = await userWithToken(ctx, { username: uniq('dev').toLowerCase(), role: 'device' });
    assertError(await call(ctx.base, 'GET', `/api/v1/map-sets/${modelSet.id}/maps/cuff`, { token: device.token }), 403, 'forbidden');
    assertError(await call(ctx.base, 'POST', '/api/v1/map-sets', { token: device.token, body: { model_id: generic.id } }), 403, 'forbidden');
    assertError(await call(ctx.base, 'GET', '/api/v1/patients/999999/map-set', { token: ctx.adminToken }), 404, 'not_found');
    assertError(await call(ctx.base, 'GET', `/api/v1/patients/${patient.id}/map-set/maps/Deltoid`, { token: ctx.adminToken }), 400, 'unknown_element', 'map');
    assertError(await call(ctx.base, 'POST', `/api/v1/patients/${patient.id}/map-set`, { token: ctx.adminToken, body: { model_id: 1 } }), 400, 'invalid_body');
  });
});

describe('build jobs', () => {
  test('bad build requests change nothing', async () => {
    const t = { token: ctx.adminToken };
    const before = count(ctx.dbFile, 'map_sets');
    assertError(await call(ctx.base, 'POST', '/api/v1/map-sets', { ...t, body: { model_id: 'generic' } }), 400, 'invalid_field', 'model_id');
    assertError(await call(ctx.base, 'POST', '/api/v1/map-sets', { ...t, body: { model_id: 999999 } }), 404, 'model_not_found', 'model_id');
    assertError(await call(ctx.base, 'POST', '/api/v1/map-sets', { ...t, body: { model_id: generic.id, elements: ['Deltoid'] } }), 400, undefined, 'elements');
    assertError(await call(ctx.base, 'POST', '/api/v1/map-sets', { ...t, body: { model_id: generic.id, elements: [] } }), 400, undefined, 'elements');
    assertError(await call(ctx.base, 'POST', '/api/v1/map-sets', { ...t, body: { model_id: generic.id, aggregate: 'mean' } }), 400, undefined, 'aggregate');
    assertError(await call(ctx.base, 'POST', '/api/v1/map-sets', { ...t, body: { model_id: generic.id, activation_levels: [0.2, 0.1] } }), 400, undefined, 'activation_levels');
    assertError(await call(ctx.base, 'POST', '/api/v1/map-sets', { ...t, body: { model_id: generic.id, activation_levels: [0, 2] } }), 400, undefined, 'activation_levels');
    assertError(await call(ctx.base, 'POST', '/api/v1/map-sets', { ...t, body: { model_id: generic.id, grid: { ar: { start_deg: 0, step_deg: 0, count: 3 } } } }), 400);
    assertError(await call(ctx.base, 'POST', '/api/v1/map-sets', { ...t, body: { model_id: generic.id, colour: 'red' } }), 400);
    assert.equal(count(ctx.dbFile, 'map_sets'), before);
  });

  test('a cancelled build ends cancelled, serves nothing, and can be requested again', async () => {
    const body = { model_id: generic.id, elements: ['Subscapularis_I'], activation_levels: 'default' };
    const r = await call(ctx.base, 'POST', '/api/v1/map-sets', { token: ctx.adminToken, body });
    assert.equal(r.status, 202, r.text);
    assert.deepEqual(r.body.maps, ['Subscapularis_I']);
    assert.equal(r.body.activation_levels.length, 100);
    const c = await call(ctx.base, 'POST', `/api/v1/map-sets/${r.body.id}/cancel`, { token: ctx.adminToken });
    assert.equal(c.status, 200, c.text);
    const { set } = await waitFinal(r.body.id);
    assert.equal(set.status, 'cancelled');
    assertError(await call(ctx.base, 'GET', `/api/v1/map-sets/${r.body.id}/maps/Subscapularis_I?activation=0.1`, { token: ctx.adminToken }), 409, 'map_set_not_ready');
    assertError(await call(ctx.base, 'POST', `/api/v1/map-sets/${r.body.id}/cancel`, { token: ctx.adminToken }), 409, 'not_running');
  });

  test('cancelling a ready set\'s fits keeps its maps; the fit is refused as pending until a new request fits it', async () => {
    // The supraspinatus on the standard grid: maps in under a second, then 3 maps' fits (a few seconds).
    const t = { token: ctx.adminToken };
    const r = await call(ctx.base, 'POST', '/api/v1/map-sets', { ...t, body: { model_id: generic.id, elements: ['supraspinatus'] } });
    assert.equal(r.status, 202, r.text);
    const { set } = await waitFinal(r.body.id);
    assert.equal(set.status, 'ready');
    assert.ok(['pending', 'fitting'].includes(set.fits.status), JSON.stringify(set.fits));
    const c = await call(ctx.base, 'POST', `/api/v1/map-sets/${set.id}/cancel`, t);
    assert.equal(c.status, 200, c.text);
    const after = await waitFits(set.id);
    assert.equal(after.status, 'ready', 'the maps stay ready');
    assert.equal(after.fits.status, 'cancelled');
    assert.ok(Object.keys(after.fits.maps).length < 3, 'never a set that claims fits it does not have');
    const slice = await call(ctx.base, 'GET', `/api/v1/map-sets/${set.id}/maps/supraspinatus?ar=-2`, t);
    assert.equal(slice.status, 200, 'its maps are still served');
    const missing = set.maps.find((m) => !(m in after.fits.maps));
    const pending = await call(ctx.base, 'GET', `/api/v1/map-sets/${set.id}/maps/${missing}/fit?ar=-2`, t);
    assertError(pending, 409, 'fits_pending');
    assert.equal(pending.body.error.fits.status, 'cancelled');
    assert.ok(Number(header(pending, 'retry-after')) >= 1);
    // The same request again: the maps are found (200, not rebuilt), the fits are made.
    const again = await call(ctx.base, 'POST', '/api/v1/map-sets', { ...t, body: { model_id: generic.id, elements: ['supraspinatus'] } });
    assert.equal(again.status, 200, again.text);
    assert.equal(again.body.id, set.id);
    assert.equal(again.body.finished_at, set.finished_at, 'the maps were not rebuilt');
    const done = await waitFits(set.id);
    assert.equal(done.fits.status, 'ready');
    const fit = await call(ctx.base, 'GET', `/api/v1/map-sets/${set.id}/maps/${missing}/fit?ar=-2`, t);
    assert.equal(fit.status, 200, fit.text);
  });

  test('one long poll waits at a time; a second is answered at once (the blocking pool stays free)', async () => {
    // 12 activation levels of four elements on the standard grid: maps in one to a few seconds (the long poll
    // returns when they are ready; the fits follow). The build must outlast the 200 ms below by far: one element at
    // 6 levels takes under 200 ms on a quiet machine since the musculoskeletal core got faster.
    const levels = Array.from({ length: 12 }, (_, i) => 0.3 + i / 100);
    const elements = ['Infraspinatus_S', 'Infraspinatus_I', 'Supraspinatus_A', 'Subscapularis_S'];
    const r = await call(ctx.base, 'POST', '/api/v1/map-sets', { token: ctx.adminToken, body: { elements, activation_levels: levels } });
    assert.equal(r.status, 202, r.text);
    const first = call(ctx.base, 'GET', `/api/v1/map-sets/${r.body.id}?wait=60`, { token: ctx.adminToken });
    await sleep(200);   // the first is waiting now
    const t0 = Date.now();
    const second = await call(ctx.base, 'GET', `/api/v1/map-sets/${r.body.id}?wait=60`, { token: ctx.adminToken });
    assert.ok(Date.now() - t0 < 2000, 'the second long poll did not wait');
    assert.ok(['queued', 'building'].includes(second.body.status), second.body.status);
    const done = await first;
    assert.equal(done.body.status, 'ready', 'the first waited for the end of the build');
    // Its fits (12 levels × 48 slices of each map) are not this test's: cancelled, so that the fit tests after it do not queue
    // behind them.
    assert.equal((await call(ctx.base, 'POST', `/api/v1/map-sets/${r.body.id}/cancel`, { token: ctx.adminToken })).status, 200);
  });

  test('an active set serves the level nearest the activation asked for', async () => {
    const body = { model_id: generic.id, elements: ['Supraspinatus_A'], activation_levels: [0.1, 0.3], grid: COARSE };
    const r = await call(ctx.base, 'POST', '/api/v1/map-sets', { token: ctx.adminToken, body });
    const { set } = await waitFinal(r.body.id);
    assert.equal(set.status, 'ready', JSON.stringify(set));
    const t = { token: ctx.adminToken };
    const lo = await call(ctx.base, 'GET', `/api/v1/map-sets/${set.id}/maps/Supraspinatus_A?ar=-2&activation=0.15`, t);
    assert.equal(lo.body.activation, 0.1);
    const hi = await call(ctx.base, 'GET', `/api/v1/map-sets/${set.id}/maps/Supraspinatus_A?ar=-2&activation=0.3`, t);
    assert.equal(hi.body.activation, 0.3);
    assert.notDeepEqual(lo.body.values, hi.body.values, 'activation changes the strain');
    const dflt = await call(ctx.base, 'GET', `/api/v1/map-sets/${set.id}/maps/Supraspinatus_A?ar=-2`, t);
    assert.equal(dflt.body.activation, 0.1, 'no activation: the first level');
    assertError(await call(ctx.base, 'GET', `/api/v1/map-sets/${set.id}/maps/Supraspinatus_A?activation=0.5`, t), 400, 'invalid_query', 'activation');
    assertError(await call(ctx.base, 'GET', `/api/v1/map-sets/${set.id}/maps/cuff`, t), 404, 'not_found');
    // Each level of an active set has its own fit (the nearest level, as for slices), once the fit phase is over.
    assert.equal((await waitFits(set.id)).fits.status, 'ready');
    const fitHi = await call(ctx.base, 'GET', `/api/v1/map-sets/${set.id}/maps/Supraspinatus_A/fit?ar=-2&activation=0.28`, t);
    assert.equal(fitHi.status, 200, fitHi.text);
    assert.equal(fitHi.body.activation, 0.3);
    assertFitMatchesSlice(fitHi.body, hi.body, 1);
    const fitLo = await call(ctx.base, 'GET', `/api/v1/map-sets/${set.id}/maps/Supraspinatus_A/fit?ar=-2`, t);
    assert.equal(fitLo.body.activation, 0.1);
    assertFitMatchesSlice(fitLo.body, lo.body, 1);
    assertError(await call(ctx.base, 'GET', `/api/v1/map-sets/${set.id}/maps/Supraspinatus_A/fit?activation=0.5`, t), 400, 'invalid_query', 'activation');
    assertError(await call(ctx.base, 'GET', `/api/v1/map-sets/${set.id}/maps/cuff/fit`, t), 404, 'not_found');
  });
});

describe('restarts', () => {
  test('a server killed mid-build finishes the build after restart; a finished set is found again, not rebuilt', async () => {
    // 8 activation levels on the standard grid: maps in a few seconds and then their fits (tens of seconds), so
    // the kill lands in the middle of the build.
    const levels = Array.from({ length: 8 }, (_, i) => i / 40);
    const body = { model_id: generic.id, elements: ['TeresMinor'], activation_levels: levels };
    const r = await call(ctx.base, 'POST', '/api/v1/map-sets', { token: ctx.adminToken, body });
    assert.equal(r.status, 202, r.text);
    // And a ready set killed during its fit phase: the 8 elements on a grid of 48 AR slices, coarse in PE/SE.
    const fitBody = { model_id: generic.id, elements: ['cuff'], grid: { ar: { start_deg: -90, step_deg: 4, count: 48 }, pe: { start_deg: -20, step_deg: 16, count: 12 }, se: { start_deg: 0, step_deg: 16, count: 9 } } };
    const fr = await call(ctx.base, 'POST', '/api/v1/map-sets', { token: ctx.adminToken, body: fitBody });
    const { set: fitting } = await waitFinal(fr.body.id);
    assert.equal(fitting.status, 'ready');
    const readyBefore = sql(ctx.dbFile, `SELECT id, finished_at FROM map_sets WHERE status = 'ready' AND id != ${r.body.id} ORDER BY id`);
    assert.ok(readyBefore.split('\n').length >= 2, `several finished sets to check: ${readyBefore}`);
    await ctx.server.kill();
    const dataDir = ctx.server.dataDir;
    ctx = await bootServer({ dataDir });
    const { set } = await waitFinal(r.body.id, { timeoutMs: 600_000 });
    assert.equal(set.status, 'ready', JSON.stringify(set));
    const readyAfter = sql(ctx.dbFile, `SELECT id, finished_at FROM map_sets WHERE status = 'ready' AND id != ${r.body.id} ORDER BY id`);
    assert.equal(readyAfter, readyBefore, 'finished sets were not rebuilt (same rows, same finished_at)');
    const slice = await call(ctx.base, 'GET', `/api/v1/map-sets/${set.id}/maps/TeresMinor?ar=-2&activation=0.15`, { token: ctx.adminToken });
    assert.equal(slice.status, 200);
    assert.equal(slice.body.activation, 0.15);
    // The fit phase of the set that was ready before the kill resumed by itself: its fits complete, its maps not
    // rebuilt (its row is among the unchanged ones above).
    const fitsAfter = await waitFits(fitting.id);
    assert.equal(fitsAfter.fits.status, 'ready', JSON.stringify(fitsAfter.fits));
    assert.equal(Object.keys(fitsAfter.fits.maps).length, 13);
    leftovers.push(dataDir);
  });
});
