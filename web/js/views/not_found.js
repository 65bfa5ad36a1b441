// Unknown routes.
import { h } from '../dom.js';

export const title = 'Not found';

export function render(ctx) {
  ctx.main.append(h('section', { class: 'page narrow' },
    h('h1', { tabindex: '-1' }, 'Page not found'),
    h('div', { id: 'error', class: 'alert alert-error', role: 'alert' }, h('p', {}, 'There is no page at this address.')),
    h('p', {}, h('a', { href: '#/patients' }, 'Go to the patient list'))));
}
