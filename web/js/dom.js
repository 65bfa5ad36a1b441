// Tiny DOM builders for the views. Data only ever reaches the page as text (textContent / text nodes),
// never through innerHTML: patient names and notes may contain markup such as "<script>" or quotes.

// Keys set as DOM properties rather than attributes (so a select's value applies after its options exist).
const PROPS = new Set(['value', 'checked', 'disabled', 'hidden', 'selected', 'required', 'readOnly', 'multiple']);

/**
 * h('button', { id: 'x', class: 'primary', on: { click: fn } }, 'Save')
 * props: class (string or array), text, on ({event: handler}), dataset ({key: value}), DOM properties (PROPS),
 * anything else as an attribute. `style`, `on*` attributes and innerHTML are refused: the CSP forbids the first two,
 * and the last would let data become markup.
 */
export function h(tag, props = {}, ...children) {
  const el = document.createElement(tag);
  let value;
  for (const [key, v] of Object.entries(props ?? {})) {
    if (v === undefined || v === null || v === false) continue;
    if (key === 'class') el.className = Array.isArray(v) ? v.filter(Boolean).join(' ') : String(v);
    else if (key === 'text') el.textContent = String(v);
    else if (key === 'on') for (const [ev, fn] of Object.entries(v)) el.addEventListener(ev, fn);
    else if (key === 'dataset') for (const [dk, dv] of Object.entries(v)) { if (dv !== undefined && dv !== null) el.dataset[dk] = String(dv); }
    else if (key === 'value') value = v;
    else if (PROPS.has(key)) el[key] = v;
    else if (key === 'style' || key === 'innerHTML' || key === 'outerHTML' || /^on/i.test(key)) {
      throw new Error(`dom.h: "${key}" is not allowed`);
    } else if (key === 'href' && !/^(#|\/(?!\/))/.test(String(v))) {
      throw new Error('dom.h: only same-origin links are built here');
    } else el.setAttribute(key, v === true ? '' : String(v));
  }
  append(el, children);
  if (value !== undefined) el.value = String(value);
  return el;
}

/** Appends children: nodes as they are, strings and numbers as text, arrays flattened, null/false skipped. */
export function append(parent, children) {
  for (const child of children.flat(Infinity)) {
    if (child === null || child === undefined || child === false) continue;
    parent.append(child instanceof Node ? child : document.createTextNode(String(child)));
  }
  return parent;
}

/** Replaces all children of el. */
export function clear(el, ...children) {
  el.replaceChildren();
  return append(el, children);
}

/** A <select> with options [[value, label], ...]; `selected` chooses one. */
export function select(props, options, selected) {
  const el = h('select', props, options.map(([v, label]) => h('option', { value: v }, label)));
  if (selected !== undefined && selected !== null) el.value = String(selected);
  return el;
}

/** A labelled form row: label + control + optional hint, ids wired together for assistive tech. */
export function field(labelText, control, { hint, required } = {}) {
  const hintId = hint && control.id ? `${control.id}-hint` : undefined;
  if (hintId) control.setAttribute('aria-describedby', hintId);
  return h('div', { class: 'field' },
    h('label', { for: control.id }, labelText, required ? h('span', { class: 'req', 'aria-hidden': 'true' }, ' *') : null),
    control,
    hint ? h('p', { class: 'hint', id: hintId }, hint) : null);
}

/** A definition-list entry for read-only details. */
export function dlItem(term, ...desc) {
  return [h('dt', {}, term), h('dd', {}, ...desc)];
}
