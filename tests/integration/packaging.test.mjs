// Packaging and hardening: the Dockerfile and scripts/setup both take their Debian packages from
// scripts/packages.txt (nothing hard-coded), every HTTP response carries the security headers with CORS
// closed, static files have the right MIME types, and the web UI's HTML has no inline script or style
// (so the CSP needs no 'unsafe-inline').
import { describe, test, before, after } from 'node:test';
import assert from 'node:assert/strict';
import { execFileSync } from 'node:child_process';
import { existsSync, readFileSync, readdirSync } from 'node:fs';
import http from 'node:http';
import path from 'node:path';
import { setTimeout as sleep } from 'node:timers/promises';
import { startServer, login, ADMIN_PASSWORD, repoRoot, serverBinary } from '../support/server.mjs';

const packagesFile = path.join(repoRoot, 'scripts', 'packages.txt');
const setupFile = path.join(repoRoot, 'scripts', 'setup');
const dockerfile = path.join(repoRoot, 'Dockerfile');

/** scripts/packages.txt parsed independently of scripts/lib.sh: { section: [names in file order] }. */
function parsePackages(text) {
  const sections = {};
  let current = null;
  for (const rawLine of text.split('\n')) {
    const line = rawLine.replace(/#.*$/, '').trim();
    if (!line) continue;
    const header = line.match(/^\[([^\]]+)\]$/);
    if (header) {
      current = header[1].trim();
      sections[current] ??= [];
      continue;
    }
    assert.ok(current, `package ${line} listed before any [section] in scripts/packages.txt`);
    const names = line.split(/\s+/);
    assert.equal(names.length, 1, `scripts/packages.txt: one package per line expected, got "${line}"`);
    sections[current].push(names[0]);
  }
  return sections;
}

/** Shell text with line continuations joined and comment lines dropped; one entry per logical line. */
function logicalLines(text) {
  const out = [];
  let acc = '';
  for (const line of text.split('\n')) {
    if (!acc && /^\s*#/.test(line)) continue;
    if (/\\\s*$/.test(line)) { acc += line.replace(/\\\s*$/, ' '); continue; }
    out.push(acc + line);
    acc = '';
  }
  if (acc) out.push(acc);
  return out;
}

/** The literal words following each `apt-get install` (options, $(...) and ${...} expansions removed). */
function aptInstallWords(text) {
  const result = [];
  for (const line of logicalLines(text)) {
    const re = /apt-get\s+(?:[^&|;]*?\s)?install\b([^&|;]*)/g;
    for (let m; (m = re.exec(line));) {
      const args = m[1]
        .replace(/\$\([^)]*\)/g, ' ')
        .replace(/\$\{[^}]*\}/g, ' ')
        .replace(/"\$\w+"|\$\w+/g, ' ');
      const words = args.split(/\s+/)
        .map((w) => w.replace(/^['"(]+|['")]+$/g, ''))
        .filter((w) => w && !w.startsWith('-') && !w.startsWith('>') && !/^\d*[<>]/.test(w));
      result.push({ line: line.trim(), words });
    }
  }
  return result;
}

function allPackageNames() {
  const sections = parsePackages(readFileSync(packagesFile, 'utf8'));
  return new Set(Object.values(sections).flat());
}

async function waitForDockerfile() {
  // Another engineer writes the Dockerfile; wait up to 30 minutes for it.
  for (let i = 0; i < 30 && !existsSync(dockerfile); i++) await sleep(60000);
  assert.ok(existsSync(dockerfile), `${dockerfile} does not exist (waited 30 minutes)`);
}

describe('Debian packages come from scripts/packages.txt only', () => {
  test('scripts/packages.txt has [build], [test] and [runtime] sections', () => {
    const sections = parsePackages(readFileSync(packagesFile, 'utf8'));
    for (const s of ['build', 'test', 'runtime']) assert.ok(sections[s]?.length > 0, `section [${s}] missing or empty`);
  });

  test('packages_in (scripts/lib.sh) returns the [build] and [test] names exactly as listed', () => {
    const sections = parsePackages(readFileSync(packagesFile, 'utf8'));
    const run = (args) => execFileSync('bash', ['-c', `source scripts/lib.sh; packages_in ${args}`], { cwd: repoRoot, encoding: 'utf8' })
      .split('\n').filter(Boolean);
    assert.deepEqual(run('build test'), [...sections.build, ...sections.test]);
    assert.deepEqual(run('build'), sections.build);
    assert.deepEqual(run('runtime'), sections.runtime);
    assert.deepEqual(run('no-such-section'), []);
  });

  test('scripts/setup installs what packages_in lists and hard-codes no package', () => {
    const setup = readFileSync(setupFile, 'utf8');
    assert.match(setup, /^\s*(source|\.)\s+.*lib\.sh/m, 'scripts/setup does not source scripts/lib.sh');
    assert.match(setup, /\$\(\s*packages_in\b[^)]*\)/, 'scripts/setup does not call packages_in');
    const sectionsLine = setup.match(/^\s*sections="([^"]*)"/m);
    assert.ok(sectionsLine, 'scripts/setup: no default sections="..." line');
    assert.deepEqual(sectionsLine[1].split(/\s+/).sort(), ['build', 'test']);
    const installs = aptInstallWords(setup);
    assert.ok(installs.length > 0, 'scripts/setup has no apt-get install line');
    const names = allPackageNames();
    for (const { line, words } of installs) {
      const hard = words.filter((w) => names.has(w));
      assert.deepEqual(hard, [], `scripts/setup hard-codes packages of packages.txt: ${line}`);
    }
  });

  test('the Dockerfile copies scripts/packages.txt, reads its sections and hard-codes no package', { timeout: 31 * 60 * 1000 }, async () => {
    await waitForDockerfile();
    const text = readFileSync(dockerfile, 'utf8');
    const lines = logicalLines(text);
    // COPY/ADD from the build context (not --from another stage): the source arguments.
    const copySources = (l) => {
      const m = l.trim().match(/^(COPY|ADD)\s+(.*)$/i);
      if (!m) return null;
      const words = m[2].trim().split(/\s+/);
      if (words.some((w) => /^--from=/i.test(w))) return null;
      const args = words.filter((w) => !w.startsWith('--'));
      return args.slice(0, -1).map((w) => w.replace(/^\.\//, '').replace(/^["\[,]+|["\],]+$/g, ''));
    };
    const copiesPackages = (l) => (copySources(l) || []).some((src) => src === 'scripts/packages.txt' || src === 'scripts' || src === 'scripts/');
    const copiesLib = (l) => (copySources(l) || []).some((src) => src === 'scripts/lib.sh' || src === 'scripts' || src === 'scripts/');
    assert.ok(lines.some(copiesPackages), 'the Dockerfile does not COPY scripts/packages.txt');

    // Each stage that installs packages first copies packages.txt, then reads a section of it
    // (packages_in of scripts/lib.sh, or awk on the file) in the RUN that installs.
    const stages = [];
    for (const l of lines) {
      if (/^\s*FROM\b/i.test(l)) stages.push({ from: l.trim(), lines: [] });
      else if (stages.length) stages.at(-1).lines.push(l);
    }
    assert.ok(stages.length > 0, 'no FROM in the Dockerfile');
    const readsSection = (l, section) =>
      new RegExp(`packages_in\\s+([\\w-]+\\s+)*${section}\\b`).test(l) ||
      (/\bawk\b/.test(l) && l.includes('packages.txt') && new RegExp(`\\b${section}\\b`).test(l));
    const sectionsRead = new Set();
    let installingStages = 0;
    for (const stage of stages) {
      stage.lines.forEach((l, i) => {
        if (!/^\s*RUN\b/i.test(l) || !/apt-get\s(?:[^&|;]*\s)?install\b/.test(l)) return;
        installingStages++;
        const read = ['build', 'test', 'runtime'].filter((sec) => readsSection(l, sec));
        assert.ok(read.length > 0, `stage "${stage.from}": apt-get install without a section of packages.txt:\n${l.trim()}`);
        read.forEach((sec) => sectionsRead.add(sec));
        const before = stage.lines.slice(0, i);
        assert.ok(before.some(copiesPackages), `stage "${stage.from}" installs before copying scripts/packages.txt`);
        if (/packages_in/.test(l)) assert.ok(before.some(copiesLib), `stage "${stage.from}" calls packages_in without copying scripts/lib.sh`);
      });
    }
    assert.ok(installingStages > 0, 'the Dockerfile installs no packages');
    assert.ok(sectionsRead.has('build'), 'no stage installs the [build] section');
    assert.ok(sectionsRead.has('runtime'), 'no stage installs the [runtime] section');

    const installs = aptInstallWords(text);
    const names = allPackageNames();
    for (const { line, words } of installs) {
      const hard = words.filter((w) => names.has(w));
      assert.deepEqual(hard, [], `the Dockerfile hard-codes packages of packages.txt: ${line}`);
    }
  });
});

// ---------------------------------------------------------------------------------------------------

/** A raw HTTP/1.1 request (paths are sent exactly as given: no URL normalisation, unlike fetch). */
function raw(base, method, target, { headers = {}, body } = {}) {
  const u = new URL(base);
  return new Promise((resolve, reject) => {
    const req = http.request({ host: u.hostname, port: u.port, method, path: target, headers, agent: false }, (res) => {
      const chunks = [];
      res.on('data', (c) => chunks.push(c));
      res.on('end', () => resolve({ status: res.statusCode, headers: res.headers, text: Buffer.concat(chunks).toString('utf8') }));
      res.on('error', reject);
    });
    req.on('error', reject);
    req.end(body);
  });
}

function assertSecurityHeaders(r, what) {
  const h = r.headers;
  const csp = h['content-security-policy'];
  assert.ok(csp, `${what}: no Content-Security-Policy`);
  assert.ok(csp.includes("default-src 'self'"), `${what}: CSP lacks default-src 'self': ${csp}`);
  assert.ok(csp.includes("frame-ancestors 'none'"), `${what}: CSP lacks frame-ancestors 'none': ${csp}`);
  assert.ok(!csp.includes('unsafe-inline'), `${what}: CSP allows unsafe-inline: ${csp}`);
  assert.equal(h['x-content-type-options'], 'nosniff', `${what}: X-Content-Type-Options`);
  assert.ok(h['referrer-policy'], `${what}: no Referrer-Policy`);
  const cors = Object.keys(h).filter((k) => k.startsWith('access-control-'));
  assert.deepEqual(cors, [], `${what}: CORS headers present: ${cors.map((k) => `${k}: ${h[k]}`).join(', ')}`);
}

describe('security headers, CORS and MIME types', () => {
  let server;
  let token;
  before(async () => {
    for (let i = 0; i < 60 && !existsSync(serverBinary); i++) await sleep(1000);
    server = await startServer();
    token = await login(server.base, 'admin', ADMIN_PASSWORD);
  });
  after(async () => { if (server) await server.stop(); });

  const json = (body) => ({ headers: { 'Content-Type': 'application/json' }, body: JSON.stringify(body) });
  const evil = { Origin: 'https://evil.example' };

  const staticCases = [
    { what: 'GET /', target: '/', status: 200, type: /^text\/html\b/ },
    { what: 'GET /index.html', target: '/index.html', status: 200, type: /^text\/html\b/ },
    { what: 'GET /js/app.js', target: '/js/app.js', status: 200, type: /^text\/javascript\b/ },
    { what: 'GET /css/app.css', target: '/css/app.css', status: 200, type: /^text\/css\b/ },
    { what: 'GET a missing file', target: '/no-such-file.html', status: 404 },
    { what: 'GET traversal ../', target: '/../../../../etc/passwd', traversal: true },
    { what: 'GET traversal %2e%2e', target: '/%2e%2e/%2e%2e/%2e%2e/etc/passwd', traversal: true },
    { what: 'GET traversal ..%2f', target: '/js/..%2f..%2f..%2f..%2fetc%2fpasswd', traversal: true },
    { what: 'GET traversal to the source tree', target: '/..%2fCMakeLists.txt', traversal: true },
    { what: 'GET / with a foreign Origin', target: '/', status: 200, type: /^text\/html\b/, headers: evil },
  ];
  for (const c of staticCases) {
    test(`static: ${c.what}`, async () => {
      const r = await raw(server.base, 'GET', c.target, { headers: c.headers });
      assertSecurityHeaders(r, c.what);
      if (c.traversal) {
        assert.ok(r.status === 400 || r.status === 404, `${c.what}: status ${r.status}`);
        assert.ok(!r.text.includes('root:') && !r.text.includes('cmake_minimum_required'), `${c.what}: served a file outside the web root`);
      } else {
        assert.equal(r.status, c.status, `${c.what}: ${r.text.slice(0, 200)}`);
      }
      if (c.type) assert.match(r.headers['content-type'] || '', c.type, `${c.what}: Content-Type ${r.headers['content-type']}`);
    });
  }

  const apiCases = [
    { what: 'GET /health', method: 'GET', target: '/api/v1/health', status: 200 },
    { what: 'login OK', method: 'POST', target: '/api/v1/auth/login', status: 200, opts: () => json({ username: 'admin', password: ADMIN_PASSWORD }) },
    { what: 'login bad', method: 'POST', target: '/api/v1/auth/login', status: 401, opts: () => json({ username: 'admin', password: 'wrong-password-123' }) },
    { what: 'authenticated list', method: 'GET', target: '/api/v1/patients', status: 200, opts: () => ({ headers: { Authorization: `Bearer ${token}` } }) },
    { what: '401 without token', method: 'GET', target: '/api/v1/patients', status: 401 },
    { what: '404 unknown route', method: 'GET', target: '/api/v1/no-such-endpoint', status: 404, opts: () => ({ headers: { Authorization: `Bearer ${token}` } }) },
    { what: '405 wrong method', method: 'DELETE', target: '/api/v1/health', status: 405 },
    {
      what: '413 oversized body', method: 'POST', target: '/api/v1/patients', status: 413,
      opts: () => ({ headers: { Authorization: `Bearer ${token}`, 'Content-Type': 'application/json' }, body: `{"notes":"${'x'.repeat(2 * 1024 * 1024)}"}` }),
    },
    { what: 'GET /health with a foreign Origin', method: 'GET', target: '/api/v1/health', status: 200, opts: () => ({ headers: evil }) },
    {
      what: 'authenticated list with a foreign Origin', method: 'GET', target: '/api/v1/patients', status: 200,
      opts: () => ({ headers: { ...evil, Authorization: `Bearer ${token}` } }),
    },
    {
      what: 'login with a foreign Origin', method: 'POST', target: '/api/v1/auth/login', status: 200,
      opts: () => { const o = json({ username: 'admin', password: ADMIN_PASSWORD }); o.headers = { ...o.headers, ...evil }; return o; },
    },
  ];
  for (const c of apiCases) {
    test(`api: ${c.what}`, async () => {
      const r = await raw(server.base, c.method, c.target, c.opts ? c.opts() : {});
      assert.equal(r.status, c.status, `${c.what}: ${r.text.slice(0, 300)}`);
      assertSecurityHeaders(r, c.what);
      assert.match(r.headers['cache-control'] || '', /\bno-store\b/, `${c.what}: Cache-Control ${r.headers['cache-control']}`);
      assert.match(r.headers['content-type'] || '', /^application\/json\b/, `${c.what}: Content-Type ${r.headers['content-type']}`);
      if (c.status === 405) assert.ok(r.headers.allow, `${c.what}: no Allow header`);
    });
  }

  for (const target of ['/api/v1/patients', '/api/v1/auth/login', '/', '/index.html']) {
    test(`CORS preflight OPTIONS ${target} from a foreign origin does not succeed`, async () => {
      const r = await raw(server.base, 'OPTIONS', target, {
        headers: { ...evil, 'Access-Control-Request-Method': 'POST', 'Access-Control-Request-Headers': 'authorization, content-type' },
      });
      assertSecurityHeaders(r, `OPTIONS ${target}`);
      assert.ok(r.status >= 400, `OPTIONS ${target} answered ${r.status}`);
      if (target.startsWith('/api/')) assert.match(r.headers['cache-control'] || '', /\bno-store\b/);
    });
  }
});

// ---------------------------------------------------------------------------------------------------

describe('web UI HTML needs no unsafe-inline', () => {
  const webRoot = path.join(repoRoot, 'web');
  const htmlFiles = readdirSync(webRoot, { recursive: true }).map(String).filter((f) => f.endsWith('.html')).sort();

  test('there is HTML to check (web/index.html)', () => {
    assert.ok(htmlFiles.includes('index.html'), `HTML files found: ${htmlFiles.join(', ')}`);
  });

  for (const rel of htmlFiles) {
    test(`web/${rel}: no inline scripts, styles or event handlers`, () => {
      const html = readFileSync(path.join(webRoot, rel), 'utf8').replace(/<!--[\s\S]*?-->/g, '');
      const problems = [];
      for (const m of html.matchAll(/<script\b([^>]*)>([\s\S]*?)<\/script\s*>/gi)) {
        if (m[2].trim()) problems.push(`inline <script> content: ${m[0].slice(0, 80)}`);
        if (!/\ssrc\s*=/i.test(m[1])) problems.push(`<script> without src: ${m[0].slice(0, 80)}`);
      }
      for (const m of html.matchAll(/<style\b[^>]*>/gi)) problems.push(`inline <style> element: ${m[0]}`);
      for (const m of html.matchAll(/<[a-zA-Z][\w-]*(\s[^>]*)?>/g)) {
        const attrs = m[1] || '';
        // Attribute names only: strip quoted values first so text inside values does not count.
        const names = attrs.replace(/"[^"]*"|'[^']*'/g, '""');
        if (/(^|\s)style\s*=/i.test(names)) problems.push(`style= attribute: ${m[0]}`);
        const handler = names.match(/(^|\s)(on[a-z]+)\s*=/i);
        if (handler) problems.push(`${handler[2]}= handler: ${m[0]}`);
        if (/(href|src|action)\s*=\s*["']?\s*javascript:/i.test(attrs)) problems.push(`javascript: URL: ${m[0]}`);
      }
      assert.deepEqual(problems, [], `web/${rel}`);
    });
  }
});
