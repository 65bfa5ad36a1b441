// Models and patient strain settings against the real server on loopback (docs/api.md, "Models" and
// "Strain settings"): the shipped builtins registered once, uploads of the reference .osim files (copied to a
// temp dir first) stored by hash and found again on re-upload, their files and rows surviving a restart on the
// same data dir; strain settings round trip; and bad input refused with the right 4xx, changing nothing (no
// row, no audit entry, no file left in data_dir/models).
import { test, describe, before, after } from 'node:test';
import assert from 'node:assert/strict';
import { createHash } from 'node:crypto';
import { copyFileSync, mkdtempSync, readdirSync, readFileSync, rmSync, existsSync, writeFileSync } from 'node:fs';
import { tmpdir } from 'node:os';
import path from 'node:path';
import { repoRoot, startServer } from '../support/server.mjs';
import {
  bootServer, shutdown, call, raw, serverErrors, assertError, assertStatus, userWithToken, createPatient, createSession, walk, sql, count, snapshot, ISO_MS,
} from './lib/fixtures.mjs';

const SHARED_MODELS = path.join(repoRoot, '..', 'shared', 'models');
const SHIPPED = path.join(repoRoot, 'data', 'models');
const MiB = 1024 * 1024;
const sha256 = (buf) => createHash('sha256').update(buf).digest('hex');
const CUFF = ['Supraspinatus_A', 'Supraspinatus_P', 'Infraspinatus_S', 'Infraspinatus_I', 'TeresMinor', 'Subscapularis_S',
  'Subscapularis_M', 'Subscapularis_I'];
const TENDONS = ['supraspinatus', 'infraspinatus', 'subscapularis', 'teres_minor'];
const MODEL_KEYS = ['archived', 'attribution', 'created_at', 'default_for_strain', 'file_name', 'format', 'id', 'kind', 'licence',
  'name', 'sha256', 'size_bytes', 'summary', 'uploaded_by'].sort();
const SETTINGS_KEYS = ['effective_model_id', 'model_id', 'multipliers', 'patient_id', 'thresholds', 'updated_at', 'version'].sort();

/** The .osim files of shared/models, copied to a temp dir (shared/ is read-only and is never written). */
function copyOsimFixtures() {
  const dir = mkdtempSync(path.join(tmpdir(), 'cw-models-'));
  const files = readdirSync(SHARED_MODELS).filter((f) => f.endsWith('.osim')).sort();
  for (const f of files) copyFileSync(path.join(SHARED_MODELS, f), path.join(dir, f));
  return { dir, files: files.map((f) => ({ name: f, path: path.join(dir, f), bytes: readFileSync(path.join(dir, f)) })) };
}

const shippedFiles = () => readdirSync(SHIPPED).filter((f) => f.endsWith('.cwmodel.json')).sort();
const modelFiles = (dataDir) => (existsSync(path.join(dataDir, 'models')) ? readdirSync(path.join(dataDir, 'models')).sort() : []);

function upload(ctx, token, bytes, { type = 'application/xml', query = '' } = {}) {
  return call(ctx.base, 'POST', `/api/v1/models${query}`, { token, raw: bytes, headers: { 'Content-Type': type } });
}

function assertModel(m) {
  assert.deepEqual(Object.keys(m).sort(), MODEL_KEYS);
  assert.ok(Number.isInteger(m.id) && m.id > 0);
  assert.match(m.sha256, /^[0-9a-f]{64}$/);
  assert.match(m.created_at, ISO_MS);
  assert.ok(['builtin', 'uploaded'].includes(m.kind));
  assert.ok(['osim', 'cwmodel'].includes(m.format));
  assert.equal(typeof m.summary, 'object');
  assert.deepEqual(Object.keys(m.summary.rotator_cuff).sort(), [...CUFF].sort());
}

function defaultSettingsBody(overrides = {}) {
  const thresholds = Object.fromEntries(TENDONS.map((t) => [t, { unsafe: 2, damped: 1.5 }]));
  const multipliers = Object.fromEntries(TENDONS.map((t) => [t, 1]));
  return { model_id: null, thresholds, multipliers, ...overrides };
}

describe('models and strain settings: happy paths, roles, restart', () => {
  let ctx;
  let A;
  let c1, t1, d1;
  let PA;
  let fixtures;
  const uploaded = {}; // file name -> model
  let builtins;

  before(async () => {
    fixtures = copyOsimFixtures();
    ctx = await bootServer();
    A = ctx.adminToken;
    [c1, t1, d1] = await Promise.all([
      userWithToken(ctx, { username: 'models.clin', role: 'clinician' }),
      userWithToken(ctx, { username: 'models.tele', role: 'teleoperator' }),
      userWithToken(ctx, { username: 'models.dev', role: 'device' }),
    ]);
    PA = await createPatient(ctx, A, { clinician_ids: [c1.id] });
  });

  after(async () => {
    await shutdown(ctx);
    if (fixtures) rmSync(fixtures.dir, { recursive: true, force: true });
  });

  test('the shipped model files are builtin models, once each, with their header licence, and stored in the data dir', async () => {
    const items = await walk(ctx.base, '/api/v1/models', A);
    builtins = items.filter((m) => m.kind === 'builtin');
    assert.deepEqual(builtins.map((m) => m.file_name).sort(), shippedFiles());
    for (const m of builtins) {
      assertModel(m);
      const bytes = readFileSync(path.join(SHIPPED, m.file_name));
      const header = JSON.parse(bytes).header;
      assert.equal(m.sha256, sha256(bytes));
      assert.equal(m.size_bytes, bytes.length);
      assert.equal(m.format, 'cwmodel');
      assert.equal(m.uploaded_by, null);
      assert.equal(m.licence, header.licence);
      assert.equal(m.attribution, header.attribution);
      assert.deepEqual(readFileSync(path.join(ctx.server.dataDir, 'models', `${m.sha256}.cwmodel.json`)), bytes);
    }
    // The default model for strain is the generic Thoracoscapular model, and it has all eight cuff elements.
    const defaults = builtins.filter((m) => m.default_for_strain);
    assert.deepEqual(defaults.map((m) => m.file_name), ['thoracoscapular_generic.cwmodel.json']);
    assert.equal(defaults[0].summary.rotator_cuff_complete, true);
    assert.equal(defaults[0].summary.glenohumeral_coordinates, true);
    // The skeleton-only model has no muscles, so no cuff elements.
    const skeleton = builtins.find((m) => m.file_name === 'right_arm_scaled_skeleton.cwmodel.json');
    assert.deepEqual(skeleton.summary.muscles, []);
    assert.equal(skeleton.summary.rotator_cuff_complete, false);
  });

  test('a clinician uploads each reference .osim: 201, stored by hash, attributed to the uploader, audited', async () => {
    for (const f of fixtures.files) {
      const r = await upload(ctx, c1.token, f.bytes, { query: `?file_name=${encodeURIComponent(f.name)}` });
      assertStatus(r, 201, f.name);
      const m = r.body;
      assertModel(m);
      assert.equal(m.kind, 'uploaded');
      assert.equal(m.format, 'osim');
      assert.equal(m.sha256, sha256(f.bytes));
      assert.equal(m.size_bytes, f.bytes.length);
      assert.equal(m.file_name, f.name);
      assert.equal(m.uploaded_by, c1.id);
      assert.equal(m.licence, 'unknown');
      assert.equal(m.attribution, 'unknown — supplied by models.clin');
      assert.equal(m.default_for_strain, false);
      // The version the document declares (its <OpenSimDocument Version="...">).
      const declared = Number(/<OpenSimDocument\s+Version="(\d+)"/.exec(f.bytes.toString('utf8'))[1]);
      assert.equal(m.summary.opensim_version, declared);
      const muscles = (f.bytes.toString('utf8').match(/<Millard2012EquilibriumMuscle\s+name=/g) || []).length;
      assert.equal(m.summary.muscles.length, muscles, `${f.name}: muscles in the summary`);
      assert.deepEqual(readFileSync(path.join(ctx.server.dataDir, 'models', `${m.sha256}.osim`)), f.bytes);
      uploaded[f.name] = m;
    }
    // The generic Thoracoscapular model: 33 muscle elements (data/models/README.md), all 8 cuff elements.
    const ts = uploaded['ThoracoscapularShoulderModel.osim'];
    assert.equal(ts.summary.muscles.length, 33);
    assert.equal(ts.summary.rotator_cuff_complete, true);
    assert.equal(uploaded['right_arm_GH_full_scaled_preservingMass.osim'].summary.rotator_cuff_complete, false);
    assert.equal(count(ctx.dbFile, 'audit_log', `action = 'model.upload' AND actor_id = ${c1.id}`), fixtures.files.length);
  });

  test('licence, attribution and name given with an .osim upload are kept', async () => {
    const bytes = Buffer.from(fixtures.files[0].bytes.toString('utf8').replace('<OpenSimDocument', '<!-- a copy -->\n<OpenSimDocument'));
    const r = await upload(ctx, A, bytes, { query: '?name=Edited%20copy&licence=CC%20BY%204.0&attribution=Lab%20X' });
    assertStatus(r, 201);
    assert.equal(r.body.name, 'Edited copy');
    assert.equal(r.body.licence, 'CC BY 4.0');
    assert.equal(r.body.attribution, 'Lab X');
    uploaded.copy = r.body;
  });

  test('an upload above the 1 MiB limit of other endpoints but under models.upload_limit_bytes is accepted', async () => {
    const text = fixtures.files.find((f) => f.name === 'ThoracoscapularShoulderModel.osim').bytes.toString('utf8');
    const padded = Buffer.from(text.replace('<OpenSimDocument', `<!-- ${'padding '.repeat(256 * 1024)}-->\n<OpenSimDocument`));
    assert.ok(padded.length > 2 * MiB);
    const r = await upload(ctx, A, padded, { query: '?name=Padded' });
    assertStatus(r, 201);
    assert.equal(r.body.size_bytes, padded.length);
    assert.equal(r.body.summary.muscles.length, 33);
    uploaded.padded = r.body;
  });

  test('uploading the same file again returns the same model with 200 and adds nothing', async () => {
    const before = { rows: count(ctx.dbFile, 'models'), audit: count(ctx.dbFile, 'audit_log'), files: modelFiles(ctx.server.dataDir) };
    for (const f of fixtures.files) {
      // Another user, another media type, another name: the bytes decide.
      const r = await upload(ctx, A, f.bytes, { type: 'application/octet-stream', query: '?name=again' });
      assertStatus(r, 200, f.name);
      assert.deepEqual(r.body, uploaded[f.name]);
    }
    // A shipped file uploaded by hand is that builtin.
    const shipped = readFileSync(path.join(SHIPPED, 'thoracoscapular_generic.cwmodel.json'));
    const r = await upload(ctx, c1.token, shipped, { type: 'application/json' });
    assertStatus(r, 200);
    assert.equal(r.body.kind, 'builtin');
    assert.equal(r.body.default_for_strain, true);
    assert.deepEqual({ rows: count(ctx.dbFile, 'models'), audit: count(ctx.dbFile, 'audit_log'), files: modelFiles(ctx.server.dataDir) }, before);
  });

  test('GET /models/{id} gives the same record as the upload; unknown ids are 404', async () => {
    for (const m of Object.values(uploaded)) {
      const r = await call(ctx.base, 'GET', `/api/v1/models/${m.id}`, { token: c1.token });
      assertStatus(r, 200);
      assert.deepEqual(r.body, m);
    }
    assertError(await call(ctx.base, 'GET', '/api/v1/models/999999', { token: A }), 404, 'not_found');
  });

  test('the list pages with a cursor without gaps or repeats, oldest first; kind filters', async () => {
    const all = await walk(ctx.base, '/api/v1/models?limit=200', A);
    const paged = await walk(ctx.base, '/api/v1/models?limit=2', A);
    assert.deepEqual(paged.map((m) => m.id), all.map((m) => m.id));
    assert.equal(new Set(all.map((m) => m.id)).size, all.length);
    assert.deepEqual(all.map((m) => m.id), [...all.map((m) => m.id)].sort((a, b) => a - b));
    const up = await walk(ctx.base, '/api/v1/models?kind=uploaded', A);
    assert.deepEqual(up.map((m) => m.id).sort(), Object.values(uploaded).map((m) => m.id).sort());
    assertError(await call(ctx.base, 'GET', '/api/v1/models?kind=osim', { token: A }), 400, 'invalid_query', 'kind');
    assertError(await call(ctx.base, 'GET', '/api/v1/models?cursor=garbage', { token: A }), 400, 'invalid_cursor');
  });

  test('teleoperators and devices read models but may not upload; no token is 401', async () => {
    for (const u of [t1, d1]) {
      assertStatus(await call(ctx.base, 'GET', '/api/v1/models', { token: u.token }), 200, u.username);
      assertStatus(await call(ctx.base, 'GET', `/api/v1/models/${builtins[0].id}`, { token: u.token }), 200, u.username);
      assertError(await upload(ctx, u.token, fixtures.files[0].bytes), 403, 'forbidden');
    }
    assertError(await call(ctx.base, 'GET', '/api/v1/models'), 401, 'unauthorized');
  });

  test('strain settings: defaults until stored, then a versioned full replacement, audited without the values', async () => {
    const url = `/api/v1/patients/${PA.id}/strain-settings`;
    const def = builtins.find((m) => m.default_for_strain);
    let r = await call(ctx.base, 'GET', url, { token: c1.token });
    assertStatus(r, 200);
    assert.deepEqual(Object.keys(r.body).sort(), SETTINGS_KEYS);
    assert.deepEqual(r.body, { ...defaultSettingsBody(), patient_id: PA.id, effective_model_id: def.id, updated_at: null, version: 0 });

    const body = defaultSettingsBody({ model_id: uploaded['ThoracoscapularShoulderModel.osim'].id, version: 0 });
    body.thresholds.supraspinatus = { unsafe: 1.2, damped: 0.8 };   // a repaired supraspinatus: more conservative
    body.multipliers.supraspinatus = 1.5;
    r = await call(ctx.base, 'PUT', url, { token: c1.token, body });
    assertStatus(r, 200);
    assert.equal(r.body.version, 1);
    assert.match(r.body.updated_at, ISO_MS);
    const { version, ...stored } = body;
    assert.deepEqual({ ...r.body, updated_at: null, version: null },
      { ...stored, patient_id: PA.id, effective_model_id: body.model_id, updated_at: null, version: null });
    const got = await call(ctx.base, 'GET', url, { token: A });
    assert.deepEqual(got.body, r.body);

    // A stale version is refused and changes nothing.
    assertError(await call(ctx.base, 'PUT', url, { token: A, body: { ...body, version: 0 } }), 409, 'conflict', 'version');
    assert.deepEqual((await call(ctx.base, 'GET', url, { token: A })).body, r.body);

    // Back to the default model (null), without a version (last writer wins).
    r = await call(ctx.base, 'PUT', url, { token: A, body: { ...stored, model_id: null } });
    assertStatus(r, 200);
    assert.equal(r.body.version, 2);
    assert.equal(r.body.model_id, null);
    assert.equal(r.body.effective_model_id, def.id);

    const audit = await call(ctx.base, 'GET', `/api/v1/audit?target_type=patient&target_id=${PA.id}&action=strain_settings.update`, { token: A });
    assertStatus(audit, 200);
    assert.equal(audit.body.items.length, 2);
    const first = audit.body.items[1];
    assert.equal(first.actor_id, c1.id);
    assert.equal(first.target_ref, PA.pseudonym);
    assert.deepEqual(first.changes['thresholds.supraspinatus'], { changed: true });
    assert.deepEqual(first.changes['multipliers.supraspinatus'], { changed: true });
    assert.equal(first.changes['thresholds.infraspinatus'], undefined);
    assert.ok(!JSON.stringify(first.changes).includes('1.2'), 'threshold values are not copied into the audit log');

    // A teleoperator who does not operate the patient's sessions sees nothing; a device has no patient access.
    assertError(await call(ctx.base, 'GET', url, { token: t1.token }), 403, 'forbidden');
    assertError(await call(ctx.base, 'GET', url, { token: d1.token }), 403, 'forbidden');
    // Once they operate one of the patient's sessions they read the settings, as they read the patient; never write.
    await createSession(ctx, A, { patient_id: PA.id, teleoperator_id: t1.id });
    const seen = await call(ctx.base, 'GET', url, { token: t1.token });
    assertStatus(seen, 200);
    assert.deepEqual(seen.body, r.body);
    assertError(await call(ctx.base, 'PUT', url, { token: t1.token, body: stored }), 403, 'forbidden');
    assert.equal((await call(ctx.base, 'GET', url, { token: A })).body.version, 2);
  });

  test('after a restart on the same data dir: the same models, files and settings; builtins still once each', async () => {
    const beforeModels = await walk(ctx.base, '/api/v1/models?archived=all', A);
    const beforeSettings = (await call(ctx.base, 'GET', `/api/v1/patients/${PA.id}/strain-settings`, { token: A })).body;
    const dataDir = ctx.server.dataDir;
    await ctx.server.stop({ keepData: true });
    // What a crash between writing a file and committing its row leaves: a temporary file, or a file no row names.
    const orphan = path.join(dataDir, 'models', `${'0'.repeat(64)}.osim`);
    const temporary = path.join(dataDir, 'models', `${'1'.repeat(64)}.osim.tmp.4242.0.17`);   // common::write_file_atomically's
    const legacy = path.join(dataDir, 'models', '.upload-123.tmp');                               // an earlier version's
    writeFileSync(orphan, fixtures.files[0].bytes);
    writeFileSync(temporary, 'partial');
    writeFileSync(legacy, 'partial');
    const again = await bootServer({ dataDir });
    again.ownsData = dataDir;
    ctx = { ...again, server: { ...again.server, stop: async () => { await again.server.stop(); rmSync(dataDir, { recursive: true, force: true }); } } };
    const afterModels = await walk(ctx.base, '/api/v1/models?archived=all', ctx.adminToken);
    assert.deepEqual(afterModels, beforeModels);
    assert.deepEqual(afterModels.filter((m) => m.kind === 'builtin').map((m) => m.file_name).sort(), shippedFiles());
    for (const m of afterModels) {
      const ext = m.format === 'osim' ? 'osim' : 'cwmodel.json';
      assert.equal(sha256(readFileSync(path.join(dataDir, 'models', `${m.sha256}.${ext}`))), m.sha256);
    }
    // The leftovers are gone; every file left is a model's.
    assert.ok(!existsSync(orphan) && !existsSync(temporary) && !existsSync(legacy), 'orphans of an interrupted upload are removed on start');
    assert.equal(modelFiles(dataDir).length, afterModels.length);
    assert.equal(count(ctx.dbFile, 'audit_log', "action = 'model.register'"), shippedFiles().length);
    const afterSettings = await call(ctx.base, 'GET', `/api/v1/patients/${PA.id}/strain-settings`, { token: ctx.adminToken });
    assert.deepEqual(afterSettings.body, beforeSettings);
    // And an upload after the restart is still recognised.
    const r = await upload(ctx, ctx.adminToken, fixtures.files[0].bytes);
    assertStatus(r, 200);
    assert.equal(r.body.id, uploaded[fixtures.files[0].name].id);
  });

  test('no request answered 5xx', () => {
    assert.deepEqual(serverErrors, []);
  });
});

describe('models and strain settings: bad input is refused with a clear 4xx and changes nothing', () => {
  let ctx;
  let A;
  let c1, t1;
  let PA, PB;
  let fixtures;
  let skeleton;

  before(async () => {
    fixtures = copyOsimFixtures();
    ctx = await bootServer();
    A = ctx.adminToken;
    [c1, t1] = await Promise.all([
      userWithToken(ctx, { username: 'bad.models.clin', role: 'clinician' }),
      userWithToken(ctx, { username: 'bad.models.tele', role: 'teleoperator' }),
    ]);
    PA = await createPatient(ctx, A, { clinician_ids: [c1.id] });
    PB = await createPatient(ctx, A, {});
    skeleton = (await walk(ctx.base, '/api/v1/models', A)).find((m) => m.file_name === 'right_arm_scaled_skeleton.cwmodel.json');
    // One stored setting, so that a refused PUT has something to leave alone.
    assertStatus(await call(ctx.base, 'PUT', `/api/v1/patients/${PA.id}/strain-settings`, { token: A, body: defaultSettingsBody() }), 200);
  });

  after(async () => {
    await shutdown(ctx);
    if (fixtures) rmSync(fixtures.dir, { recursive: true, force: true });
  });

  const state = () => [
    snapshot(ctx.dbFile),
    sql(ctx.dbFile, 'SELECT COUNT(*) FROM audit_log; SELECT id, sha256, archived FROM models ORDER BY id;' +
      ' SELECT patient_id, quote(model_id), thresholds, multipliers, updated_at, version FROM patient_strain_settings ORDER BY 1;'),
    modelFiles(ctx.server.dataDir).join(','),
  ].join('\n');

  async function rejected(send, status, code, field) {
    const before = state();
    const res = await send();
    assertError(res, status, code, field);
    assert.equal(state(), before, 'a refused request must change nothing (rows, audit, files in data_dir/models)');
    return res;
  }

  const osim = () => fixtures.files.find((f) => f.name === 'right_arm_GH_full_scaled_preservingMass.osim').bytes.toString('utf8');

  test('model uploads that are not model files: 400 (not XML / not JSON), 415 (media type), 413 (too large)', async () => {
    await rejected(() => upload(ctx, A, Buffer.from('hello, this is not XML')), 400, 'malformed_xml');
    await rejected(() => upload(ctx, A, Buffer.from('<OpenSimDocument><Model></OpenSimDocument>')), 400, 'malformed_xml');
    const truncated = osim().slice(0, 5000);
    const r = await rejected(() => upload(ctx, A, Buffer.from(truncated)), 400, 'malformed_xml');
    assert.match(r.body.error.message, /line \d+/);
    await rejected(() => upload(ctx, A, Buffer.from('{"format": "cuffwatch-model",'), { type: 'application/json' }), 400, 'malformed_json');
    await rejected(() => upload(ctx, A, Buffer.from('<x/>'), { type: 'application/json' }), 400, 'malformed_json');
    await rejected(() => upload(ctx, A, Buffer.from('plain words'), { type: 'application/octet-stream' }), 400, 'not_a_model_file');
    await rejected(() => upload(ctx, A, Buffer.from([0x3c, 0x61, 0xff, 0xfe, 0x3e])), 400, 'invalid_encoding');
    await rejected(() => upload(ctx, A, Buffer.alloc(0)), 400, 'missing_body');
    await rejected(() => upload(ctx, A, Buffer.from(osim()), { type: 'text/plain' }), 415, 'unsupported_media_type');
    await rejected(() => upload(ctx, A, Buffer.from(osim()), { type: 'multipart/form-data; boundary=x' }), 415, 'unsupported_media_type');
    // Over models.upload_limit_bytes (8 MiB), with a Content-Length or chunked: refused, whatever it holds.
    const big = Buffer.alloc(8 * MiB + 1, 0x20);
    const headers = { 'Content-Type': 'application/xml', Authorization: `Bearer ${A}` };
    for (const chunked of [false, true]) {
      const r = await rejected(() => raw(ctx.base, { method: 'POST', path: '/api/v1/models', headers, body: big, chunked }), 413, 'body_too_large');
      assert.match(r.body.error.message, /8388608 bytes/);
    }
    // Other endpoints keep server.body_limit_bytes (1 MiB).
    await rejected(() => raw(ctx.base, { method: 'POST', path: '/api/v1/patients', body: Buffer.alloc(MiB + 1, 0x20),
      headers: { 'Content-Type': 'application/json', Authorization: `Bearer ${A}` } }), 413, 'body_too_large');
  });

  test('well-formed files that do not load as a model: 422 with the model core\'s message naming the place', async () => {
    let r = await rejected(() => upload(ctx, A, Buffer.from('<?xml version="1.0"?><note>not a model</note>')), 422, 'invalid_model');
    assert.match(r.body.error.message, /OpenSimDocument/);
    // An unsupported component: the first WeldJoint made a BallJoint, which the reader does not compute.
    const text = osim();
    const open = text.indexOf('<WeldJoint name="scapula_to_ground">');
    assert.ok(open > 0, 'fixture: the WeldJoint to replace');
    const close = text.indexOf('</WeldJoint>', open);
    const ball = `${text.slice(0, open)}<BallJoint name="scapula_to_ground">${text.slice(open + '<WeldJoint name="scapula_to_ground">'.length, close)}</BallJoint>${text.slice(close + '</WeldJoint>'.length)}`;
    const line = text.slice(0, open).split('\n').length;
    r = await rejected(() => upload(ctx, c1.token, Buffer.from(ball), { query: '?file_name=ball.osim' }), 422, 'invalid_model');
    assert.match(r.body.error.message, /BallJoint/);
    assert.ok(r.body.error.message.includes(`ball.osim:${line}`), `the message names the file and line ${line}: ${r.body.error.message}`);
    assert.match(r.body.error.message, /unsupported joint type/);
    // A JSON object that is not a product model file.
    r = await rejected(() => upload(ctx, A, Buffer.from('{"format": "something-else"}'), { type: 'application/json' }), 422, 'invalid_model');
    // A product file with a broken reference: the reader names the JSON pointer.
    const product = JSON.parse(readFileSync(path.join(SHIPPED, 'right_arm_scaled_skeleton.cwmodel.json'), 'utf8'));
    product.model.bodies[1].mass = 'heavy';
    r = await rejected(() => upload(ctx, A, Buffer.from(JSON.stringify(product)), { type: 'application/json' }), 422, 'invalid_model');
    assert.match(r.body.error.message, /\/model\/bodies\/1\/mass/);
  });

  test('bad upload parameters: 400 naming the parameter', async () => {
    const shipped = readFileSync(path.join(SHIPPED, 'right_arm_scaled_skeleton.cwmodel.json'));
    await rejected(() => upload(ctx, A, Buffer.from(osim()), { query: '?colour=red' }), 400, 'invalid_query', 'colour');
    await rejected(() => upload(ctx, A, Buffer.from(osim()), { query: '?file_name=..%2Fescape.osim' }), 400, 'invalid_query', 'file_name');
    await rejected(() => upload(ctx, A, Buffer.from(osim()), { query: '?name=' }), 400, 'invalid_query', 'name');
    await rejected(() => upload(ctx, A, shipped, { type: 'application/json', query: '?licence=MIT' }), 400, 'invalid_query', 'licence');
  });

  test('strain settings that are not valid: 400 naming the field', async () => {
    const url = `/api/v1/patients/${PA.id}/strain-settings`;
    const put = (body, token = A) => () => call(ctx.base, 'PUT', url, { token, body });
    const rawPut = (text) => () => call(ctx.base, 'PUT', url, { token: A, raw: text, headers: { 'Content-Type': 'application/json' } });
    const b = defaultSettingsBody;
    const withThreshold = (t, v) => { const x = b(); x.thresholds[t] = v; return x; };
    const withMultiplier = (t, v) => { const x = b(); x.multipliers[t] = v; return x; };
    await rejected(put(b({ model_id: 999999 })), 400, 'invalid_field', 'model_id');
    await rejected(put(b({ model_id: skeleton.id })), 400, 'invalid_field', 'model_id');   // no rotator cuff
    await rejected(put(withThreshold('supraspinatus', { unsafe: 2, damped: 2 })), 400, 'invalid_field', 'thresholds.supraspinatus.damped');
    await rejected(put(withThreshold('teres_minor', { unsafe: 1, damped: 3 })), 400, 'invalid_field', 'thresholds.teres_minor.damped');
    await rejected(put(withThreshold('infraspinatus', { unsafe: 25, damped: 3 })), 400, 'invalid_field', 'thresholds.infraspinatus.unsafe');
    await rejected(put(withThreshold('infraspinatus', { unsafe: 2, damped: 0 })), 400, 'invalid_field', 'thresholds.infraspinatus.damped');
    await rejected(put(withThreshold('infraspinatus', { unsafe: '2', damped: 1 })), 400, 'invalid_field', 'thresholds.infraspinatus.unsafe');
    await rejected(put(withThreshold('subscapularis', { unsafe: 2 })), 400, 'missing_field', 'thresholds.subscapularis.damped');
    await rejected(put(withMultiplier('teres_minor', 5)), 400, 'invalid_field', 'multipliers.teres_minor');
    await rejected(put(withMultiplier('teres_minor', 0.1)), 400, 'invalid_field', 'multipliers.teres_minor');
    await rejected(put({ ...b(), multipliers: { ...b().multipliers, deltoid: 1 } }), 400, 'unknown_field', 'multipliers.deltoid');
    const { thresholds, ...noThresholds } = b();
    await rejected(put(noThresholds), 400, 'missing_field', 'thresholds');
    const { model_id, ...noModel } = b();
    await rejected(put(noModel), 400, 'missing_field', 'model_id');
    await rejected(put({ ...b(), colour: 'red' }), 400, 'unknown_field', 'colour');
    // NaN is not JSON, and neither (for the server's parser) is a number beyond a double's range.
    await rejected(rawPut(JSON.stringify(b()).replace('"unsafe":2', '"unsafe":NaN')), 400, 'malformed_json');
    await rejected(rawPut(JSON.stringify(b()).replace('"unsafe":2', '"unsafe":1e400')), 400, 'malformed_json');
    await rejected(put({ ...b(), version: 7 }), 409, 'conflict', 'version');
  });

  test('strain settings of a patient the caller may not see or change: 403/404', async () => {
    const body = defaultSettingsBody();
    await rejected(() => call(ctx.base, 'PUT', `/api/v1/patients/${PB.id}/strain-settings`, { token: c1.token, body }), 403, 'forbidden');
    await rejected(() => call(ctx.base, 'GET', `/api/v1/patients/${PB.id}/strain-settings`, { token: c1.token }), 403, 'forbidden');
    await rejected(() => call(ctx.base, 'PUT', `/api/v1/patients/${PA.id}/strain-settings`, { token: t1.token, body }), 403, 'forbidden');
    await rejected(() => call(ctx.base, 'PUT', '/api/v1/patients/999999/strain-settings', { token: A, body }), 404, 'not_found');
    await rejected(() => call(ctx.base, 'DELETE', `/api/v1/patients/${PA.id}/strain-settings`, { token: A }), 405, 'method_not_allowed');
  });

  test('no request answered 5xx', () => {
    assert.deepEqual(serverErrors, []);
  });
});

describe('models.builtin_dir', () => {
  test('a folder that does not exist stops start-up, naming the key', async () => {
    const dataDir = mkdtempSync(path.join(tmpdir(), 'cw-builtins-data-'));
    try {
      await assert.rejects(startServer({ dataDir, args: ['--no-demo'], env: { CUFFWATCH_MODELS_BUILTIN_DIR: '/nonexistent/cuffwatch-models' } }),
        /models\.builtin_dir: \/nonexistent\/cuffwatch-models is not a folder/);
    } finally {
      rmSync(dataDir, { recursive: true, force: true });
    }
  });

  test('another folder: its files are the builtins, and without the generic model there is no default for strain', async () => {
    const dir = mkdtempSync(path.join(tmpdir(), 'cw-builtins-'));
    copyFileSync(path.join(SHIPPED, 'right_arm_scaled_muscles.cwmodel.json'), path.join(dir, 'right_arm_scaled_muscles.cwmodel.json'));
    let ctx;
    try {
      ctx = await bootServer({ env: { CUFFWATCH_MODELS_BUILTIN_DIR: dir } });
      const items = await walk(ctx.base, '/api/v1/models', ctx.adminToken);
      assert.deepEqual(items.map((m) => [m.kind, m.file_name, m.default_for_strain]), [['builtin', 'right_arm_scaled_muscles.cwmodel.json', false]]);
      const p = await createPatient(ctx, ctx.adminToken, {});
      const r = await call(ctx.base, 'GET', `/api/v1/patients/${p.id}/strain-settings`, { token: ctx.adminToken });
      assertStatus(r, 200);
      assert.equal(r.body.effective_model_id, null);
    } finally {
      await shutdown(ctx);
      rmSync(dir, { recursive: true, force: true });
    }
  });
});
