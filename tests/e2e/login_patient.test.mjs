// Browser test: the clinician dashboard in headless Debian Chromium against the real server.
// A wrong password is refused with a visible message; the admin logs in, creates a patient whose name holds
// unicode and markup characters, and finds that patient (exactly once, name shown as text) by searching the list.
// Throughout, the page must log no console errors, raise no CSP violations and meet no unexpected HTTP errors.
import { test, before, after } from 'node:test';
import assert from 'node:assert/strict';
import { mkdirSync } from 'node:fs';
import path from 'node:path';
import { startServer, api, login, ADMIN_PASSWORD, artifactsDir } from '../support/server.mjs';
import { launchBrowser } from '../support/browser.mjs';

const TIMEOUT = 60_000;

let server;
let browser;
let page;
let consoleErrors;   // console messages of type error, and uncaught page errors
let cspViolations;   // securitypolicyviolation events reported from the page
let httpErrors;      // responses with status >= 400

// The one failure this test provokes on purpose: the wrong-password login answers 401, which Chromium also
// logs to the console as "Failed to load resource". Anything else counts.
const isExpectedLoginRefusal = (entry) => entry.url?.endsWith('/api/v1/auth/login') && entry.status === 401;

const pseudonym = `E2E-${Date.now()}`;
// Unicode, quotes, an ampersand and markup: it must come back as this exact text, never as elements.
const patientName = `Zoë <O'Brien> & "Łukasz" <img src=x> Ünal 🦾`;

before(async () => {
  server = await startServer();
  browser = await launchBrowser({ viewport: { width: 1280, height: 800 } });
  ({ page, consoleErrors, cspViolations, httpErrors } = browser);
}, { timeout: TIMEOUT });

after(async () => {
  try {
    await browser?.close();
  } finally {
    await server?.stop();
  }
}, { timeout: TIMEOUT });

test('the login page is served under the CSP, and a wrong password shows the API\'s message in #error', { timeout: TIMEOUT }, async () => {
  const res = await page.goto(`${server.base}/`);
  assert.equal(res.status(), 200);
  const csp = res.headers()['content-security-policy'] || '';
  assert.match(csp, /script-src 'self'/, `the page should be served with the CSP, got "${csp}"`);
  assert.doesNotMatch(csp, /unsafe-inline|unsafe-eval/);

  await page.locator('#login-username').waitFor({ state: 'visible' });
  assert.match(page.url(), /#\/login$/);
  assert.equal(await page.locator('#logout').isVisible(), false, 'no logout button before logging in');

  // The same refusal through the API, to know the message the page has to show.
  const refused = await api(server.base, 'POST', '/api/v1/auth/login', { body: { username: 'admin', password: 'not-the-password-1' } });
  assert.equal(refused.status, 401);
  assert.equal(refused.body?.error?.code, 'invalid_credentials');

  await page.fill('#login-username', 'admin');
  await page.fill('#login-password', 'not-the-password-1');
  await page.click('#login-submit');
  const error = page.locator('#error');
  await error.filter({ hasText: refused.body.error.message }).waitFor({ state: 'visible' });
  assert.equal(await error.getAttribute('role'), 'alert');
  assert.equal((await error.textContent()).trim(), refused.body.error.message);
  assert.equal(await page.inputValue('#login-password'), '', 'the wrong password is cleared');
  assert.match(page.url(), /#\/login$/, 'still on the login page');
  assert.equal(await page.locator('#current-user').isVisible(), false);
});

test('the admin logs in, creates a patient and finds it by its pseudonym in the list', { timeout: TIMEOUT }, async () => {
  await page.fill('#login-username', 'admin');
  await page.fill('#login-password', ADMIN_PASSWORD);
  await page.click('#login-submit');
  await page.locator('#patient-list[data-state="ready"]').waitFor();
  assert.match(page.url(), /#\/patients$/);

  const token = await login(server.base, 'admin', ADMIN_PASSWORD);
  const me = await api(server.base, 'GET', '/api/v1/auth/me', { token });
  assert.equal(me.status, 200);
  const header = (await page.locator('#current-user').textContent()).trim();
  assert.ok(header.includes(me.body.display_name || me.body.username), `header shows the user: "${header}"`);
  assert.ok(header.includes('Administrator'), `header shows the role: "${header}"`);
  await page.locator('#logout').waitFor({ state: 'visible' });

  // Create the patient through the form.
  await page.click('#new-patient');
  await page.locator('#pf-pseudonym').waitFor({ state: 'visible' });
  assert.match(page.url(), /#\/patients\/new$/);
  await page.fill('#pf-pseudonym', pseudonym);
  await page.fill('#pf-name', patientName);
  await page.fill('#pf-dob', '1961-04-23');
  await page.selectOption('#pf-sex', 'female');
  await page.selectOption('#pf-side', 'right');
  await page.selectOption('#pf-tendon', 'supraspinatus');
  await page.selectOption('#pf-condition', 'partial_tear');
  await page.fill('#pf-surgery-date', '2025-11-03');
  await page.fill('#pf-notes', 'Created by the browser test.\nSecond line with <b>markup</b>.');
  await page.click('#pf-submit');

  // Saved: the patient's page, with a confirmation and the name as plain text.
  await page.locator('#notice', { hasText: `Patient ${pseudonym} created.` }).waitFor({ state: 'visible' });
  const m = /#\/patients\/(\d+)$/.exec(page.url());
  assert.ok(m, `after saving, the patient's page is shown: ${page.url()}`);
  const id = Number(m[1]);
  assert.equal(await page.locator('#patient-name').textContent(), patientName);
  assert.equal(await page.locator('#patient-details img, #patient-details b').count(), 0, 'no markup from the data became elements');

  // Back to the list, search by pseudonym: exactly one row, this patient, the name as text.
  await page.click('#main-nav a[data-nav="patients"]');
  await page.locator('#patient-list[data-state="ready"]').waitFor();
  await page.fill('#patient-search', pseudonym);
  await page.locator(`#patient-list[data-state="ready"][data-query="${pseudonym}"]`).waitFor();
  const rows = page.locator('#patient-list tbody tr[data-patient-id]');
  assert.equal(await rows.count(), 1, 'the search finds the patient exactly once');
  assert.equal(Number(await rows.first().getAttribute('data-patient-id')), id);
  assert.equal(await rows.first().locator('.patient-name').textContent(), patientName);
  assert.equal(await rows.first().locator('img, b').count(), 0, 'no markup from the data became elements');
  assert.ok((await rows.first().textContent()).includes(pseudonym));

  mkdirSync(artifactsDir, { recursive: true });
  await page.screenshot({ path: path.join(artifactsDir, 'e2e-patient-list.png'), fullPage: true });

  // And the API agrees.
  const found = await api(server.base, 'GET', `/api/v1/patients?q=${encodeURIComponent(pseudonym)}`, { token });
  assert.equal(found.status, 200);
  assert.equal(found.body.items.length, 1);
  const p = found.body.items[0];
  assert.equal(p.id, id);
  assert.equal(p.pseudonym, pseudonym);
  assert.equal(p.name, patientName);
  assert.equal(p.date_of_birth, '1961-04-23');
  assert.equal(p.sex, 'female');
  assert.equal(p.affected_side, 'right');
  assert.deepEqual(p.diagnosis, { tendon: 'supraspinatus', condition: 'partial_tear', surgery_date: '2025-11-03' });
  assert.equal(p.archived, false);
});

test('no console errors, CSP violations or unexpected HTTP errors happened', { timeout: TIMEOUT }, async () => {
  assert.deepEqual(cspViolations, [], 'CSP violations');
  assert.deepEqual(consoleErrors.filter((e) => !isExpectedLoginRefusal(e)), [], 'console errors');
  assert.deepEqual(httpErrors.filter((e) => !isExpectedLoginRefusal(e)), [], 'HTTP errors');
});
