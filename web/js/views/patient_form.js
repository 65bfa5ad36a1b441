// Create (#/patients/new → POST /patients) and edit (#/patients/:id/edit → PATCH /patients/:id with its version).
import { h, clear, field, select } from '../dom.js';
import { get, post, patch } from '../api.js';
import { errorBox, showError, clearErrors, isIgnorable, busy } from '../forms.js';
import { currentUser } from '../session.js';
import { SEX, SIDE, TENDON, CONDITION } from '../vocab.js';
import { today } from '../format.js';

export const title = 'Patient';

export async function render(ctx) {
  const editing = ctx.params.id !== undefined;
  const box = errorBox();
  const h1 = h('h1', { tabindex: '-1' }, editing ? 'Edit patient' : 'New patient');
  const body = h('div', {}, h('p', { class: 'muted' }, 'Loading…'));
  const back = editing ? `#/patients/${ctx.params.id}` : '#/patients';
  ctx.main.append(h('section', { class: 'page narrow' },
    h('p', { class: 'crumbs' }, h('a', { href: back }, editing ? '← Back to patient' : '← All patients')),
    h('div', { class: 'page-head' }, h1), box, body));
  ctx.setTitle(editing ? 'Edit patient' : 'New patient');

  let patient = null;
  let clinicians = [];
  try {
    const [p, c] = await Promise.all([
      editing ? get(`/patients/${ctx.params.id}`, undefined, ctx.signal) : null,
      get('/clinicians', undefined, ctx.signal).catch((err) => { if (isIgnorable(err)) throw err; return { items: [], failed: err }; }),
    ]);
    patient = p;
    clinicians = c.items || [];
    if (c.failed) showError(box, new Error(`The list of clinicians could not be loaded: ${c.failed.message}`), null);
  } catch (err) {
    if (isIgnorable(err)) return;
    clear(body);
    showError(box, err, null);
    return;
  }
  if (editing) {
    clear(h1, 'Edit patient ', h('span', { class: 'pseudonym' }, patient.pseudonym));
    ctx.setTitle(`Edit patient ${patient.pseudonym}`);
  }

  const me = currentUser();
  const p = patient || { diagnosis: {} };
  const diag = p.diagnosis || {};
  const blank = [['', 'Select…']];

  const pseudonym = h('input', { id: 'pf-pseudonym', name: 'pseudonym', type: 'text', required: true, maxlength: 32,
    pattern: '[A-Za-z0-9_\\-]+', autocomplete: 'off', spellcheck: 'false', 'data-field': 'pseudonym', value: p.pseudonym || '' });
  const name = h('input', { id: 'pf-name', name: 'name', type: 'text', required: true, maxlength: 200,
    autocomplete: 'off', 'data-field': 'name', value: p.name || '' });
  const dob = h('input', { id: 'pf-dob', name: 'date_of_birth', type: 'date', required: true, min: '1900-01-02', max: today(),
    'data-field': 'date_of_birth', value: p.date_of_birth || '' });
  const sex = select({ id: 'pf-sex', name: 'sex', required: true, 'data-field': 'sex' }, [...blank, ...SEX], p.sex || '');
  const side = select({ id: 'pf-side', name: 'affected_side', required: true, 'data-field': 'affected_side' }, [...blank, ...SIDE], p.affected_side || '');
  const tendon = select({ id: 'pf-tendon', name: 'tendon', 'data-field': 'diagnosis.tendon' }, TENDON, diag.tendon || 'none');
  const condition = select({ id: 'pf-condition', name: 'condition', 'data-field': 'diagnosis.condition' }, CONDITION, diag.condition || 'intact');
  const surgery = h('input', { id: 'pf-surgery-date', name: 'surgery_date', type: 'date', min: '1900-01-02',
    'data-field': 'diagnosis.surgery_date', value: diag.surgery_date || '' });
  const notes = h('textarea', { id: 'pf-notes', name: 'notes', rows: 5, maxlength: 10000, 'data-field': 'notes', value: p.notes || '' });

  // A clinician who creates a patient is always assigned by the server; show that rather than offer to untick it.
  const assigned = new Set(p.clinician_ids || (me?.role === 'clinician' ? [me.id] : []));
  const boxes = clinicians.map((c) => {
    const locked = !editing && me?.role === 'clinician' && c.id === me.id;
    const input = h('input', { type: 'checkbox', id: `pf-clinician-${c.id}`, name: 'clinician_ids', value: c.id,
      checked: assigned.has(c.id), disabled: locked, dataset: { clinicianId: c.id } });
    return h('div', { class: 'check' }, input,
      h('label', { for: input.id }, c.display_name || c.username, c.display_name ? h('span', { class: 'muted' }, ` (${c.username})`) : null,
        locked ? h('span', { class: 'muted' }, ' — you, always assigned') : null));
  });
  const clinicianSet = h('fieldset', { id: 'pf-clinicians', class: 'checks', 'data-field': 'clinician_ids', tabindex: '-1' },
    h('legend', {}, 'Assigned clinicians'),
    boxes.length ? boxes : h('p', { class: 'muted' }, 'No clinicians available.'));

  const submit = h('button', { id: 'pf-submit', type: 'submit', class: 'button primary' }, editing ? 'Save changes' : 'Create patient');
  const form = h('form', { id: 'patient-form', class: 'stack card' },
    h('div', { class: 'grid-2' },
      field('Pseudonym', pseudonym, { required: true, hint: '1–32 letters, digits, “_” or “-”; unique.' }),
      field('Name', name, { required: true }),
      field('Date of birth', dob, { required: true }),
      field('Sex', sex, { required: true }),
      field('Affected side', side, { required: true })),
    h('fieldset', { class: 'group' }, h('legend', {}, 'Diagnosis'),
      h('div', { class: 'grid-3' },
        field('Tendon', tendon),
        field('Condition', condition),
        field('Surgery date', surgery, { hint: 'Leave empty if not operated.' }))),
    field('Notes', notes),
    clinicianSet,
    h('div', { class: 'form-actions' }, submit, h('a', { class: 'button', href: back }, 'Cancel')));
  form.addEventListener('input', (ev) => {
    // Editing a highlighted input clears its highlight; the message stays until the next submit.
    const el = ev.target.matches('[aria-invalid="true"]') ? ev.target : ev.target.closest('fieldset[aria-invalid="true"]');
    if (el) { el.removeAttribute('aria-invalid'); el.closest('.field, fieldset')?.classList.remove('has-error'); }
  });
  clear(body, form);

  function values() {
    const ids = [...form.querySelectorAll('input[name="clinician_ids"]:checked')].map((i) => Number(i.value));
    return {
      pseudonym: pseudonym.value.trim(),
      name: name.value.trim(),
      date_of_birth: dob.value,
      sex: sex.value,
      affected_side: side.value,
      diagnosis: { tendon: tendon.value, condition: condition.value, surgery_date: surgery.value || null },
      notes: notes.value,
      clinician_ids: ids,
    };
  }

  // PATCH sends only what changed (so the audit log records real changes), plus the version it was based on.
  function changes(v) {
    const out = {};
    for (const k of ['pseudonym', 'name', 'date_of_birth', 'sex', 'affected_side', 'notes']) {
      if (v[k] !== (patient[k] ?? '')) out[k] = v[k];
    }
    const d = patient.diagnosis || {};
    if (v.diagnosis.tendon !== d.tendon || v.diagnosis.condition !== d.condition || v.diagnosis.surgery_date !== (d.surgery_date ?? null)) {
      out.diagnosis = v.diagnosis;
    }
    const before = [...(patient.clinician_ids || [])].sort((a, b) => a - b).join(',');
    if ([...v.clinician_ids].sort((a, b) => a - b).join(',') !== before) out.clinician_ids = v.clinician_ids;
    return out;
  }

  form.addEventListener('submit', async (ev) => {
    ev.preventDefault();
    clearErrors(box, form);
    const v = values();
    const restore = busy(submit, 'Saving…');
    try {
      let saved;
      if (editing) {
        const diff = changes(v);
        if (!Object.keys(diff).length) { ctx.navigate(back, { flash: { type: 'ok', text: 'No changes to save.' } }); return; }
        saved = await patch(`/patients/${patient.id}`, { ...diff, version: patient.version }, ctx.signal);
      } else {
        if (me?.role === 'clinician' && !v.clinician_ids.includes(me.id)) v.clinician_ids.push(me.id);
        saved = await post('/patients', v, ctx.signal);
      }
      ctx.navigate(`#/patients/${saved.id}`, {
        flash: { type: 'ok', text: editing ? `Patient ${saved.pseudonym} saved.` : `Patient ${saved.pseudonym} created.` },
      });
    } catch (err) {
      restore();
      if (isIgnorable(err)) return;
      if (err.code === 'conflict' && editing && (err.field === 'version' || /version/i.test(err.message))) {
        err.message += ' Someone may have changed this patient meanwhile: reload the page to see the current record.';
      }
      showError(box, err, form);
    }
  });
  pseudonym.focus();
}
