// One patient: their record, archive/unarchive, and their therapy sessions with Start / Finish / Abort.
import { h, clear, dlItem } from '../dom.js';
import { get, post, list } from '../api.js';
import { errorBox, noticeBox, showError, clearErrors, isIgnorable, busy } from '../forms.js';
import { hasRole } from '../session.js';
import { SEX, SIDE, TENDON, CONDITION, SESSION_STATUS, label } from '../vocab.js';
import { date, dateTime, age } from '../format.js';

export const title = 'Patient';
const SESSION_PAGE = 50;

/** GET /clinicians as a Map id → display name (empty when not available to this user). */
export async function clinicianNames(signal) {
  try {
    const res = await get('/clinicians', undefined, signal);
    return new Map((res.items || []).map((c) => [c.id, c.display_name || c.username]));
  } catch (err) {
    if (isIgnorable(err)) throw err;
    return new Map();
  }
}

export async function render(ctx) {
  const id = ctx.params.id;
  const box = errorBox();
  const head = h('div', { class: 'page-head' }, h('h1', { tabindex: '-1' }, 'Patient'));
  const body = h('div', { class: 'page-body' }, h('p', { class: 'muted' }, 'Loading…'));
  ctx.main.append(h('section', { class: 'page' },
    h('p', { class: 'crumbs' }, h('a', { href: '#/patients' }, '← All patients')),
    head, ctx.flash ? noticeBox(ctx.flash.text) : null, box, body));

  let patient;
  let names;
  try {
    [patient, names] = await Promise.all([get(`/patients/${id}`, undefined, ctx.signal), clinicianNames(ctx.signal)]);
  } catch (err) {
    if (isIgnorable(err)) return;
    clear(body);
    showError(box, err, null);
    return;
  }
  ctx.setTitle(`Patient ${patient.pseudonym}`);

  const canEdit = hasRole('admin', 'clinician');
  const archiveBtn = h('button', { id: 'archive-patient', type: 'button', class: 'button' });
  const headActions = h('div', { class: 'actions' });
  const details = h('dl', { class: 'details', id: 'patient-details' });
  const h1 = head.querySelector('h1');

  function paint() {
    clear(h1, 'Patient ', h('span', { class: 'pseudonym' }, patient.pseudonym),
      patient.archived ? h('span', { class: 'badge badge-muted' }, 'archived') : null);
    archiveBtn.textContent = patient.archived ? 'Unarchive' : 'Archive';
    clear(headActions, h('a', { id: 'patient-maps', class: 'button', href: `#/patients/${patient.id}/maps` }, 'Strain maps'), canEdit ? [
      h('a', { id: 'edit-patient', class: 'button', href: `#/patients/${patient.id}/edit` }, 'Edit'),
      archiveBtn,
      patient.archived ? null : h('a', { id: 'new-session', class: 'button primary', href: `#/sessions/new?patient=${patient.id}` }, 'New session'),
    ] : []);
    const diag = patient.diagnosis || {};
    const years = age(patient.date_of_birth);
    const clinicians = (patient.clinician_ids || []).map((cid) => names.get(cid) || `User #${cid}`);
    clear(details,
      dlItem('Pseudonym', patient.pseudonym),
      dlItem('Name', h('span', { id: 'patient-name' }, patient.name)),
      dlItem('Date of birth', date(patient.date_of_birth), years !== null ? h('span', { class: 'muted' }, ` (${years} years)`) : null),
      dlItem('Sex', label(SEX, patient.sex)),
      dlItem('Affected side', label(SIDE, patient.affected_side)),
      dlItem('Tendon', label(TENDON, diag.tendon)),
      dlItem('Condition', label(CONDITION, diag.condition)),
      dlItem('Surgery date', date(diag.surgery_date)),
      dlItem('Assigned clinicians', clinicians.length ? clinicians.join(', ') : '—'),
      dlItem('Notes', patient.notes ? h('span', { class: 'prewrap' }, patient.notes) : '—'),
      dlItem('Created', dateTime(patient.created_at)),
      dlItem('Last updated', dateTime(patient.updated_at)));
  }

  archiveBtn.addEventListener('click', async () => {
    clearErrors(box);
    const restore = busy(archiveBtn);
    try {
      patient = await post(`/patients/${patient.id}/${patient.archived ? 'unarchive' : 'archive'}`, undefined, ctx.signal);
      restore();
      paint();
      document.getElementById('archive-patient')?.focus();
    } catch (err) {
      restore();
      if (!isIgnorable(err)) showError(box, err, null);
    }
  });

  // ---- sessions ----
  const tbody = h('tbody');
  const sessionTable = h('table', { id: 'session-list', class: 'data-table', 'data-state': 'loading' },
    h('caption', { class: 'visually-hidden' }, 'Therapy sessions'),
    h('thead', {}, h('tr', {},
      ['Status', 'Protocol', 'Scheduled', 'Started', 'Finished', 'Clinician', 'Actions'].map((t) => h('th', { scope: 'col' }, t)))),
    tbody);
  const loadMore = h('button', { id: 'load-more-sessions', type: 'button', class: 'button', hidden: true }, 'Load more sessions');
  let cursor = null;

  function sessionRow(s) {
    const tr = h('tr', { dataset: { sessionId: s.id, status: s.status } });
    const fill = () => {
      const actions = h('div', { class: 'row-actions' });
      const act = (action, text, cls) => h('button', {
        type: 'button', class: ['button', 'small', cls], dataset: { action },
        'aria-label': `${text} session ${s.protocol}`, on: { click: (ev) => transition(action, ev.currentTarget) },
      }, text);
      if (s.status === 'planned') actions.append(act('start', 'Start', 'primary'));
      if (s.status === 'started') actions.append(act('finish', 'Finish', 'primary'));
      if (s.status === 'planned' || s.status === 'started') actions.append(act('abort', 'Abort', 'danger'));
      if (canEdit && !s.archived) actions.append(h('a', { class: 'button small', href: `#/sessions/${s.id}/edit`, 'aria-label': `Edit session ${s.protocol}` }, 'Edit'));
      tr.dataset.status = s.status;
      clear(tr,
        h('td', {}, h('span', { class: ['status', `status-${s.status}`] }, label(SESSION_STATUS, s.status)),
          s.archived ? h('span', { class: 'badge badge-muted' }, 'archived') : null),
        h('td', {}, s.protocol, s.notes ? h('div', { class: 'muted small prewrap' }, s.notes) : null),
        h('td', {}, dateTime(s.scheduled_at)),
        h('td', {}, dateTime(s.started_at)),
        h('td', {}, dateTime(s.finished_at)),
        h('td', {}, s.clinician_id ? (names.get(s.clinician_id) || `User #${s.clinician_id}`) : '—'),
        h('td', {}, actions));
    };
    // Abort is final, so it asks once more in place (no modal dialog) before it is sent.
    async function transition(action, button) {
      clearErrors(box);
      if (action === 'abort' && button.dataset.confirm !== 'yes') {
        button.dataset.confirm = 'yes';
        button.textContent = 'Confirm abort';
        button.setAttribute('aria-label', `Confirm: abort session ${s.protocol}`);
        setTimeout(() => { if (button.isConnected && button.dataset.confirm === 'yes') fill(); }, 5000);
        return;
      }
      for (const b of tr.querySelectorAll('button')) b.disabled = true;
      try {
        s = await post(`/sessions/${s.id}/${action}`, undefined, ctx.signal);
        fill();
        tr.querySelector('button, a')?.focus();
      } catch (err) {
        if (isIgnorable(err)) return;
        fill();
        showError(box, err, null);
      }
    }
    fill();
    return tr;
  }

  async function loadSessions(append) {
    sessionTable.dataset.state = 'loading';
    loadMore.disabled = true;
    try {
      const page = await list(`/patients/${patient.id}/sessions`, { limit: SESSION_PAGE, cursor: append ? cursor : undefined }, ctx.signal);
      if (!append) clear(tbody);
      for (const s of page.items || []) tbody.append(sessionRow(s));
      if (!tbody.children.length) tbody.append(h('tr', { class: 'empty' }, h('td', { colspan: 7 }, 'No sessions yet.')));
      cursor = page.next_cursor || null;
      loadMore.hidden = !cursor;
      sessionTable.dataset.state = 'ready';
    } catch (err) {
      if (isIgnorable(err)) return;
      sessionTable.dataset.state = 'error';
      showError(box, err, null);
    } finally {
      loadMore.disabled = false;
    }
  }
  loadMore.addEventListener('click', () => loadSessions(true));

  head.append(headActions);
  paint();
  clear(body,
    h('div', { class: 'card' }, details),
    h('div', { class: 'section-head' }, h('h2', {}, 'Therapy sessions')),
    h('div', { class: 'table-wrap' }, sessionTable),
    h('div', { class: 'list-foot' }, loadMore));
  loadSessions(false);
}
