// Plan a session (#/sessions/new?patient=:id → POST /sessions) or edit one (#/sessions/:id/edit → PATCH with version).
import { h, clear, field, select } from '../dom.js';
import { get, post, patch } from '../api.js';
import { errorBox, showError, clearErrors, isIgnorable, busy } from '../forms.js';
import { currentUser } from '../session.js';
import { SESSION_STATUS, label } from '../vocab.js';
import { localInputToIso, isoToLocalInput } from '../format.js';

export const title = 'Session';

/** Active teleoperator accounts for the picker. */
async function teleoperators(signal) {
  try {
    const res = await get('/teleoperators', {}, signal);
    return res.items || [];
  } catch (err) {
    if (isIgnorable(err)) throw err;
    return [];
  }
}

export async function render(ctx) {
  const editing = ctx.params.id !== undefined;
  const box = errorBox();
  const h1 = h('h1', { tabindex: '-1' }, editing ? 'Edit session' : 'New session');
  const crumbs = h('p', { class: 'crumbs' }, h('a', { href: '#/patients' }, '← All patients'));
  const body = h('div', {}, h('p', { class: 'muted' }, 'Loading…'));
  ctx.main.append(h('section', { class: 'page narrow' }, crumbs, h('div', { class: 'page-head' }, h1), box, body));
  ctx.setTitle(editing ? 'Edit session' : 'New session');

  const patientParam = ctx.query.get('patient');
  if (!editing && !/^[1-9]\d*$/.test(patientParam || '')) {
    clear(body);
    showError(box, new Error('No patient chosen: open a patient and use “New session”.'), null);
    return;
  }

  let session = null;
  let patient;
  let clinicians;
  let teleops;
  try {
    session = editing ? await get(`/sessions/${ctx.params.id}`, undefined, ctx.signal) : null;
    const patientId = editing ? session.patient_id : patientParam;
    [patient, clinicians, teleops] = await Promise.all([
      get(`/patients/${patientId}`, undefined, ctx.signal),
      get('/clinicians', undefined, ctx.signal).then((r) => r.items || [], (err) => { if (isIgnorable(err)) throw err; return []; }),
      teleoperators(ctx.signal),
    ]);
  } catch (err) {
    if (isIgnorable(err)) return;
    clear(body);
    showError(box, err, null);
    return;
  }

  const back = `#/patients/${patient.id}`;
  clear(crumbs, h('a', { href: back }, `← Patient ${patient.pseudonym}`));
  clear(h1, editing ? 'Edit session' : 'New session', ' for ', h('span', { class: 'pseudonym' }, patient.pseudonym));
  ctx.setTitle(`${editing ? 'Edit session' : 'New session'} for ${patient.pseudonym}`);

  const me = currentUser();
  const s = session || {};
  const protocol = h('input', { id: 'sf-protocol', name: 'protocol', type: 'text', required: true, maxlength: 100,
    autocomplete: 'off', 'data-field': 'protocol', value: s.protocol || '' });
  const scheduled = h('input', { id: 'sf-scheduled', name: 'scheduled_at', type: 'datetime-local',
    'data-field': 'scheduled_at', value: isoToLocalInput(s.scheduled_at) });

  const clinicianOptions = clinicians.map((c) => [String(c.id), c.display_name || c.username]);
  const currentClinician = s.clinician_id ?? (me?.role === 'clinician' ? me.id : (patient.clinician_ids || [])[0]);
  if (currentClinician && !clinicianOptions.some(([v]) => v === String(currentClinician))) {
    clinicianOptions.push([String(currentClinician), `User #${currentClinician}`]);
  }
  const clinician = select({ id: 'sf-clinician', name: 'clinician_id', 'data-field': 'clinician_id' },
    [['', me?.role === 'clinician' ? 'Me (default)' : 'Server default'], ...clinicianOptions], currentClinician ?? '');

  const teleOptions = teleops.map((u) => [String(u.id), u.display_name || u.username]);
  if (s.teleoperator_id && !teleOptions.some(([v]) => v === String(s.teleoperator_id))) {
    teleOptions.push([String(s.teleoperator_id), `User #${s.teleoperator_id}`]);
  }
  const teleoperator = select({ id: 'sf-teleoperator', name: 'teleoperator_id', 'data-field': 'teleoperator_id' },
    [['', 'None'], ...teleOptions], s.teleoperator_id ?? '');
  const notes = h('textarea', { id: 'sf-notes', name: 'notes', rows: 4, maxlength: 10000, 'data-field': 'notes', value: s.notes || '' });
  const submit = h('button', { id: 'sf-submit', type: 'submit', class: 'button primary' }, editing ? 'Save changes' : 'Create session');

  const form = h('form', { id: 'session-form', class: 'stack card' },
    editing ? h('p', {}, 'Status: ', h('span', { class: ['status', `status-${s.status}`] }, label(SESSION_STATUS, s.status))) : null,
    field('Exercise protocol', protocol, { required: true }),
    field('Scheduled for', scheduled, { hint: 'Your local time; leave empty if not scheduled yet.' }),
    h('div', { class: 'grid-2' },
      field('Responsible clinician', clinician),
      field('Teleoperator', teleoperator, { hint: 'Optional: who runs the robot in this session.' })),
    field('Notes', notes),
    h('div', { class: 'form-actions' }, submit, h('a', { class: 'button', href: back }, 'Cancel')));
  clear(body, form);

  form.addEventListener('submit', async (ev) => {
    ev.preventDefault();
    clearErrors(box, form);
    let scheduledAt;
    try { scheduledAt = localInputToIso(scheduled.value); } catch {
      showError(box, Object.assign(new Error('The scheduled date and time is not valid.'), { field: 'scheduled_at' }), form);
      return;
    }
    const v = {
      protocol: protocol.value.trim(),
      scheduled_at: scheduledAt,
      clinician_id: clinician.value ? Number(clinician.value) : null,
      teleoperator_id: teleoperator.value ? Number(teleoperator.value) : null,
      notes: notes.value,
    };
    const restore = busy(submit, 'Saving…');
    try {
      if (editing) {
        const diff = {};
        if (v.protocol !== s.protocol) diff.protocol = v.protocol;
        if (v.notes !== (s.notes ?? '')) diff.notes = v.notes;
        if ((v.scheduled_at ?? null) !== (s.scheduled_at ?? null) && isoToLocalInput(v.scheduled_at) !== isoToLocalInput(s.scheduled_at)) {
          diff.scheduled_at = v.scheduled_at;
        }
        if (v.teleoperator_id !== (s.teleoperator_id ?? null)) diff.teleoperator_id = v.teleoperator_id;
        if (v.clinician_id !== null && v.clinician_id !== s.clinician_id) diff.clinician_id = v.clinician_id;
        if (!Object.keys(diff).length) { ctx.navigate(back, { flash: { type: 'ok', text: 'No changes to save.' } }); return; }
        await patch(`/sessions/${s.id}`, { ...diff, version: s.version }, ctx.signal);
      } else {
        const bodyOut = { patient_id: patient.id, protocol: v.protocol };
        if (v.scheduled_at) bodyOut.scheduled_at = v.scheduled_at;
        if (v.clinician_id !== null) bodyOut.clinician_id = v.clinician_id;
        if (v.teleoperator_id !== null) bodyOut.teleoperator_id = v.teleoperator_id;
        if (v.notes) bodyOut.notes = v.notes;
        await post('/sessions', bodyOut, ctx.signal);
      }
      ctx.navigate(back, { flash: { type: 'ok', text: editing ? 'Session saved.' : 'Session planned.' } });
    } catch (err) {
      restore();
      if (!isIgnorable(err)) showError(box, err, form);
    }
  });
  protocol.focus();
}
