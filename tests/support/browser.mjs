// Headless Debian Chromium for the browser tests (the launch flags of DESIGN.md §4, a fresh profile directory),
// recording what every browser test checks at its end: console errors, CSP violations and HTTP errors the page met.
import { mkdtempSync, rmSync } from 'node:fs';
import { tmpdir } from 'node:os';
import path from 'node:path';
import { chromium } from 'playwright-core';

export const CHROMIUM_ARGS = ['--headless', '--no-sandbox', '--disable-gpu', '--disable-quic', '--disable-background-networking',
  '--disable-component-update', '--disable-sync', '--no-first-run'];

/**
 * Returns { context, page, consoleErrors, cspViolations, httpErrors, close() }.
 * consoleErrors: console messages of type error and uncaught page errors, { text, url, status } (status: the HTTP
 * status Chromium names in a "Failed to load resource" message); cspViolations: strings; httpErrors: responses
 * with status >= 400, { url, status, method }. close() closes the browser and removes the profile directory.
 */
export async function launchBrowser({ viewport = { width: 1280, height: 800 }, timeoutMs = 15_000 } = {}) {
  const profileDir = mkdtempSync(path.join(tmpdir(), 'cuffwatch-e2e-chromium-'));
  const consoleErrors = [];
  const cspViolations = [];
  const httpErrors = [];
  let context;
  try {
    context = await chromium.launchPersistentContext(profileDir, { executablePath: '/usr/bin/chromium', headless: true, args: CHROMIUM_ARGS, viewport });
    await context.exposeFunction('__cuffwatchCspViolation', (v) => { cspViolations.push(v); });
    await context.addInitScript(() => {
      document.addEventListener('securitypolicyviolation', (e) => {
        window.__cuffwatchCspViolation(`${e.violatedDirective} blocked ${e.blockedURI || '(inline)'} at ${e.sourceFile}:${e.lineNumber}`);
      });
    });
  } catch (e) {
    await context?.close();
    rmSync(profileDir, { recursive: true, force: true });
    throw e;
  }
  const page = context.pages()[0] || await context.newPage();
  page.setDefaultTimeout(timeoutMs);
  page.on('console', (msg) => {
    if (msg.type() !== 'error') return;
    const loc = msg.location();
    const m = /status of (\d{3})/.exec(msg.text());
    consoleErrors.push({ text: msg.text(), url: loc?.url, status: m ? Number(m[1]) : undefined });
  });
  page.on('pageerror', (err) => consoleErrors.push({ text: `uncaught: ${err.message}` }));
  page.on('response', (res) => {
    if (res.status() >= 400) httpErrors.push({ url: res.url(), status: res.status(), method: res.request().method() });
  });
  return {
    context, page, consoleErrors, cspViolations, httpErrors,
    async close() {
      try {
        await context.close();
      } finally {
        rmSync(profileDir, { recursive: true, force: true });
      }
    },
  };
}
