// Boots the dashboard: the header bar, the hash router (#/login, #/patients, ...), and what happens when the
// session ends (logout, expiry, or a 401 from the API).
import { onUnauthorized, post } from './api.js';
import { startSession, endSession, isLoggedIn, currentUser, onSessionChange } from './session.js';
import { ROLE, label } from './vocab.js';
import * as loginView from './views/login.js';
import * as patientsView from './views/patients.js';
import * as patientDetailView from './views/patient_detail.js';
import * as patientFormView from './views/patient_form.js';
import * as sessionFormView from './views/session_form.js';
import * as accountView from './views/account.js';
import * as strainMapsView from './views/strain_maps.js';
import * as notFoundView from './views/not_found.js';

const EXPIRED = 'Your session has expired, please log in again';

// Patterns are matched segment by segment; ":id" takes a positive integer.
const ROUTES = [
  { path: '/login', view: loginView, public: true },
  { path: '/patients', view: patientsView, nav: 'patients' },
  { path: '/patients/new', view: patientFormView, nav: 'patients' },
  { path: '/patients/:id', view: patientDetailView, nav: 'patients' },
  { path: '/patients/:id/edit', view: patientFormView, nav: 'patients' },
  { path: '/sessions/new', view: sessionFormView, nav: 'patients' },
  { path: '/sessions/:id/edit', view: sessionFormView, nav: 'patients' },
  { path: '/patients/:id/maps', view: strainMapsView, nav: 'patients' },
  { path: '/maps', view: strainMapsView, nav: 'maps' },
  { path: '/account', view: accountView, nav: 'account' },
];

const main = document.getElementById('main');
const nav = document.getElementById('main-nav');
const userBox = document.getElementById('user-box');
const currentUserEl = document.getElementById('current-user');
const logoutBtn = document.getElementById('logout');

let controller = null;   // aborts the current view's requests when the route changes
let flash = null;        // a one-shot message for the next page ("Patient created.", "Your session has expired…")
let afterLogin = null;   // where a logged-out visitor wanted to go
let pendingHash = null;  // a hash just assigned whose hashchange has not fired yet

/** "#/patients/7/edit?x=1" → { path: "/patients/7/edit", query: URLSearchParams } */
function parseHash() {
  const raw = location.hash.replace(/^#/, '') || '/';
  const q = raw.indexOf('?');
  const path = (q < 0 ? raw : raw.slice(0, q)).replace(/\/+$/, '') || '/';
  return { path, query: new URLSearchParams(q < 0 ? '' : raw.slice(q + 1)), hash: `#${raw}` };
}

function match(path) {
  const parts = path.split('/').filter(Boolean);
  for (const route of ROUTES) {
    const pattern = route.path.split('/').filter(Boolean);
    if (pattern.length !== parts.length) continue;
    const params = {};
    const ok = pattern.every((seg, i) => {
      if (seg === ':id') {
        if (!/^[1-9]\d{0,15}$/.test(parts[i])) return false;
        params.id = parts[i];
        return true;
      }
      return seg === parts[i];
    });
    if (ok) return { route, params };
  }
  return null;
}

/** Go to a hash route; opts.flash is shown once by the next view. */
function navigate(hash, opts = {}) {
  if (opts.flash) flash = opts.flash;
  if (location.hash === hash) {
    if (pendingHash !== hash) render(); // else the pending hashchange renders it (with this flash)
  } else {
    pendingHash = hash;
    location.hash = hash; // → hashchange → render()
  }
}

function setTitle(text) { document.title = text ? `${text} · cuffwatch` : 'cuffwatch'; }

function render() {
  const { path, query, hash } = parseHash();
  if (path === '/') { navigate(isLoggedIn() ? '#/patients' : '#/login'); return; }
  const found = match(path);
  if (found && !found.route.public && !isLoggedIn()) {
    afterLogin = hash;
    navigate('#/login');
    return;
  }
  if (found && found.route.view === loginView && isLoggedIn()) { navigate('#/patients'); return; }

  controller?.abort();
  controller = new AbortController();
  const view = found ? found.route.view : notFoundView;
  const ctx = {
    main, query, navigate, setTitle,
    params: found ? found.params : {},
    signal: controller.signal,
    flash,
    loggedIn,
  };
  flash = null;
  main.replaceChildren();
  setTitle(view.title);
  for (const a of nav.querySelectorAll('a[data-nav]')) {
    if (found && a.dataset.nav === found.route.nav) a.setAttribute('aria-current', 'page');
    else a.removeAttribute('aria-current');
  }
  let result;
  try {
    result = view.render(ctx);
  } catch (err) {
    showCrash(err);
    return;
  }
  // Move focus to the new page's heading (unless the view focused a field), so keyboard and
  // screen-reader users start at the top of what changed.
  if (!main.contains(document.activeElement)) main.querySelector('h1')?.focus({ preventScroll: true });
  window.scrollTo(0, 0);
  Promise.resolve(result).catch((err) => { if (err?.name !== 'AbortError' && !err?.handled) showCrash(err); });
}

function showCrash(err) {
  console.warn('cuffwatch view failed', err); // a warning, not an error: the page says what happened
  const box = document.getElementById('error') || main.appendChild(Object.assign(document.createElement('div'), { id: 'error', className: 'alert alert-error' }));
  box.setAttribute('role', 'alert');
  const p = document.createElement('p');
  p.textContent = `Something went wrong on this page: ${err?.message || err}`;
  box.replaceChildren(p);
}

function loggedIn(res) {
  startSession(res, () => sessionOver());
  const target = afterLogin && afterLogin !== '#/login' ? afterLogin : '#/patients';
  afterLogin = null;
  navigate(target);
}

/** The session ended without the user asking: back to login, with the reason, remembering where they were. */
function sessionOver() {
  if (!isLoggedIn()) return;
  const { hash } = parseHash();
  endSession();
  afterLogin = hash;
  navigate('#/login', { flash: { type: 'error', text: EXPIRED } });
}

function paintHeader(user) {
  const on = Boolean(user);
  nav.hidden = !on;
  userBox.hidden = !on;
  currentUserEl.replaceChildren();
  if (!on) return;
  const name = document.createElement('span');
  name.className = 'user-name';
  name.textContent = user.display_name || user.username;
  const role = document.createElement('span');
  role.className = 'badge badge-role';
  role.textContent = label(ROLE, user.role);
  currentUserEl.append(name, ' ', role);
}

logoutBtn.addEventListener('click', async () => {
  logoutBtn.disabled = true;
  try {
    await post('/auth/logout');
  } catch {
    // Logging out locally still happens; the token expires on its own if the server did not hear us.
  } finally {
    logoutBtn.disabled = false;
  }
  endSession();
  afterLogin = null;
  navigate('#/login', { flash: { type: 'ok', text: 'You have been logged out.' } });
});

document.getElementById('skip-link').addEventListener('click', (ev) => {
  ev.preventDefault(); // a plain "#main" would be taken for a route
  main.focus();
});

onUnauthorized(() => sessionOver());
onSessionChange(paintHeader);
paintHeader(currentUser());
window.addEventListener('hashchange', () => { pendingHash = null; render(); });
render();
