// Formatting of dates and times between the API (ISO-8601 UTC, YYYY-MM-DD) and what people read and type.

const pad = (n) => String(n).padStart(2, '0');

/** "2026-12-13T11:22:33.456Z" → local "13 Dec 2026, 12:22" (or '—' when absent). */
export function dateTime(iso) {
  if (!iso) return '—';
  const d = new Date(iso);
  if (Number.isNaN(d.getTime())) return String(iso);
  return d.toLocaleString(undefined, { dateStyle: 'medium', timeStyle: 'short' });
}

/** A calendar date stays as the API sends it (YYYY-MM-DD is unambiguous in every locale). */
export function date(value) {
  return value ? String(value) : '—';
}

/** Whole years between a YYYY-MM-DD birth date and today, or null. */
export function age(dob) {
  const m = /^(\d{4})-(\d{2})-(\d{2})$/.exec(dob || '');
  if (!m) return null;
  const now = new Date();
  let years = now.getFullYear() - Number(m[1]);
  if (now.getMonth() + 1 < Number(m[2]) || (now.getMonth() + 1 === Number(m[2]) && now.getDate() < Number(m[3]))) years -= 1;
  return years;
}

/** Today as YYYY-MM-DD in local time (for the max of date inputs). */
export function today() {
  const d = new Date();
  return `${d.getFullYear()}-${pad(d.getMonth() + 1)}-${pad(d.getDate())}`;
}

/** A datetime-local value ("2026-12-13T12:22", local time) → ISO UTC with milliseconds; '' → null. */
export function localInputToIso(value) {
  if (!value) return null;
  const d = new Date(value); // a date-time string without offset is local time (ECMAScript date-time format)
  if (Number.isNaN(d.getTime())) throw new RangeError('invalid date-time');
  return d.toISOString();
}

/** ISO UTC → a datetime-local value in local time ('' when absent). */
export function isoToLocalInput(iso) {
  if (!iso) return '';
  const d = new Date(iso);
  if (Number.isNaN(d.getTime())) return '';
  return `${d.getFullYear()}-${pad(d.getMonth() + 1)}-${pad(d.getDate())}T${pad(d.getHours())}:${pad(d.getMinutes())}`;
}
