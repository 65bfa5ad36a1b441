// A patient's live strain at one pose (GET /patients/:id/live-strain): the eight elements' strain computed on the
// server for a pose and an activation, as the patient sees it (multipliers, own thresholds), with each tendon's
// zone. It needs no map, so it works before and while the patient's maps are built — and says that they are pending.
import { h, clear, field } from '../dom.js';
import { get } from '../api.js';
import { showError, clearErrors, isIgnorable, busy } from '../forms.js';

const ELEMENTS = [
  ['Supraspinatus_A', 'supraspinatus'], ['Supraspinatus_P', 'supraspinatus'], ['Infraspinatus_S', 'infraspinatus'],
  ['Infraspinatus_I', 'infraspinatus'], ['TeresMinor', 'teres_minor'], ['Subscapularis_S', 'subscapularis'],
  ['Subscapularis_M', 'subscapularis'], ['Subscapularis_I', 'subscapularis'],
];
const TENDONS = ['supraspinatus', 'infraspinatus', 'subscapularis', 'teres_minor'];
const fmt = (v) => (Number.isFinite(v) ? `${v.toFixed(3)} %` : '—');

function numberInput(id, field, value, min, max, step) {
  // data-field: the query parameter the API names when it refuses the value (forms.js marks the input).
  return h('input', { id, type: 'number', inputmode: 'decimal', min: String(min), max: String(max), step: String(step), value: String(value),
    required: true, dataset: { field } });
}

/** The panel for patient `patientId`; requests are cancelled with `signal`. */
export function liveStrainPanel(patientId, signal) {
  const box = h('div', { id: 'live-error', class: 'alert alert-error', role: 'alert' });   // the page has its own #error
  const pe = numberInput('live-pe', 'pe', 40, -180, 180, 'any');
  const se = numberInput('live-se', 'se', 88, -180, 180, 'any');
  const ar = numberInput('live-ar', 'ar', -2, -180, 180, 'any');
  const act = numberInput('live-activation', 'activation', 0, 0, 1, 'any');
  const submit = h('button', { id: 'live-compute', class: 'button', type: 'submit' }, 'Compute');
  const mapsStatus = h('p', { id: 'live-maps-status', class: 'muted small', role: 'status' });
  const result = h('div', { id: 'live-result', class: 'table-wrap', hidden: true });

  async function compute(ev) {
    ev.preventDefault();
    clearErrors(box, form);
    const done = busy(submit, 'Computing…');
    try {
      const r = await get(`/patients/${patientId}/live-strain`, { pe: pe.value, se: se.value, ar: ar.value, activation: act.value }, signal);
      paint(r);
    } catch (err) {
      if (!isIgnorable(err)) showError(box, err, form);
    } finally {
      done();
    }
  }

  function paint(r) {
    const rows = TENDONS.map((t) => {
      const els = ELEMENTS.filter(([, tt]) => tt === t).map(([e]) => `${e} ${fmt(r.strain.elements[e])}`).join(', ');
      return h('tr', { dataset: { tendon: t, zone: r.zones[t], value: r.strain.tendons[t] } },
        h('th', { scope: 'row' }, t), h('td', {}, fmt(r.strain.tendons[t])), h('td', {}, r.zones[t]), h('td', { class: 'small' }, els));
    });
    rows.push(h('tr', { dataset: { tendon: 'cuff', zone: r.zones.cuff, value: r.strain.cuff } },
      h('th', { scope: 'row' }, 'cuff'), h('td', {}, fmt(r.strain.cuff)), h('td', {}, r.zones.cuff), h('td', { class: 'small' }, 'the largest element')));
    clear(result, h('table', { id: 'live-table', class: 'data-table', dataset: { pe: r.pose.pe_deg, se: r.pose.se_deg, ar: r.pose.ar_deg } },
      h('caption', {}, `Live strain at PE ${r.pose.pe_deg}°, SE ${r.pose.se_deg}°, AR ${r.pose.ar_deg}°` +
        (r.pose.within_map_grid ? '' : ' (outside the maps\' grid)')),
      h('thead', {}, h('tr', {}, h('th', { scope: 'col' }, 'Tendon'), h('th', { scope: 'col' }, 'Strain'), h('th', { scope: 'col' }, 'Zone'),
        h('th', { scope: 'col' }, 'Elements'))),
      h('tbody', {}, rows)));
    result.hidden = false;
    mapsStatus.dataset.pending = String(r.maps.pending);
    const where = r.maps.status === 'not_built' ? 'not built yet'
      : r.maps.status === 'building' ? `building, ${Math.floor(r.maps.percent)} %` : r.maps.status;
    clear(mapsStatus, r.maps.pending ? `Maps pending (${where}): live strain needs no maps.` : 'Computed live; the patient\'s maps are ready too.');
  }

  const form = h('form', { id: 'live-form', class: 'toolbar map-controls', novalidate: true, on: { submit: compute } },
    field('PE (°)', pe), field('SE (°)', se), field('AR (°)', ar), field('Activation (0–1)', act, { hint: '0: each muscle at its minimum' }), submit);
  return h('section', { id: 'live-strain', class: 'live-strain', 'aria-labelledby': 'live-strain-title' },
    h('h2', { id: 'live-strain-title' }, 'Live strain at a pose'),
    h('p', { class: 'muted small' }, 'Computed on the spot from the patient\'s model: no map needed.'),
    box, form, mapsStatus, result);
}
