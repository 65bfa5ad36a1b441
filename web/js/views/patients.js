// The patient list: search (GET /patients?q=), "Show archived", and "Load more" through next_cursor.
// The search term and the archived toggle live in the URL (#/patients?q=..&archived=all) so Back restores them.
import { h, clear } from '../dom.js';
import { list } from '../api.js';
import { errorBox, noticeBox, showError, isIgnorable } from '../forms.js';
import { hasRole } from '../session.js';
import { SEX, SIDE, TENDON, CONDITION, label } from '../vocab.js';
import { date } from '../format.js';

export const title = 'Patients';
const PAGE_SIZE = 50;
const SEARCH_DELAY_MS = 250;

export function render(ctx) {
  const box = errorBox();
  const search = h('input', {
    id: 'patient-search', type: 'search', name: 'q', placeholder: 'Pseudonym or name', autocomplete: 'off',
    spellcheck: 'false', maxlength: 200, value: ctx.query.get('q') || '',
  });
  const showArchived = h('input', { id: 'show-archived', type: 'checkbox', checked: ctx.query.get('archived') === 'all' });
  const tbody = h('tbody');
  const table = h('table', { id: 'patient-list', class: 'data-table', 'data-state': 'loading', 'aria-busy': 'true' },
    h('caption', { class: 'visually-hidden' }, 'Patients'),
    h('thead', {}, h('tr', {},
      ['Pseudonym', 'Name', 'Date of birth', 'Sex', 'Affected side', 'Diagnosis'].map((t) => h('th', { scope: 'col' }, t)))),
    tbody);
  const status = h('p', { id: 'patient-list-status', class: 'muted', role: 'status' });
  const loadMore = h('button', { id: 'load-more', type: 'button', class: 'button', hidden: true }, 'Load more');
  const canCreate = hasRole('admin', 'clinician');

  ctx.main.append(h('section', { class: 'page' },
    h('div', { class: 'page-head' },
      h('h1', { tabindex: '-1' }, 'Patients'),
      canCreate ? h('a', { id: 'new-patient', class: 'button primary', href: '#/patients/new' }, 'New patient') : null),
    ctx.flash ? noticeBox(ctx.flash.text) : null,
    h('form', { class: 'toolbar', role: 'search', id: 'patient-search-form', on: { submit: (ev) => { ev.preventDefault(); reload(); } } },
      h('div', { class: 'field field-inline grow' }, h('label', { for: 'patient-search' }, 'Search patients'), search),
      h('div', { class: 'check' }, showArchived, h('label', { for: 'show-archived' }, 'Show archived'))),
    box,
    h('div', { class: 'table-wrap' }, table),
    h('div', { class: 'list-foot' }, status, loadMore)));

  let cursor = null;
  let shown = 0;
  let seq = 0;           // only the newest request may render (typing fast sends several)
  let inflight = null;   // its AbortController
  let timer = null;

  const currentQuery = () => ({ q: search.value.trim(), archived: showArchived.checked ? 'all' : 'false' });

  function remember({ q, archived }) {
    const params = new URLSearchParams();
    if (q) params.set('q', q);
    if (archived === 'all') params.set('archived', 'all');
    const s = params.toString();
    history.replaceState(history.state, '', `#/patients${s ? `?${s}` : ''}`);
  }

  function row(p) {
    const href = `#/patients/${encodeURIComponent(p.id)}`;
    const diag = p.diagnosis || {};
    const tr = h('tr', { class: 'clickable', dataset: { patientId: p.id } },
      h('td', {}, h('a', { href, class: 'pseudonym' }, p.pseudonym),
        p.archived ? h('span', { class: 'badge badge-muted' }, 'archived') : null),
      h('td', { class: 'patient-name' }, p.name),
      h('td', {}, date(p.date_of_birth)),
      h('td', {}, label(SEX, p.sex)),
      h('td', {}, label(SIDE, p.affected_side)),
      h('td', {}, diag.tendon && diag.tendon !== 'none'
        ? `${label(TENDON, diag.tendon)} — ${label(CONDITION, diag.condition)}`
        : label(CONDITION, diag.condition)));
    // The whole row opens the patient; the link inside stays the keyboard/screen-reader way in.
    tr.addEventListener('click', (ev) => {
      if (ev.target.closest('a, button, input')) return;
      if (window.getSelection()?.toString()) return; // selecting text is not a click
      ctx.navigate(href);
    });
    return tr;
  }

  async function load(append) {
    const mySeq = ++seq;
    inflight?.abort();
    inflight = new AbortController();
    const query = currentQuery();
    table.dataset.state = 'loading';
    table.setAttribute('aria-busy', 'true');
    loadMore.disabled = true;
    try {
      const page = await list('/patients', { ...query, sort: 'pseudonym', limit: PAGE_SIZE, cursor: append ? cursor : undefined }, inflight.signal);
      if (mySeq !== seq) return;
      clear(box);
      if (!append) { clear(tbody); shown = 0; }
      for (const p of page.items || []) tbody.append(row(p));
      shown += (page.items || []).length;
      cursor = page.next_cursor || null;
      if (shown === 0) {
        tbody.append(h('tr', { class: 'empty' }, h('td', { colspan: 6 },
          query.q ? `No patients match “${query.q}”.` : 'No patients yet.')));
      }
      status.textContent = `${shown} patient${shown === 1 ? '' : 's'} shown${cursor ? ' (more available)' : ''}`;
      loadMore.hidden = !cursor;
      table.dataset.query = query.q;
      table.dataset.state = 'ready';
    } catch (err) {
      if (mySeq !== seq || isIgnorable(err)) return;
      showError(box, err, null);
      table.dataset.state = 'error';
    } finally {
      if (mySeq === seq) {
        table.removeAttribute('aria-busy');
        loadMore.disabled = false;
      }
    }
  }

  function reload() {
    clearTimeout(timer);
    remember(currentQuery());
    cursor = null;
    load(false);
  }

  search.addEventListener('input', () => {
    clearTimeout(timer);
    timer = setTimeout(reload, SEARCH_DELAY_MS);
  });
  showArchived.addEventListener('change', reload);
  loadMore.addEventListener('click', () => load(true));
  ctx.signal.addEventListener('abort', () => { clearTimeout(timer); inflight?.abort(); }, { once: true });

  load(false);
}
