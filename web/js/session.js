// Who is logged in: the user from the login response, kept in memory with the token (see api.js).
import { setToken } from './api.js';

let user = null;
let expiryTimer = null;
const listeners = new Set();

export function currentUser() { return user; }
export function isLoggedIn() { return user !== null; }
export function hasRole(...roles) { return user !== null && roles.includes(user.role); }

/** Subscribe to login/logout changes; fn(user|null). */
export function onSessionChange(fn) { listeners.add(fn); }

/**
 * Starts a session from POST /auth/login's response. onExpire is called when expires_at passes,
 * so the user is sent back to the login page instead of meeting a 401 on their next click.
 */
export function startSession({ token, user: u, expires_at: expiresAt }, onExpire) {
  setToken(token);
  user = u;
  clearTimeout(expiryTimer);
  const ms = Date.parse(expiresAt) - Date.now();
  // setTimeout takes at most 2^31-1 ms (~24.8 days); longer sessions just rely on the server's 401.
  if (Number.isFinite(ms) && ms < 2 ** 31 - 1) expiryTimer = setTimeout(onExpire, Math.max(ms, 0));
  for (const fn of listeners) fn(user);
}

export function endSession() {
  setToken(null);
  user = null;
  clearTimeout(expiryTimer);
  expiryTimer = null;
  for (const fn of listeners) fn(null);
}
