// Browser test of the strain-map viewer (issue 5, must-show 6) in headless Debian Chromium against the real server:
// the viewer draws the cuff map of a ready set; changing AR redraws the canvas (its pixels change); hovering a grid
// node reads out that node's pose and the value the API's JSON slice holds there. A set that is still building shows
// its progress. A patient's page computes live strain at a pose before their maps exist, says the maps are pending
// and shows the API's values. No console errors, CSP violations or HTTP errors on the way (but the one 400 asked for).
import { test, before, after } from 'node:test';
import assert from 'node:assert/strict';
import { mkdirSync } from 'node:fs';
import path from 'node:path';
import { startServer, api, login, ADMIN_PASSWORD, artifactsDir } from '../support/server.mjs';
import { launchBrowser } from '../support/browser.mjs';

const TIMEOUT = 120_000;
const CELL_PX = 12;   // web/js/views/strain_maps.js

let server;
let browser;
let page;
let token;
let setId;
let consoleErrors;
let cspViolations;
let httpErrors;

before(async () => {
  server = await startServer({ args: ['--no-demo'] });
  token = await login(server.base, 'admin', ADMIN_PASSWORD);
  const models = await api(server.base, 'GET', '/api/v1/models', { token });
  const generic = models.body.items.find((m) => m.file_name === 'thoracoscapular_generic.cwmodel.json');
  assert.ok(generic, models.text);
  const built = await api(server.base, 'POST', '/api/v1/map-sets', { token, body: { model_id: generic.id } });
  assert.ok([200, 202].includes(built.status), built.text);
  setId = built.body.id;

  browser = await launchBrowser({ viewport: { width: 1280, height: 1000 }, timeoutMs: 30_000 });
  ({ page, consoleErrors, cspViolations, httpErrors } = browser);
}, { timeout: TIMEOUT });

after(async () => {
  try {
    await browser?.close();
  } finally {
    await server?.stop();
  }
}, { timeout: TIMEOUT });

/** A digest of the canvas pixels (its PNG data URL). */
const canvasPixels = () => page.evaluate(() => document.getElementById('strain-canvas').toDataURL());

test('the viewer shows the build\'s progress, then the cuff map; changing AR redraws it', { timeout: TIMEOUT }, async () => {
  await page.goto(`${server.base}/`);
  await page.fill('#login-username', 'admin');
  await page.fill('#login-password', ADMIN_PASSWORD);
  await page.click('#login-submit');
  await page.locator('#patient-list').waitFor();

  await page.click('#main-nav a[data-nav="maps"]');
  // Either still building (progress shown) or already done: both end in a drawn map.
  await page.locator('#strain-canvas[data-drawn]').waitFor({ timeout: 90_000 });
  assert.equal(await page.locator('#map-name').inputValue(), 'cuff', 'the cuff map is shown by default');
  assert.equal(await page.locator('#strain-canvas').getAttribute('data-ar'), '-2', 'AR starts at the node nearest 0°');
  const size = await page.evaluate(() => { const c = document.getElementById('strain-canvas'); return [c.width, c.height, c.clientWidth, c.clientHeight]; });
  assert.deepEqual(size, [45 * CELL_PX, 36 * CELL_PX, 45 * CELL_PX, 36 * CELL_PX], 'one cell per node, PE across, SE up');
  const atMinus2 = await canvasPixels();

  await page.locator('#ar').fill('50');
  await page.locator('#ar').dispatchEvent('change');
  await page.locator('#strain-canvas[data-ar="50"]').waitFor();
  const at50 = await canvasPixels();
  assert.notEqual(at50, atMinus2, 'the canvas changes when AR changes');
  assert.equal((await page.locator('#ar-value').textContent()).trim(), '50°');

  // One colour scale for every AR by default: the legend shows the cuff map's range over the whole set.
  const info = await api(server.base, 'GET', `/api/v1/map-sets/${setId}`, { token });
  assert.equal((await page.locator('#legend-max').textContent()).trim(), `${info.body.ranges.cuff.max.toFixed(3)} %`);
  await page.locator('#fixed-scale').uncheck();
  const own = await api(server.base, 'GET', `/api/v1/map-sets/${setId}/maps/cuff?ar=50`, { token });
  await page.locator('#legend-max', { hasText: `${own.body.max.toFixed(3)} %` }).waitFor();
  await page.locator('#fixed-scale').check();
  await page.locator('#legend-max', { hasText: `${info.body.ranges.cuff.max.toFixed(3)} %` }).waitFor();

  mkdirSync(artifactsDir, { recursive: true });
  await page.screenshot({ path: path.join(artifactsDir, 'e2e-strain-viewer.png'), fullPage: true });
});

test('hovering a node reads out its pose and the value the API returns for it', { timeout: TIMEOUT }, async () => {
  const slice = await api(server.base, 'GET', `/api/v1/map-sets/${setId}/maps/cuff?ar=50`, { token });
  assert.equal(slice.status, 200, slice.text);
  // The canvas's content box on the page (its border excluded).
  const box = await page.evaluate(() => {
    const c = document.getElementById('strain-canvas');
    const r = c.getBoundingClientRect();
    return { x: r.left + c.clientLeft, y: r.top + c.clientTop };
  });
  for (const [pe, se] of [[40, 60], [100, 20], [-20, 0], [156, 140]]) {
    const i = (pe + 20) / 4;
    const j = se / 4;
    await page.mouse.move(box.x + (i + 0.5) * CELL_PX, box.y + (36 - j - 0.5) * CELL_PX);
    const readout = page.locator('#hover-readout');
    await page.locator(`#hover-readout[data-pe="${pe}"][data-se="${se}"]`).waitFor();
    const shown = Number(await readout.getAttribute('data-value'));
    const expected = slice.body.values[i][j];
    // The viewer reads the float32 form of the slice: equal to the JSON value rounded to float32.
    assert.equal(shown, Math.fround(expected), `PE ${pe} SE ${se}`);
    const text = await readout.textContent();
    assert.ok(text.includes(`PE ${pe}°, SE ${se}°, AR 50°`), text);
    assert.ok(text.includes(`${expected.toFixed(3)} %`), `${text} shows ${expected.toFixed(3)} %`);
  }
});

test('the zones of the slice are listed with the thresholds the API used', { timeout: TIMEOUT }, async () => {
  const zones = await api(server.base, 'GET', `/api/v1/map-sets/${setId}/maps/cuff/zones?ar=50`, { token });
  const info = (await page.locator('#zones-info').textContent()).trim();
  const n = zones.body.zones.length;
  assert.ok(n > 0, 'the cuff map at AR 50° has unsafe zones (its maximum is above 2 %)');
  assert.ok(info.startsWith(`${n} unsafe zone${n === 1 ? "" : "s"} above 2 %`), `${info} (API: ${n} zones)`);
  // Switching zones off redraws without the outlines.
  const withZones = await canvasPixels();
  await page.locator('#show-zones').uncheck();
  await page.locator('#zones-info', { hasText: 'Safety zones hidden.' }).waitFor();
  assert.notEqual(await canvasPixels(), withZones, 'the outlines are drawn on the canvas');
});

test('a patient\'s view shows their multiplied map: hover reads the patient API\'s value', { timeout: TIMEOUT }, async () => {
  const created = await api(server.base, 'POST', '/api/v1/patients', { token, body: {
    pseudonym: `VIEW-${Date.now()}`, name: 'Viewer Patient', date_of_birth: '1958-02-01', sex: 'male', affected_side: 'right' } });
  assert.equal(created.status, 201, created.text);
  const pid = created.body.id;
  const even = { unsafe: 2, damped: 1.5 };
  const put = await api(server.base, 'PUT', `/api/v1/patients/${pid}/strain-settings`, { token, body: {
    model_id: null, version: 0,
    thresholds: { supraspinatus: { unsafe: 3, damped: 2 }, infraspinatus: even, subscapularis: even, teres_minor: even },
    multipliers: { supraspinatus: 1.5, infraspinatus: 1, subscapularis: 1, teres_minor: 1 } } });
  assert.equal(put.status, 200, put.text);

  await page.goto(`${server.base}/#/patients/${pid}`);
  await page.click('#patient-maps');
  await page.locator('#strain-canvas[data-drawn]').waitFor();
  assert.match(page.url(), new RegExp(`#/patients/${pid}/maps$`));
  await page.selectOption('#map-name', 'supraspinatus');
  await page.locator('#strain-canvas[data-map="supraspinatus"]').waitFor();

  const mine = await api(server.base, 'GET', `/api/v1/patients/${pid}/map-set/maps/supraspinatus?ar=-2`, { token });
  const plain = await api(server.base, 'GET', `/api/v1/map-sets/${setId}/maps/supraspinatus?ar=-2`, { token });
  const box = await page.evaluate(() => {
    const c = document.getElementById('strain-canvas');
    const r = c.getBoundingClientRect();
    return { x: r.left + c.clientLeft, y: r.top + c.clientTop };
  });
  const [i, j] = [(80 + 20) / 4, 40 / 4];   // PE 80°, SE 40°
  await page.mouse.move(box.x + (i + 0.5) * CELL_PX, box.y + (36 - j - 0.5) * CELL_PX);
  await page.locator('#hover-readout[data-pe="80"][data-se="40"]').waitFor();
  const shown = Number(await page.locator('#hover-readout').getAttribute('data-value'));
  assert.equal(shown, Math.fround(mine.body.values[i][j]));
  assert.equal(mine.body.values[i][j], 1.5 * plain.body.values[i][j], 'the patient sees supraspinatus × 1.5');
  const info = (await page.locator('#zones-info').textContent()).trim();
  assert.ok(info.endsWith('above 3 %; damped above 2 %.'), `the patient's supraspinatus thresholds: ${info}`);
  const settings = (await page.locator('#patient-settings').textContent()).trim();
  assert.ok(settings.includes('supraspinatus ×1.5') && settings.includes('supraspinatus unsafe 3 %, damped 2 %'), settings);
});

test('a patient whose maps are not built sees live strain at a pose, the value the API gives, and that the maps are pending', { timeout: TIMEOUT }, async () => {
  const models = await api(server.base, 'GET', '/api/v1/models', { token });
  const scaled = models.body.items.find((m) => m.file_name === 'right_arm_scaled_muscles.cwmodel.json');
  assert.ok(scaled, models.text);
  const created = await api(server.base, 'POST', '/api/v1/patients', { token, body: {
    pseudonym: `LIVE-${Date.now()}`, name: 'Live Patient', date_of_birth: '1960-03-04', sex: 'female', affected_side: 'right' } });
  assert.equal(created.status, 201, created.text);
  const pid = created.body.id;
  const even = { unsafe: 2, damped: 1.5 };
  const put = await api(server.base, 'PUT', `/api/v1/patients/${pid}/strain-settings`, { token, body: {
    model_id: scaled.id, version: 0, thresholds: { supraspinatus: even, infraspinatus: even, subscapularis: even, teres_minor: even },
    multipliers: { supraspinatus: 1, infraspinatus: 2, subscapularis: 1, teres_minor: 1 } } });
  assert.equal(put.status, 200, put.text);

  await page.goto(`${server.base}/#/patients/${pid}/maps`);
  await page.locator('#build-maps').waitFor();   // no maps of the scaled model yet
  await page.fill('#live-pe', '60');
  await page.fill('#live-se', '100');
  await page.fill('#live-ar', '20');
  await page.fill('#live-activation', '0.2');
  await page.click('#live-compute');
  await page.locator('#live-table[data-pe="60"][data-se="100"][data-ar="20"]').waitFor();
  const api_ = await api(server.base, 'GET', `/api/v1/patients/${pid}/live-strain?pe=60&se=100&ar=20&activation=0.2`, { token });
  assert.equal(api_.status, 200, api_.text);
  assert.equal(api_.body.model.id, scaled.id);
  for (const t of ['supraspinatus', 'infraspinatus', 'subscapularis', 'teres_minor']) {
    const row = page.locator(`#live-table tr[data-tendon="${t}"]`);
    assert.equal(Number(await row.getAttribute('data-value')), api_.body.strain.tendons[t], t);
    assert.equal(await row.getAttribute('data-zone'), api_.body.zones[t], t);
    assert.ok((await row.textContent()).includes(`${api_.body.strain.tendons[t].toFixed(3)} %`), t);
  }
  assert.equal(Number(await page.locator('#live-table tr[data-tendon="cuff"]').getAttribute('data-value')), api_.body.strain.cuff);
  const status = page.locator('#live-maps-status');
  assert.equal(await status.getAttribute('data-pending'), 'true');
  assert.equal(await status.textContent(), 'Maps pending (not built yet): live strain needs no maps.');
  // A bad value is refused by the API and marked on its input; nothing else changes.
  await page.fill('#live-activation', '3');
  await page.click('#live-compute');
  await page.locator('#live-activation[aria-invalid="true"]').waitFor();
  assert.match(await page.locator('#live-error').textContent(), /activation/);
  await page.locator('#live-table[data-pe="60"]').waitFor();   // the last result stays
  await page.screenshot({ path: path.join(artifactsDir, 'e2e-live-strain.png'), fullPage: true });
});

// The one refusal the live-strain test asks for (activation 3); anything else is an error.
const isExpectedRefusal = (e) => e.status === 400 && (e.url === undefined || /\/live-strain\?.*activation=3/.test(e.url));

test('no console errors, CSP violations or HTTP errors happened', { timeout: TIMEOUT }, async () => {
  assert.deepEqual(cspViolations, []);
  assert.equal(httpErrors.filter(isExpectedRefusal).length, 1, JSON.stringify(httpErrors));
  assert.deepEqual(consoleErrors.filter((e) => !(e.status === 400 && /live-strain/.test(e.url ?? ''))), []);
  assert.deepEqual(httpErrors.filter((e) => !isExpectedRefusal(e)), []);
});
