// The one place that talks HTTP to the cuffwatch API: JSON in and out, the bearer token, and API errors as ApiError.
// The token lives only in this module's memory (never localStorage, sessionStorage or cookies):
// reloading the page means logging in again, by design.

const BASE = '/api/v1';
let token = null;
let unauthorizedHandler = null;

export class ApiError extends Error {
  constructor(status, code, message, field) {
    super(message);
    this.name = 'ApiError';
    this.status = status;   // HTTP status, 0 when the server could not be reached
    this.code = code;       // the API's error code, e.g. "invalid_field"
    this.field = field;     // dotted path of the offending field, e.g. "diagnosis.tendon", or undefined
    this.handled = false;   // set when the app already reacted (e.g. sent the user back to the login page)
  }
}

export function setToken(t) { token = t || null; }
export function hasToken() { return token !== null; }

/** fn(error) is called when a request made with a token comes back 401 unauthorized/token_expired. */
export function onUnauthorized(fn) { unauthorizedHandler = fn; }

function queryString(query) {
  if (!query) return '';
  const params = new URLSearchParams();
  for (const [k, v] of Object.entries(query)) {
    if (v === undefined || v === null || v === '') continue;
    params.set(k, String(v));
  }
  const s = params.toString();
  return s ? `?${s}` : '';
}

const FALLBACK_MESSAGES = {
  400: 'The request was not accepted.',
  401: 'You are not logged in.',
  403: 'You are not allowed to do this.',
  404: 'Not found.',
  409: 'This conflicts with the current state of the record.',
  413: 'The data is too large.',
  503: 'The server is busy, please try again in a moment.',
};

/**
 * request('GET', '/patients', { query: { q: 'x' } }) → parsed JSON (null for 204).
 * options: query (object), body (JSON-serialised), signal (AbortSignal).
 */
export async function request(method, path, { query, body, signal } = {}) {
  const headers = { Accept: 'application/json' };
  const sentToken = token;
  if (sentToken) headers.Authorization = `Bearer ${sentToken}`;
  let payload;
  if (body !== undefined) {
    headers['Content-Type'] = 'application/json';
    payload = JSON.stringify(body);
  }
  let res;
  try {
    res = await fetch(BASE + path + queryString(query), {
      method, headers, body: payload, signal, cache: 'no-store', credentials: 'omit', redirect: 'error',
    });
  } catch (err) {
    if (err && err.name === 'AbortError') throw err;
    throw new ApiError(0, 'network_error', 'Cannot reach the cuffwatch server. Check the connection and try again.');
  }
  const text = res.status === 204 ? '' : await res.text();
  let data = null;
  if (text) {
    try { data = JSON.parse(text); } catch { data = null; }
  }
  if (res.ok) return data;

  const e = data && typeof data === 'object' && data.error && typeof data.error === 'object' ? data.error : {};
  const error = new ApiError(
    res.status,
    typeof e.code === 'string' ? e.code : `http_${res.status}`,
    typeof e.message === 'string' && e.message ? e.message : (FALLBACK_MESSAGES[res.status] || `Request failed (HTTP ${res.status}).`),
    typeof e.field === 'string' && e.field ? e.field : undefined,
  );
  // A 401 on a request that carried a token means the session is over. (Wrong credentials — login, or
  // the current password when changing it — come back as invalid_credentials and are shown in the form instead.)
  if (res.status === 401 && sentToken && error.code !== 'invalid_credentials' && unauthorizedHandler) {
    if (token === sentToken) unauthorizedHandler(error);
    error.handled = true;
  }
  throw error;
}

/**
 * A map slice in the API's float32 form (docs/api.md "Map slices"): a little-endian uint32 header length N, N bytes
 * of JSON header (space-padded so the data is 4-byte aligned), then the values as float32 [PE][SE].
 * Returns { header, values: Float32Array }. Errors come back as JSON like every other request.
 */
export async function getSlice(path, query, signal) {
  const headers = { Accept: 'application/octet-stream' };
  const sentToken = token;
  if (sentToken) headers.Authorization = `Bearer ${sentToken}`;
  let res;
  try {
    res = await fetch(BASE + path + queryString({ ...query, format: 'f32' }), {
      method: 'GET', headers, signal, cache: 'no-store', credentials: 'omit', redirect: 'error',
    });
  } catch (err) {
    if (err && err.name === 'AbortError') throw err;
    throw new ApiError(0, 'network_error', 'Cannot reach the cuffwatch server. Check the connection and try again.');
  }
  if (!res.ok) {
    let e = {};
    try { e = (await res.json()).error || {}; } catch { e = {}; }
    const error = new ApiError(res.status, e.code || `http_${res.status}`, e.message || FALLBACK_MESSAGES[res.status] || `Request failed (HTTP ${res.status}).`, e.field);
    if (res.status === 401 && sentToken && unauthorizedHandler) {
      if (token === sentToken) unauthorizedHandler(error);
      error.handled = true;
    }
    throw error;
  }
  const buf = await res.arrayBuffer();
  const n = new DataView(buf).getUint32(0, true);
  const header = JSON.parse(new TextDecoder().decode(new Uint8Array(buf, 4, n)));
  const values = new Float32Array(buf, 4 + n, (buf.byteLength - 4 - n) / 4);
  return { header, values };
}

export const get = (path, query, signal) => request('GET', path, { query, signal });
export const post = (path, body, signal) => request('POST', path, { body, signal });
export const patch = (path, body, signal) => request('PATCH', path, { body, signal });
export const put = (path, body, signal) => request('PUT', path, { body, signal });

/** Fetches a page: { items, next_cursor }. */
export const list = (path, query, signal) => get(path, query, signal);
