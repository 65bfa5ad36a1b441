// Showing outcomes next to forms: the #error alert (API errors, with the offending input highlighted),
// the #notice status line, and busy submit buttons.
import { h, clear } from './dom.js';

/** The page's error box: a live role="alert" region, empty (and hidden by CSS) until there is an error. */
export function errorBox() {
  return h('div', { id: 'error', class: 'alert alert-error', role: 'alert' });
}

/** The page's notice line for successes ("Patient saved."). */
export function noticeBox(text) {
  return h('div', { id: 'notice', class: 'alert alert-ok', role: 'status' }, text || null);
}

/** Whether an error should be ignored by a view: aborted by navigation, or already handled (expired session). */
export function isIgnorable(err) {
  return (err && err.name === 'AbortError') || (err && err.handled === true);
}

/** Finds the control a dotted API field path names, e.g. "diagnosis.tendon" or "clinician_ids.2". */
function controlFor(form, fieldPath) {
  if (!form || !fieldPath) return null;
  let path = fieldPath;
  while (path) {
    const el = form.querySelector(`[data-field="${CSS.escape(path)}"]`);
    if (el) return el;
    const cut = path.lastIndexOf('.');
    if (cut < 0) break;
    path = path.slice(0, cut);
  }
  return null;
}

/** Removes error highlights in form and empties the error box. */
export function clearErrors(box, form) {
  if (box) clear(box);
  if (form) {
    for (const el of form.querySelectorAll('[aria-invalid="true"]')) {
      el.removeAttribute('aria-invalid');
      el.closest('.field, fieldset')?.classList.remove('has-error');
      const described = (el.getAttribute('aria-describedby') || '').split(' ').filter((id) => id && id !== 'error');
      if (described.length) el.setAttribute('aria-describedby', described.join(' '));
      else el.removeAttribute('aria-describedby');
    }
  }
}

/**
 * Shows err (an ApiError or any Error) in box; when the API names a field and the form has its control,
 * that control is marked invalid, described by the box, and focused.
 */
export function showError(box, err, form) {
  clearErrors(box, form);
  const message = (err && err.message) || 'Something went wrong.';
  box.append(h('p', {}, message));
  const control = controlFor(form, err && err.field);
  if (control) {
    control.setAttribute('aria-invalid', 'true');
    const described = (control.getAttribute('aria-describedby') || '').split(' ').filter(Boolean);
    if (!described.includes('error')) control.setAttribute('aria-describedby', [...described, 'error'].join(' '));
    control.closest('.field, fieldset')?.classList.add('has-error');
    control.focus();
  }
  return control;
}

/** Marks a submit button busy (disabled, aria-busy, label swapped) and returns a function that restores it. */
export function busy(button, busyLabel) {
  const label = button.textContent;
  button.disabled = true;
  button.setAttribute('aria-busy', 'true');
  if (busyLabel) button.textContent = busyLabel;
  return () => {
    button.disabled = false;
    button.removeAttribute('aria-busy');
    button.textContent = label;
  };
}
