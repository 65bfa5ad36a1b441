// The login page: POST /auth/login, then on to where the user was going.
import { h } from '../dom.js';
import { post } from '../api.js';
import { errorBox, showError, clearErrors, busy } from '../forms.js';

export const title = 'Log in';

export function render(ctx) {
  const box = errorBox();
  const username = h('input', {
    id: 'login-username', name: 'username', type: 'text', autocomplete: 'username', required: true,
    autocapitalize: 'none', spellcheck: 'false', maxlength: 64, 'data-field': 'username',
  });
  const password = h('input', {
    id: 'login-password', name: 'password', type: 'password', autocomplete: 'current-password', required: true,
    maxlength: 1024, 'data-field': 'password',
  });
  const submit = h('button', { id: 'login-submit', type: 'submit', class: 'button primary' }, 'Log in');
  const form = h('form', { id: 'login-form', class: 'stack', 'aria-labelledby': 'login-title' },
    h('div', { class: 'field' }, h('label', { for: 'login-username' }, 'Username'), username),
    h('div', { class: 'field' }, h('label', { for: 'login-password' }, 'Password'), password),
    box,
    submit);

  if (ctx.flash?.type === 'error') box.append(h('p', {}, ctx.flash.text));
  const notice = ctx.flash?.type === 'ok' ? h('div', { id: 'notice', class: 'alert alert-ok', role: 'status' }, ctx.flash.text) : null;

  form.addEventListener('submit', async (ev) => {
    ev.preventDefault();
    clearErrors(box, form);
    notice?.remove();
    const restore = busy(submit, 'Logging in…');
    try {
      const res = await post('/auth/login', { username: username.value.trim(), password: password.value });
      password.value = '';
      ctx.loggedIn(res);
    } catch (err) {
      restore();
      password.value = '';
      if (err.code === 'invalid_credentials') {
        showError(box, err, null);
        password.focus();
      } else {
        showError(box, err, form);
      }
    }
  });

  ctx.main.append(h('section', { class: 'login-card card' },
    h('h1', { id: 'login-title', tabindex: '-1' }, 'Log in to cuffwatch'),
    h('p', { class: 'muted' }, 'Clinician dashboard for robot-assisted shoulder physiotherapy.'),
    notice,
    form));
  username.focus();
}
