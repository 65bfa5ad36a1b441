// The strain-map viewer: one PE × SE slice of a map set as a heatmap, for a model (#/maps) or for one patient
// (#/patients/:id/maps: their model, tendon multipliers and thresholds). Selectors for the map (element, tendon
// or cuff), AR and activation; safety zones outlined; hovering reads the pose and the value of the node under
// the pointer. A set still building shows its progress and can be cancelled. A patient's page also computes live
// strain at a chosen pose (live_strain_panel.js), which needs no map: it answers while the maps are pending.
import { h, clear, select, field } from '../dom.js';
import { get, post, getSlice } from '../api.js';
import { errorBox, showError, clearErrors, isIgnorable } from '../forms.js';
import { hasRole } from '../session.js';
import { layout, paintHeatmap, paintZones, paintLegend } from '../heatmap.js';
import { liveStrainPanel } from './live_strain_panel.js';

export const title = 'Strain maps';

const CELL_PX = 12;
const POLL_MS = 500;

const fmtValue = (v) => `${v.toFixed(3)} %`;
const fmtDeg = (d) => `${Math.round(d * 100) / 100}°`;

function setLabel(s) {
  const what = s.activation_levels && s.activation_levels.length ? `active (${s.activation_levels.length} levels)` : 'passive';
  return `#${s.id} · ${s.model?.name ?? `model ${s.model_id}`} · ${what} · ${s.aggregate}`;
}

/** Grid node values of an axis {start_deg, step_deg, count}. */
const nodes = (axis) => Array.from({ length: axis.count }, (_, i) => axis.start_deg + i * axis.step_deg);

export async function render(ctx) {
  const patientId = ctx.params.id || null;
  const box = errorBox();
  const status = h('p', { id: 'map-status', class: 'muted', role: 'status' }, 'Loading…');
  const controls = h('div', { class: 'toolbar map-controls', id: 'map-controls' });
  const canvas = h('canvas', { id: 'strain-canvas', class: 'heatmap', 'aria-label': 'Strain heatmap: PE to the right, SE upwards' });
  const legend = h('canvas', { id: 'strain-legend', class: 'legend-bar', 'aria-hidden': 'true' });
  const legendLo = h('span', { id: 'legend-min' });
  const legendHi = h('span', { id: 'legend-max' });
  const readout = h('p', { id: 'hover-readout', class: 'readout', 'aria-live': 'polite' }, 'Point at the map to read a pose and its strain.');
  const zonesInfo = h('p', { id: 'zones-info', class: 'muted small' });
  const figure = h('div', { class: 'map-figure', hidden: true },
    h('div', { class: 'map-axes' }, h('span', { class: 'axis-y' }, 'SE (°) ↑'), canvas, h('span', { class: 'axis-x' }, 'PE (°) →')),
    h('div', { class: 'legend' }, legendLo, legend, legendHi),
    readout, zonesInfo);
  ctx.main.append(h('section', { class: 'page' },
    patientId ? h('p', { class: 'crumbs' }, h('a', { href: `#/patients/${patientId}` }, '← Patient')) : null,
    h('div', { class: 'page-head' }, h('h1', { tabindex: '-1' }, patientId ? 'Patient strain maps' : 'Strain maps')),
    box, status, controls, figure,
    patientId ? liveStrainPanel(patientId, ctx.signal) : null));

  // What is shown: the set, the map name, the AR node, the activation level, zones on/off.
  const state = { set: null, map: ctx.query.get('map') || 'cuff', ar: null, activation: null, zones: true, fixedScale: true, slice: null, lay: null };
  let pollTimer = null;
  ctx.signal.addEventListener('abort', () => clearTimeout(pollTimer));
  const base = () => (patientId ? `/patients/${patientId}/map-set` : `/map-sets/${state.set.id}`);

  async function loadSets() {
    if (patientId) {
      const info = await get(`/patients/${patientId}/map-set`, undefined, ctx.signal);
      return { sets: info.map_set ? [info.map_set] : [], patient: info };
    }
    const [sets, models] = await Promise.all([get('/map-sets', { limit: 200 }, ctx.signal), get('/models', { limit: 200 }, ctx.signal)]);
    return { sets: sets.items || [], models: models.items || [] };
  }

  let loaded;
  try {
    loaded = await loadSets();
  } catch (err) {
    if (isIgnorable(err)) return;
    clear(status);
    showError(box, err, null);
    return;
  }

  if (patientId && loaded.patient) {
    // Say what the patient's view changes: the model, the multiplied tendons and thresholds that differ from 2 % / 1.5 %.
    const st = loaded.patient.settings;
    const scaled = Object.entries(st.multipliers).filter(([, m]) => m !== 1).map(([t, m]) => `${t} ×${m}`);
    const own = Object.entries(st.thresholds).filter(([, th]) => th.unsafe !== 2 || th.damped !== 1.5)
      .map(([t, th]) => `${t} unsafe ${th.unsafe} %, damped ${th.damped} %`);
    ctx.main.querySelector('.page-head').after(h('p', { id: 'patient-settings', class: 'muted small' },
      `Model: ${loaded.patient.model.name}. `,
      scaled.length ? `Multipliers: ${scaled.join(', ')}. ` : 'No tendon multipliers. ',
      own.length ? `Own thresholds: ${own.join('; ')}.` : 'Default thresholds (unsafe 2 %, damped 1.5 %).'));
  }

  const wanted = Number(ctx.query.get('set')) || null;
  state.set = loaded.sets.find((s) => s.id === wanted) || loaded.sets.find((s) => s.status === 'ready') || loaded.sets[0] || null;

  async function build(modelId) {
    clearErrors(box);
    try {
      const body = patientId ? undefined : { model_id: modelId };
      state.set = patientId ? (await post(`/patients/${patientId}/map-set`, {}, ctx.signal)).map_set : await post('/map-sets', body, ctx.signal);
      paint();
    } catch (err) {
      if (!isIgnorable(err)) showError(box, err, null);
    }
  }

  function paintMissing() {
    figure.hidden = true;
    clear(controls);
    if (patientId) {
      const model = loaded.patient?.model;
      clear(status, `No strain maps built yet for this patient's model${model ? ` (${model.name})` : ''}.`);
      if (hasRole('admin', 'clinician')) controls.append(h('button', { id: 'build-maps', class: 'button primary', type: 'button', on: { click: () => build() } }, 'Build passive maps'));
      return;
    }
    clear(status, 'No strain maps built yet.');
    if (!hasRole('admin', 'clinician') || !loaded.models?.length) return;
    const modelSel = select({ id: 'build-model' }, loaded.models.map((m) => [String(m.id), m.name]));
    controls.append(field('Model', modelSel),
      h('button', { id: 'build-maps', class: 'button primary', type: 'button', on: { click: () => build(Number(modelSel.value)) } }, 'Build passive maps'));
  }

  async function poll() {
    try {
      state.set = await get(patientId ? `/patients/${patientId}/map-set` : `/map-sets/${state.set.id}`, undefined, ctx.signal)
        .then((r) => (patientId ? r.map_set : r));
      paint();
    } catch (err) {
      if (!isIgnorable(err)) showError(box, err, null);
    }
  }

  function paintBuilding() {
    figure.hidden = true;
    const p = state.set.progress || {};
    const bits = [`Building strain maps: ${Math.floor(p.percent ?? 0)} %`];
    if (p.poses_per_second) bits.push(`${Math.round(p.poses_per_second).toLocaleString('en')} poses/s`);
    if (Number.isFinite(p.eta_seconds)) bits.push(`about ${Math.ceil(p.eta_seconds)} s left`);
    clear(status, state.set.status === 'queued' ? 'Queued: waiting for another build to finish.' : bits.join(' · '));
    clear(controls, h('progress', { id: 'build-progress', max: '100', value: String(p.percent ?? 0) }),
      hasRole('admin', 'clinician') && !patientId
        ? h('button', { id: 'cancel-build', class: 'button', type: 'button', on: { click: cancel } }, 'Cancel')
        : null);
    pollTimer = setTimeout(poll, POLL_MS);
  }

  async function cancel() {
    try {
      state.set = await post(`/map-sets/${state.set.id}/cancel`, undefined, ctx.signal);
      paint();
    } catch (err) {
      if (!isIgnorable(err)) showError(box, err, null);
    }
  }

  function paint() {
    clearTimeout(pollTimer);
    if (!state.set) { paintMissing(); return; }
    if (state.set.status === 'queued' || state.set.status === 'building') { paintBuilding(); return; }
    if (state.set.status !== 'ready') {
      figure.hidden = true;
      clear(controls);
      clear(status, `This map set is ${state.set.status}${state.set.error ? `: ${state.set.error}` : '.'}`);
      if (hasRole('admin', 'clinician')) controls.append(h('button', { id: 'build-maps', class: 'button primary', type: 'button', on: { click: () => build(state.set.model?.id) } }, 'Build again'));
      return;
    }
    paintControls();
    drawSlice();
  }

  function paintControls() {
    const s = state.set;
    const ars = nodes(s.grid.ar);
    if (state.ar === null || !ars.includes(state.ar)) {
      const q = Number(ctx.query.get('ar'));
      state.ar = ars.reduce((best, a) => (Math.abs(a - (Number.isFinite(q) && ctx.query.has('ar') ? q : 0)) < Math.abs(best - (Number.isFinite(q) && ctx.query.has('ar') ? q : 0)) ? a : best), ars[0]);
    }
    const levels = s.activation_levels || [];
    if (levels.length && (state.activation === null || !levels.includes(state.activation))) state.activation = levels[0];
    if (!s.maps.includes(state.map)) state.map = s.maps.includes('cuff') ? 'cuff' : s.maps[0];

    const setSel = patientId ? null : select({ id: 'map-set', on: { change: () => { state.set = loaded.sets.find((x) => String(x.id) === setSel.value); paint(); } } },
      loaded.sets.map((x) => [String(x.id), setLabel(x)]), String(s.id));
    const mapSel = select({ id: 'map-name', on: { change: () => { state.map = mapSel.value; drawSlice(); } } },
      s.maps.map((m) => [m, m]), state.map);
    const arInput = h('input', { id: 'ar', type: 'range', min: String(ars[0]), max: String(ars[ars.length - 1]), step: String(s.grid.ar.step_deg), value: String(state.ar) });
    const arValue = h('output', { id: 'ar-value', for: 'ar' }, fmtDeg(state.ar));
    arInput.addEventListener('input', () => { arValue.textContent = fmtDeg(Number(arInput.value)); });
    arInput.addEventListener('change', () => { state.ar = Number(arInput.value); drawSlice(); });
    const actSel = levels.length
      ? select({ id: 'activation', on: { change: () => { state.activation = Number(actSel.value); drawSlice(); } } },
        levels.map((l) => [String(l), l.toFixed(3)]), String(state.activation))
      : null;
    const zonesBox = h('input', { id: 'show-zones', type: 'checkbox', checked: state.zones, on: { change: () => { state.zones = zonesBox.checked; drawSlice(); } } });
    const scaleBox = h('input', { id: 'fixed-scale', type: 'checkbox', checked: state.fixedScale, on: { change: () => { state.fixedScale = scaleBox.checked; drawSlice(); } } });
    clear(controls,
      setSel ? field('Map set', setSel) : null,
      field('Map', mapSel),
      h('div', { class: 'field' }, h('label', { for: 'ar' }, 'Axial rotation (AR) ', arValue), arInput),
      actSel ? field('Activation', actSel) : null,
      h('div', { class: 'check' }, zonesBox, h('label', { for: 'show-zones' }, 'Show safety zones')),
      h('div', { class: 'check' }, scaleBox, h('label', { for: 'fixed-scale' }, 'One colour scale for every AR')));
  }

  // The colour scale: the map's range over the whole set (so AR slices compare), or this slice's own.
  const TENDON_OF = { Supraspinatus_A: 'supraspinatus', Supraspinatus_P: 'supraspinatus', Infraspinatus_S: 'infraspinatus',
    Infraspinatus_I: 'infraspinatus', TeresMinor: 'teres_minor', Subscapularis_S: 'subscapularis', Subscapularis_M: 'subscapularis',
    Subscapularis_I: 'subscapularis' };
  function colourScale(header) {
    const ranges = state.set.ranges;
    if (!state.fixedScale || !ranges) return [header.min, header.max];
    const mult = patientId && loaded.patient ? loaded.patient.settings.multipliers : null;
    const m = (tendon) => (mult ? mult[tendon] : 1);
    const name = state.map;
    let lo;
    let hi;
    if (name === 'cuff') {
      // max over the tendons, each × its multiplier: the top is exact, the bottom a bound (max of the tendons' minima).
      const tendons = ['supraspinatus', 'infraspinatus', 'subscapularis', 'teres_minor'].filter((t) => ranges[t]);
      if (!tendons.length || !ranges.cuff) return [header.min, header.max];
      hi = Math.max(...tendons.map((t) => m(t) * ranges[t].max));
      lo = mult ? Math.max(...tendons.map((t) => m(t) * ranges[t].min)) : ranges.cuff.min;
    } else if (ranges[name]) {
      const k = m(TENDON_OF[name] || name);
      [lo, hi] = [k * ranges[name].min, k * ranges[name].max];
    } else {
      return [header.min, header.max];
    }
    return [Math.min(lo, header.min), Math.max(hi, header.max)];
  }

  let drawSeq = 0;
  async function drawSlice() {
    const seq = ++drawSeq;
    const query = { ar: state.ar, activation: state.activation ?? undefined };
    clearErrors(box);
    let slice;
    let zones = null;
    try {
      [slice, zones] = await Promise.all([
        getSlice(`${base()}/maps/${encodeURIComponent(state.map)}`, query, ctx.signal),
        state.zones ? get(`${base()}/maps/${encodeURIComponent(state.map)}/zones`, query, ctx.signal) : null,
      ]);
    } catch (err) {
      if (!isIgnorable(err)) showError(box, err, null);
      return;
    }
    if (seq !== drawSeq) return; // a newer selection is already on its way
    state.slice = slice;
    state.lay = layout(slice.header, CELL_PX);
    const [lo, hi] = colourScale(slice.header);
    paintHeatmap(canvas, state.lay, slice.values, lo, hi);
    if (zones) paintZones(canvas, state.lay, zones.zones);
    paintLegend(legend, 200, 12);
    legendLo.textContent = fmtValue(lo);
    legendHi.textContent = fmtValue(hi);
    canvas.dataset.ar = String(slice.header.ar_deg);
    canvas.dataset.map = state.map;
    canvas.dataset.drawn = String(seq);
    const n = zones ? zones.zones.length : 0;
    const rule = !zones ? '' : zones.thresholds.per_tendon
      ? 'where a tendon exceeds its own unsafe threshold (this patient\'s thresholds).'
      : `above ${zones.thresholds.unsafe} %; damped above ${zones.thresholds.damped} %.`;
    zonesInfo.textContent = zones ? `${n} unsafe zone${n === 1 ? '' : 's'} ${rule}` : 'Safety zones hidden.';
    clear(status, `${state.map} at AR ${fmtDeg(slice.header.ar_deg)}${slice.header.activation !== null && slice.header.activation !== undefined ? `, activation ${slice.header.activation}` : ', passive'}: ${fmtValue(slice.header.min)} … ${fmtValue(slice.header.max)}.`);
    figure.hidden = false;
  }

  canvas.addEventListener('mousemove', (ev) => {
    if (!state.slice) return;
    // offsetX/Y are relative to the canvas's padding box (its border excluded); scale to canvas pixels.
    const x = (ev.offsetX * canvas.width) / canvas.clientWidth;
    const y = (ev.offsetY * canvas.height) / canvas.clientHeight;
    const n = state.lay.node(x, y);
    if (!n) return;
    const v = state.slice.values[n.i * state.lay.se.count + n.j];
    readout.dataset.pe = String(n.pe_deg);
    readout.dataset.se = String(n.se_deg);
    readout.dataset.ar = String(state.slice.header.ar_deg);
    readout.dataset.value = String(v);
    readout.textContent = `PE ${fmtDeg(n.pe_deg)}, SE ${fmtDeg(n.se_deg)}, AR ${fmtDeg(state.slice.header.ar_deg)}: ${fmtValue(v)}`;
  });

  paint();
}
