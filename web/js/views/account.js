// The user's own account: who they are (GET /auth/me) and changing their password (POST /auth/password).
import { h, clear, dlItem, field } from '../dom.js';
import { get, post } from '../api.js';
import { errorBox, noticeBox, showError, clearErrors, isIgnorable, busy } from '../forms.js';
import { currentUser } from '../session.js';
import { ROLE, label } from '../vocab.js';
import { dateTime } from '../format.js';

export const title = 'Account';
const MIN_PASSWORD = 10;

export async function render(ctx) {
  const box = errorBox();
  const notice = noticeBox();
  const details = h('dl', { class: 'details', id: 'account-details' });
  const paint = (u, tokenInfo) => clear(details,
    dlItem('Username', u.username),
    dlItem('Display name', u.display_name || '—'),
    dlItem('Role', label(ROLE, u.role)),
    tokenInfo?.expires_at ? dlItem('Signed in until', dateTime(tokenInfo.expires_at)) : null);
  paint(currentUser());

  const current = h('input', { id: 'pw-current', name: 'current_password', type: 'password', required: true,
    autocomplete: 'current-password', maxlength: 1024, 'data-field': 'current_password' });
  const next = h('input', { id: 'pw-new', name: 'new_password', type: 'password', required: true, minlength: MIN_PASSWORD,
    autocomplete: 'new-password', maxlength: 1024, 'data-field': 'new_password' });
  const confirm = h('input', { id: 'pw-confirm', name: 'confirm_password', type: 'password', required: true,
    autocomplete: 'new-password', maxlength: 1024, 'data-field': 'confirm_password' });
  const submit = h('button', { id: 'pw-submit', type: 'submit', class: 'button primary' }, 'Change password');
  const form = h('form', { id: 'password-form', class: 'stack' },
    // Lets password managers tie the new password to this account.
    h('input', { type: 'text', name: 'username', autocomplete: 'username', hidden: true, readOnly: true, value: currentUser()?.username || '' }),
    field('Current password', current, { required: true }),
    field('New password', next, { required: true, hint: `At least ${MIN_PASSWORD} characters.` }),
    field('Repeat new password', confirm, { required: true }),
    box, notice,
    h('div', { class: 'form-actions' }, submit));

  ctx.main.append(h('section', { class: 'page narrow' },
    h('div', { class: 'page-head' }, h('h1', { tabindex: '-1' }, 'Account')),
    h('div', { class: 'card' }, details),
    h('div', { class: 'card' }, h('h2', {}, 'Change password'), form)));

  form.addEventListener('submit', async (ev) => {
    ev.preventDefault();
    clearErrors(box, form);
    clear(notice);
    if (next.value !== confirm.value) {
      showError(box, Object.assign(new Error('The new passwords do not match.'), { field: 'confirm_password' }), form);
      return;
    }
    const restore = busy(submit, 'Changing…');
    try {
      await post('/auth/password', { current_password: current.value, new_password: next.value }, ctx.signal);
      form.reset();
      notice.textContent = 'Password changed. Your other sessions have been signed out.';
    } catch (err) {
      if (isIgnorable(err)) return;
      if (err.code === 'invalid_credentials' && !err.field) err.field = 'current_password';
      showError(box, err, form);
    } finally {
      restore();
    }
  });

  try {
    const me = await get('/auth/me', undefined, ctx.signal);
    paint(me, me.token);
  } catch (err) {
    if (!isIgnorable(err)) showError(box, err, null);
  }
}
