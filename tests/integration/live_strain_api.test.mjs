// A patient's live strain over the API (issue 5: "a session whose maps are still building shows live strain, which
// needs no maps, and says that the maps are pending"): GET /api/v1/patients/{id}/live-strain answers before any map
// exists and while the patient's maps build, says so, and gives the same strain as the built maps at their grid
// nodes (within 1e-9, the bound for live strain against the map); the patient's multipliers scale it and
// the patient's thresholds classify it; bad requests are refused clearly.
import { test, describe, before, after } from 'node:test';
import assert from 'node:assert/strict';
import { bootServer, shutdown, call, serverErrors, assertError, sleep, createPatient, userWithToken, uniq } from './lib/fixtures.mjs';

const ELEMENTS = ['Supraspinatus_A', 'Supraspinatus_P', 'Infraspinatus_S', 'Infraspinatus_I', 'TeresMinor',
  'Subscapularis_S', 'Subscapularis_M', 'Subscapularis_I'];
const TENDON = { Supraspinatus_A: 'supraspinatus', Supraspinatus_P: 'supraspinatus', Infraspinatus_S: 'infraspinatus',
  Infraspinatus_I: 'infraspinatus', TeresMinor: 'teres_minor', Subscapularis_S: 'subscapularis', Subscapularis_M: 'subscapularis',
  Subscapularis_I: 'subscapularis' };
// Grid nodes of the standard grid (PE −20 + 4j, SE 4k, AR −90 + 4i): live strain there must be the map's value.
const NODES = [{ pe: 40, se: 88, ar: -2 }, { pe: 124, se: 64, ar: -30 }, { pe: -20, se: 140, ar: 86 }, { pe: 0, se: 0, ar: -90 }];

let ctx;
let patient;
const t = () => ({ token: ctx.adminToken });
const live = (q, opts = t()) => call(ctx.base, 'GET', `/api/v1/patients/${patient.id}/live-strain?${new URLSearchParams(q)}`, opts);

before(async () => {
  ctx = await bootServer();
  patient = await createPatient(ctx, ctx.adminToken);
});

after(async () => {
  await shutdown(ctx);
  assert.deepEqual(serverErrors, [], 'no request answered 5xx');
});

describe('live strain of a patient', () => {
  let unbuilt;

  test('answers before any map exists, and says the maps are not built and how to build them', async () => {
    const r = await live({ pe: 40, se: 88, ar: -2 });
    assert.equal(r.status, 200, r.text);
    unbuilt = r.body;
    assert.equal(r.body.patient_id, patient.id);
    assert.equal(r.body.units, 'percent');
    assert.deepEqual(r.body.pose, { pe_deg: 40, se_deg: 88, ar_deg: -2, within_map_grid: true });
    assert.equal(r.body.maps.status, 'not_built');
    assert.equal(r.body.maps.pending, true);
    assert.equal(r.body.maps.map_set_id, null);
    assert.match(r.body.maps.message, /live strain needs no maps/);
    assert.match(r.body.maps.message, new RegExp(`POST /api/v1/patients/${patient.id}/map-set`));
    for (const e of ELEMENTS) {
      assert.ok(Number.isFinite(r.body.strain.elements[e]) && r.body.strain.elements[e] >= 0, `${e}: ${r.text}`);
      // No activation given: each element at its minimum activation (0.01, the passive maps' state).
      assert.equal(r.body.activations[e], 0.01);
    }
    // Aggregates are the maxima of their elements (DESIGN.md §2).
    for (const tendon of ['supraspinatus', 'infraspinatus', 'subscapularis', 'teres_minor']) {
      const mine = ELEMENTS.filter((e) => TENDON[e] === tendon).map((e) => r.body.strain.elements[e]);
      assert.equal(r.body.strain.tendons[tendon], Math.max(...mine), tendon);
    }
    assert.equal(r.body.strain.cuff, Math.max(...Object.values(r.body.strain.elements)));
    assert.equal(r.body.unconverged, 0);
  });

  test('answers while the patient\'s maps build, says they are pending, and does not depend on them', async () => {
    const post = await call(ctx.base, 'POST', `/api/v1/patients/${patient.id}/map-set`, t());
    assert.equal(post.status, 202, post.text);
    const r = await live({ pe: 40, se: 88, ar: -2 });
    assert.equal(r.status, 200, r.text);
    assert.equal(r.body.maps.map_set_id, post.body.map_set.id);
    // The standard passive set takes about two seconds here: the request right after the POST finds it queued or
    // building (a finished build would say ready, and pending false: the two always agree).
    assert.ok(['queued', 'building', 'ready'].includes(r.body.maps.status), r.text);
    assert.equal(r.body.maps.pending, r.body.maps.status !== 'ready');
    if (r.body.maps.pending) {
      assert.match(r.body.maps.message, /pending .*live strain needs no maps/);
      assert.ok(r.body.maps.percent >= 0 && r.body.maps.percent <= 100);
    }
    assert.deepEqual(r.body.strain, unbuilt.strain, 'live strain is computed, not read from maps');
  });

  test('once the maps are ready, live strain at grid nodes is the patient\'s map value there (within 1e-9)', async () => {
    const t0 = Date.now();
    let r;
    for (;;) {
      r = await live({ pe: 40, se: 88, ar: -2 });
      assert.equal(r.status, 200, r.text);
      if (!r.body.maps.pending) break;
      assert.ok(Date.now() - t0 < 180_000, `maps still ${r.body.maps.status}`);
      await sleep(200);
    }
    assert.equal(r.body.maps.status, 'ready');
    assert.equal(r.body.maps.percent, 100);
    let compared = 0;
    for (const n of NODES) {
      const l = await live(n);
      assert.equal(l.status, 200, l.text);
      assert.equal(l.body.pose.within_map_grid, true);
      const j = (n.pe + 20) / 4, k = n.se / 4;
      for (const name of [...ELEMENTS, 'supraspinatus', 'infraspinatus', 'cuff']) {
        const slice = await call(ctx.base, 'GET', `/api/v1/patients/${patient.id}/map-set/maps/${name}?ar=${n.ar}`, t());
        assert.equal(slice.status, 200, slice.text);
        assert.equal(slice.body.ar_deg, n.ar);
        const got = ELEMENTS.includes(name) ? l.body.strain.elements[name] : name === 'cuff' ? l.body.strain.cuff : l.body.strain.tendons[name];
        assert.ok(Math.abs(got - slice.body.values[j][k]) <= 1e-9, `${name} at ${JSON.stringify(n)}: live ${got}, map ${slice.body.values[j][k]}`);
        compared++;
      }
    }
    assert.equal(compared, NODES.length * 11);
  });

  test('the patient\'s multipliers scale it and the patient\'s thresholds classify it', async () => {
    const pose = { pe: 124, se: 64, ar: -30 };
    const plain = (await live(pose)).body;
    const ss = plain.strain.tendons.supraspinatus;
    assert.ok(ss > 0.2, `a pose where the supraspinatus is stretched: ${ss}`);
    // Thresholds put the doubled supraspinatus above unsafe and the infraspinatus (unscaled) in its damped band.
    const is = plain.strain.tendons.infraspinatus;
    assert.ok(is > 0.2, `and the infraspinatus: ${is}`);
    const thresholds = { supraspinatus: { unsafe: 1.5 * ss, damped: 0.5 * ss }, infraspinatus: { unsafe: 1.5 * is, damped: 0.5 * is },
      subscapularis: { unsafe: 19, damped: 18 }, teres_minor: { unsafe: 19, damped: 18 } };
    const multipliers = { supraspinatus: 2, infraspinatus: 1, subscapularis: 1, teres_minor: 1 };
    const put = await call(ctx.base, 'PUT', `/api/v1/patients/${patient.id}/strain-settings`,
      { ...t(), body: { model_id: null, thresholds, multipliers, version: 0 } });
    assert.equal(put.status, 200, put.text);
    const r = await live(pose);
    assert.equal(r.status, 200, r.text);
    assert.equal(r.body.settings.version, put.body.version);
    assert.deepEqual(r.body.settings.multipliers, multipliers);
    for (const e of ELEMENTS) assert.equal(r.body.strain.elements[e], plain.strain.elements[e] * multipliers[TENDON[e]], e);
    assert.equal(r.body.strain.tendons.supraspinatus, 2 * ss);
    assert.equal(r.body.strain.cuff, Math.max(...Object.values(r.body.strain.elements)));
    assert.equal(r.body.zones.supraspinatus, 'unsafe');
    assert.equal(r.body.zones.infraspinatus, 'damped');
    assert.equal(r.body.zones.subscapularis, 'safe');
    assert.equal(r.body.zones.cuff, 'unsafe', 'the worst tendon');
    // Back to the defaults for the tests after this one.
    const reset = await call(ctx.base, 'PUT', `/api/v1/patients/${patient.id}/strain-settings`,
      { ...t(), body: { model_id: null, thresholds: { supraspinatus: { unsafe: 2, damped: 1.5 }, infraspinatus: { unsafe: 2, damped: 1.5 },
        subscapularis: { unsafe: 2, damped: 1.5 }, teres_minor: { unsafe: 2, damped: 1.5 } },
      multipliers: { supraspinatus: 1, infraspinatus: 1, subscapularis: 1, teres_minor: 1 }, version: put.body.version } });
    assert.equal(reset.status, 200, reset.text);
  });

  test('activations raise the strain of their elements and are echoed as evaluated', async () => {
    const pose = { pe: 124, se: 64, ar: -30 };
    const passive = (await live(pose)).body;
    const all = await live({ ...pose, activation: 0.3 });
    assert.equal(all.status, 200, all.text);
    for (const e of ELEMENTS) assert.equal(all.body.activations[e], 0.3);
    // An active fibre pulls harder on its tendon: no element's strain falls, and a stretched one rises.
    for (const e of ELEMENTS) assert.ok(all.body.strain.elements[e] >= passive.strain.elements[e], e);
    assert.ok(all.body.strain.elements.Supraspinatus_A > passive.strain.elements.Supraspinatus_A);
    const each = await live({ ...pose, activations: '0.3,0,0,0,0,0,0,0' });
    assert.equal(each.status, 200, each.text);
    assert.equal(each.body.activations.Supraspinatus_A, 0.3);
    assert.equal(each.body.activations.Supraspinatus_P, 0.01, 'below its minimum activation: evaluated at the minimum');
    assert.equal(each.body.strain.elements.Supraspinatus_A, all.body.strain.elements.Supraspinatus_A, 'each element by its own activation');
    assert.equal(each.body.strain.elements.Infraspinatus_S, passive.strain.elements.Infraspinatus_S);
    // Off the grid (AR past the standard grid's 98°): still answered, and said.
    const off = await live({ pe: 40, se: 88, ar: 120 });
    assert.equal(off.status, 200, off.text);
    assert.equal(off.body.pose.within_map_grid, false);
  });

  test('bad requests are refused clearly', async () => {
    assertError(await live({ se: 88, ar: -2 }), 400, 'invalid_query', 'pe');
    assertError(await live({ pe: 40, ar: -2 }), 400, 'invalid_query', 'se');
    assertError(await live({ pe: 40, se: 88 }), 400, 'invalid_query', 'ar');
    assertError(await live({ pe: 'forty', se: 88, ar: -2 }), 400, 'invalid_query', 'pe');
    assertError(await live({ pe: 400, se: 88, ar: -2 }), 400, 'invalid_query', 'pe');
    assertError(await live({ pe: 40, se: 88, ar: -2, activation: 2 }), 400, 'invalid_query', 'activation');
    assertError(await live({ pe: 40, se: 88, ar: -2, activation: 0.1, activations: '0,0,0,0,0,0,0,0' }), 400, 'invalid_query', 'activations');
    for (const bad of ['0,0,0,0,0,0,0', '0,0,0,0,0,0,0,0,0', '0,0,0,0,0,0,0,x', '0,0,0,0,0,0,0,1.5', '0,0,0,0,0,0,0,', ',0,0,0,0,0,0,0,0'])
      assertError(await live({ pe: 40, se: 88, ar: -2, activations: bad }), 400, 'invalid_query', 'activations');
    assertError(await live({ pe: 40, se: 88, ar: -2, element: 'cuff' }), 400, 'invalid_query');
    assertError(await call(ctx.base, 'GET', '/api/v1/patients/999999/live-strain?pe=40&se=88&ar=-2', t()), 404, 'not_found');
    const other = await userWithToken(ctx, { username: uniq('clin').toLowerCase(), role: 'clinician' });
    assertError(await live({ pe: 40, se: 88, ar: -2 }, { token: other.token }), 403, 'forbidden');
    assertError(await live({ pe: 40, se: 88, ar: -2 }, {}), 401);
  });
});
