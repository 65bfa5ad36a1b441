// Parser and checker for the runnable curl examples in docs/api.md (the conventions are written down in
// docs/api.md, "How the examples are checked"). Used by docs_examples.test.mjs; no server needed to parse.
import { spawnSync } from 'node:child_process';
import { mkdtempSync, readFileSync, rmSync, existsSync } from 'node:fs';
import { tmpdir } from 'node:os';
import path from 'node:path';

// Every endpoint of the API, as (method, path template). The doc must have a successful (2xx)
// example for each.
export const CONTRACT_ENDPOINTS = [
  ['GET', '/api/v1/health'],
  ['POST', '/api/v1/auth/login'],
  ['POST', '/api/v1/auth/logout'],
  ['GET', '/api/v1/auth/me'],
  ['POST', '/api/v1/auth/password'],
  ['GET', '/api/v1/users'],
  ['POST', '/api/v1/users'],
  ['GET', '/api/v1/users/{id}'],
  ['PATCH', '/api/v1/users/{id}'],
  ['POST', '/api/v1/users/{id}/password'],
  ['GET', '/api/v1/clinicians'],
  ['GET', '/api/v1/teleoperators'],
  ['POST', '/api/v1/service-tokens'],
  ['GET', '/api/v1/service-tokens'],
  ['DELETE', '/api/v1/service-tokens/{id}'],
  ['GET', '/api/v1/patients'],
  ['POST', '/api/v1/patients'],
  ['GET', '/api/v1/patients/{id}'],
  ['PATCH', '/api/v1/patients/{id}'],
  ['POST', '/api/v1/patients/{id}/archive'],
  ['POST', '/api/v1/patients/{id}/unarchive'],
  ['GET', '/api/v1/patients/{id}/sessions'],
  ['GET', '/api/v1/sessions'],
  ['POST', '/api/v1/sessions'],
  ['GET', '/api/v1/sessions/{id}'],
  ['PATCH', '/api/v1/sessions/{id}'],
  ['POST', '/api/v1/sessions/{id}/start'],
  ['POST', '/api/v1/sessions/{id}/finish'],
  ['POST', '/api/v1/sessions/{id}/abort'],
  ['POST', '/api/v1/sessions/{id}/archive'],
  ['POST', '/api/v1/map-sets'],
  ['GET', '/api/v1/map-sets'],
  ['GET', '/api/v1/map-sets/{id}'],
  ['POST', '/api/v1/map-sets/{id}/cancel'],
  ['GET', '/api/v1/map-sets/{id}/maps/{name}'],
  ['GET', '/api/v1/map-sets/{id}/maps/{name}/zones'],
  ['GET', '/api/v1/map-sets/{id}/maps/{name}/fit'],
  ['GET', '/api/v1/patients/{id}/map-set'],
  ['POST', '/api/v1/patients/{id}/map-set'],
  ['GET', '/api/v1/patients/{id}/map-set/maps/{name}'],
  ['GET', '/api/v1/patients/{id}/map-set/maps/{name}/zones'],
  ['GET', '/api/v1/patients/{id}/map-set/maps/{name}/fit'],
  ['GET', '/api/v1/patients/{id}/live-strain'],
  ['GET', '/api/v1/audit'],
  ['GET', '/api/v1/models'],
  ['POST', '/api/v1/models'],
  ['GET', '/api/v1/models/{id}'],
  ['GET', '/api/v1/patients/{id}/strain-settings'],
  ['PUT', '/api/v1/patients/{id}/strain-settings'],
];

const FENCE_OPEN = /^(`{3,})\s*([A-Za-z0-9_+-]*)\s*$/;
const RESPONSE_LINE = /^Response:\s*`(\d{3})`\s*$/;
const TIMESTAMP = /^\d{4}-\d{2}-\d{2}T\d{2}:\d{2}:\d{2}\.\d{3}Z$/;
const DATE = /^\d{4}-\d{2}-\d{2}$/;

/**
 * Parses the markdown text. Returns { examples, errors }: each example is
 * { line, heading, command, method, route, status, json, jsonText, checks, saves, name }
 * (line: 1-based line of the sh fence; route: the path with ids replaced by {id}).
 */
export function parseDoc(text) {
  const lines = text.split('\n');
  const examples = [];
  const errors = [];
  let heading = '(no heading)';
  let pending = [];          // annotations seen before the next example
  let current = null;        // example waiting for its Response line / json block
  let state = 'idle';        // idle | await-response | await-json

  const err = (lineNo, msg) => errors.push(`docs/api.md:${lineNo}: ${msg}`);
  const finish = () => {
    examples.push(current);
    current = null;
    state = 'idle';
  };
  const readFence = (start, fence) => {
    // returns { body, end } where end is the index of the closing fence line
    const body = [];
    for (let j = start + 1; j < lines.length; j++) {
      if (new RegExp(`^${fence}\`*\\s*$`).test(lines[j])) return { body: body.join('\n'), end: j };
      body.push(lines[j]);
    }
    err(start + 1, 'unclosed code fence');
    return { body: body.join('\n'), end: lines.length };
  };

  for (let i = 0; i < lines.length; i++) {
    const line = lines[i];
    const lineNo = i + 1;

    // HTML comments (possibly spanning lines)
    if (/^\s*<!--/.test(line)) {
      let textOf = line;
      let j = i;
      while (!textOf.includes('-->') && j + 1 < lines.length) textOf += '\n' + lines[++j];
      const inner = textOf.replace(/^\s*<!--/, '').replace(/-->\s*$/, '').trim();
      const m = inner.match(/^(check|save):\s*([\s\S]*)$/);
      if (m) {
        try {
          const items = m[1] === 'check' ? parseChecks(m[2]) : parseSaves(m[2]);
          const ann = { kind: m[1], items, line: lineNo };
          if (current) (m[1] === 'check' ? current.checks : current.saves).push(...items);
          else pending.push(ann);
        } catch (e) {
          err(lineNo, `bad ${m[1]} comment: ${e.message}`);
        }
      }
      i = j;
      continue;
    }

    const fm = line.match(FENCE_OPEN);
    if (fm) {
      const lang = fm[2];
      const { body, end } = readFence(i, fm[1]);
      if (lang === 'sh') {
        if (current) err(current.line, 'example has no "Response: `NNN`" line before the next example');
        current = {
          line: lineNo, heading, command: body, status: null, json: undefined, jsonText: null,
          checks: [], saves: [],
        };
        for (const ann of pending) (ann.kind === 'check' ? current.checks : current.saves).push(...ann.items);
        pending = [];
        const curls = (body.match(/(^|[\s;&|(])curl\s/g) || []).length;
        if (curls !== 1) err(lineNo, `an sh example must contain exactly one curl command (found ${curls})`);
        const req = requestOf(body);
        if (!req) err(lineNo, 'cannot find the URL ("$CW/api/v1/...") in the curl command');
        else Object.assign(current, req);
        state = 'await-response';
      } else if (state === 'await-json' && lang === 'json') {
        current.jsonText = body;
        try { current.json = JSON.parse(body); } catch (e) { err(lineNo, `documented response is not valid JSON: ${e.message}`); }
        finish();
      } else if (state !== 'idle') {
        err(lineNo, state === 'await-json'
          ? `expected a \`\`\`json block with the documented response (example at line ${current.line})`
          : `expected "Response: \`NNN\`" after the example at line ${current.line}`);
        current = null;
        state = 'idle';
      }
      i = end;
      continue;
    }

    if (/^\s*$/.test(line)) continue;

    const rm = line.match(RESPONSE_LINE);
    if (state === 'await-response' && rm) {
      current.status = Number(rm[1]);
      if (current.status === 204) finish();
      else state = 'await-json';
      continue;
    }
    if (state !== 'idle') {
      err(lineNo, state === 'await-json'
        ? `expected a \`\`\`json block with the documented response (example at line ${current.line})`
        : `expected "Response: \`NNN\`" right after the example at line ${current.line}`);
      current = null;
      state = 'idle';
    }
    if (rm) err(lineNo, 'a Response line without an example before it');

    const hm = line.match(/^#{1,6}\s+(.*?)\s*#*\s*$/);
    if (hm) {
      if (pending.length) err(pending[0].line, 'check/save comment not followed by an example in its section');
      pending = [];
      heading = hm[1];
    }
  }
  if (current) err(current.line, 'example at the end of the file has no complete response');
  if (pending.length) err(pending[0].line, 'check/save comment not followed by an example');

  // names for the subtests: heading, position under it, request and status
  const byHeading = new Map();
  for (const ex of examples) byHeading.set(ex.heading, (byHeading.get(ex.heading) || 0) + 1);
  const seen = new Map();
  for (const ex of examples) {
    const n = (seen.get(ex.heading) || 0) + 1;
    seen.set(ex.heading, n);
    const total = byHeading.get(ex.heading);
    ex.name = `${ex.heading}${total > 1 ? ` [${n}/${total}]` : ''}: ${ex.method} ${ex.route} -> ${ex.status} (docs/api.md:${ex.line})`;
  }
  for (const ex of examples) {
    if (ex.status >= 400 && !ex.checks.some((c) => c.path === '.error.code')) {
      err(ex.line, 'an error example must check .error.code');
    }
  }
  return { examples, errors };
}

/** Method and route template of a curl command: { method, route } or null. */
export function requestOf(command) {
  const flat = command.replace(/\\\n/g, ' ');
  const url = flat.match(/["']?\$\{?CW\}?(\/[^"'\s?]*)/);
  if (!url) return null;
  let method = null;
  const x = flat.match(/(?:^|\s)(?:-X|--request)\s*['"]?([A-Z]+)/);
  if (x) method = x[1];
  else if (/(?:^|\s)(?:-G|--get)(?:\s|$)/.test(flat)) method = 'GET';
  else if (/(?:^|\s)(?:-d|--data(?:-raw|-binary|-urlencode)?|--json|-F|--form)(?:\s|=)/.test(flat)) method = 'POST';
  else method = 'GET';
  // Ids (a number or a saved variable) become {id}; the segment after "maps" is a map name: {name}.
  const route = url[1]
    .split('/')
    .map((seg, i, all) => (all[i - 1] === 'maps' ? '{name}' : /^(\$\{?[A-Za-z_][A-Za-z0-9_]*\}?|\d+)$/.test(seg) ? '{id}' : seg))
    .join('/');
  return { method, route };
}

// ---- the check / save mini-language ----------------------------------------------------------------

/** Splits at commas that are outside strings and brackets. */
function splitTopLevel(s) {
  const parts = [];
  let depth = 0, inStr = false, cur = '';
  for (let i = 0; i < s.length; i++) {
    const c = s[i];
    if (inStr) {
      cur += c;
      if (c === '\\') { cur += s[++i] ?? ''; continue; }
      if (c === '"') inStr = false;
      continue;
    }
    if (c === '"') inStr = true;
    else if (c === '{' || c === '[') depth++;
    else if (c === '}' || c === ']') depth--;
    if (c === ',' && depth === 0) { parts.push(cur); cur = ''; continue; }
    cur += c;
  }
  if (inStr || depth !== 0) throw new Error(`unbalanced quotes or brackets in ${JSON.stringify(s)}`);
  if (cur.trim()) parts.push(cur);
  return parts.map((p) => p.trim()).filter(Boolean);
}

/** Parses a path: ".a.b[0][]" or "@header-name". Returns { text, header?, segs }. */
export function parsePath(text) {
  if (/^@[A-Za-z0-9-]+$/.test(text)) return { text, header: text.slice(1).toLowerCase(), segs: [] };
  if (!text.startsWith('.')) throw new Error(`path must start with "." or "@": ${text}`);
  const segs = [];
  const re = /\.([A-Za-z_][A-Za-z0-9_]*)|\.?\[(\d*)\]|^\.$/y;
  let pos = 0;
  while (pos < text.length) {
    re.lastIndex = pos;
    const m = re.exec(text);
    if (!m) throw new Error(`bad path ${text} at ${JSON.stringify(text.slice(pos))}`);
    if (m[1] !== undefined) segs.push({ key: m[1] });
    else if (m[2] !== undefined) segs.push(m[2] === '' ? { all: true } : { index: Number(m[2]) });
    pos = re.lastIndex;
  }
  if (segs.filter((s) => s.all).length > 1) throw new Error(`at most one [] per path: ${text}`);
  return { text, segs };
}

export function parseChecks(s) {
  return splitTopLevel(s).map((part) => {
    const m = part.match(/^(\S+)\s+(==|!=|includes)\s+([\s\S]+)$/);
    if (!m) throw new Error(`expected "PATH == VALUE", "PATH != VALUE" or "PATH includes VALUE": ${part}`);
    const p = parsePath(m[1]);
    const value = m[3].trim();
    if (value !== 'absent') {
      // syntax check now (variables are substituted with 0)
      try { JSON.parse(value.replace(/\$[A-Za-z_][A-Za-z0-9_]*/g, '0')); } catch {
        throw new Error(`value is neither a JSON literal nor "absent": ${value}`);
      }
    }
    return { path: m[1], p, op: m[2], value, text: part };
  });
}

export function parseSaves(s) {
  return splitTopLevel(s).map((part) => {
    const m = part.match(/^([A-Za-z_][A-Za-z0-9_]*)\s*=\s*(\S+)$/);
    if (!m) throw new Error(`expected NAME=PATH: ${part}`);
    const p = parsePath(m[2]);
    if (p.segs.some((x) => x.all)) throw new Error(`a save path cannot contain []: ${part}`);
    return { name: m[1], path: m[2], p };
  });
}

const MISSING = Symbol('missing');

function walk(value, segs) {
  let v = value;
  for (const s of segs) {
    if (v === MISSING || v === null || typeof v !== 'object') return MISSING;
    if (s.key !== undefined) v = Array.isArray(v) || !Object.hasOwn(v, s.key) ? MISSING : v[s.key];
    else v = Array.isArray(v) && s.index < v.length ? v[s.index] : MISSING;
  }
  return v;
}

function deepEqual(a, b) {
  if (a === b) return true;
  if (typeof a !== typeof b || a === null || b === null || typeof a !== 'object') return false;
  if (Array.isArray(a) !== Array.isArray(b)) return false;
  if (Array.isArray(a)) return a.length === b.length && a.every((x, i) => deepEqual(x, b[i]));
  const ka = Object.keys(a), kb = Object.keys(b);
  return ka.length === kb.length && ka.every((k) => Object.hasOwn(b, k) && deepEqual(a[k], b[k]));
}

const show = (v) => (v === MISSING ? '(absent)' : JSON.stringify(v));

/** Substitutes $NAME with the JSON of saved variable NAME and parses the literal. */
function resolveValue(text, saved) {
  if (text === 'absent') return MISSING;
  const substituted = text.replace(/\$([A-Za-z_][A-Za-z0-9_]*)/g, (_, name) => {
    if (!Object.hasOwn(saved, name)) throw new Error(`check uses $${name}, which no earlier example saved`);
    return JSON.stringify(saved[name]);
  });
  return JSON.parse(substituted);
}

/** Runs one check against the real response; returns null or a failure message. */
export function runCheck(check, body, headers, saved) {
  const expected = resolveValue(check.value, saved);
  let values;            // the value(s) the path selects
  let forAll = false;
  if (check.p.header) {
    values = [Object.hasOwn(headers, check.p.header) ? headers[check.p.header] : MISSING];
  } else {
    const idx = check.p.segs.findIndex((s) => s.all);
    if (idx < 0) values = [walk(body, check.p.segs)];
    else {
      const arr = walk(body, check.p.segs.slice(0, idx));
      if (!Array.isArray(arr)) return `${check.text}: ${check.p.segs.length ? 'the array before [] is ' + show(arr) : ''}`;
      if (arr.length === 0) return `${check.text}: the array is empty (at least one element is required)`;
      values = arr.map((el) => walk(el, check.p.segs.slice(idx + 1)));
      forAll = true;
    }
  }
  const eq = (v) => (expected === MISSING ? v === MISSING : v !== MISSING && deepEqual(v, expected));
  if (check.op === 'includes') {
    if (forAll) return values.some(eq) ? null : `${check.text}: no element is ${show(expected)}; got ${values.map(show).join(', ')}`;
    const v = values[0];
    if (Array.isArray(v)) return v.some((x) => deepEqual(x, expected)) ? null : `${check.text}: ${show(v)} does not include ${show(expected)}`;
    if (typeof v === 'string' && typeof expected === 'string') return v.includes(expected) ? null : `${check.text}: ${show(v)} does not contain ${show(expected)}`;
    return `${check.text}: ${show(v)} is neither an array nor a string`;
  }
  const want = check.op === '==';
  const bad = values.filter((v) => eq(v) !== want);
  if (!bad.length) return null;
  return forAll
    ? `${check.text}: fails for ${bad.length} of ${values.length} elements, e.g. ${show(bad[0])}`
    : `${check.text}: got ${show(bad[0])}`;
}

const typeOf = (v) => (v === null ? 'null' : Array.isArray(v) ? 'array' : typeof v);

/** Shape check of the real response against the documented one; returns a list of failure messages. */
export function shapeErrors(doc, real, where = '') {
  const at = where || '.';
  if (doc === null) return [];
  if (real === undefined) return [`${at}: missing`];
  const dt = typeOf(doc), rt = typeOf(real);
  if (dt !== rt) return [`${at}: expected ${dt} (documented ${JSON.stringify(doc)}), got ${rt} ${JSON.stringify(real)}`];
  if (dt === 'number' && Number.isInteger(doc) && !Number.isInteger(real)) return [`${at}: expected an integer, got ${real}`];
  if (dt === 'string' && TIMESTAMP.test(doc) && !TIMESTAMP.test(real)) return [`${at}: expected a timestamp like ${doc}, got ${JSON.stringify(real)}`];
  if (dt === 'string' && DATE.test(doc) && !DATE.test(real)) return [`${at}: expected a date like ${doc}, got ${JSON.stringify(real)}`];
  if (dt === 'array') {
    if (!doc.length || !real.length) return [];
    return real.flatMap((el, i) => shapeErrors(doc[0], el, `${where}[${i}]`));
  }
  if (dt === 'object') {
    return Object.keys(doc).flatMap((k) => (Object.hasOwn(real, k)
      ? shapeErrors(doc[k], real[k], `${where}.${k}`)
      : [`${where}.${k}: missing (documented ${JSON.stringify(doc[k])})`]));
  }
  return [];
}

// ---- running an example -------------------------------------------------------------------------

/** Shell-variable form of a saved JSON value. */
const envValue = (v) => (v === null ? '' : typeof v === 'string' ? v : JSON.stringify(v));

function parseHeaders(text) {
  // the last response's headers (curl writes one block per response, e.g. after a 100 Continue)
  const blocks = text.split(/\r?\n\r?\n/).filter((b) => /^HTTP\//.test(b.trim()));
  const last = blocks.length ? blocks[blocks.length - 1].trim() : '';
  const headers = {};
  for (const l of last.split(/\r?\n/).slice(1)) {
    const k = l.indexOf(':');
    if (k > 0) headers[l.slice(0, k).trim().toLowerCase()] = l.slice(k + 1).trim();
  }
  return headers;
}

/**
 * Runs the example's curl command with bash, with `vars` (name -> JSON value) as environment variables.
 * The runner's own curl function adds the flags that capture the status, headers and body.
 * Returns { status, bodyText, headers, stderr, exitCode }.
 */
export function execExample(ex, vars, { timeoutMs = 60000, docVariables = new Set() } = {}) {
  const dir = mkdtempSync(path.join(tmpdir(), 'cw-doc-example-'));
  try {
    const bodyFile = path.join(dir, 'body');
    const headerFile = path.join(dir, 'headers');
    const script = [
      'set -u',
      // -q must come first: ignore any ~/.curlrc. Our flags come last so that they win.
      'curl() { command curl -q "$@" --max-time 30 --silent --show-error '
        + '--output "$CW_DOC_BODY" --dump-header "$CW_DOC_HEADERS" --write-out "%{http_code}"; }',
      ex.command,
    ].join('\n');
    // The caller's environment, without proxies (the server is on loopback) and without any variable the
    // doc sets itself (so that a value left in the caller's shell cannot hide a missing save).
    const env = {};
    for (const [k, v] of Object.entries(process.env)) {
      if (/^(https?|all|no)_proxy$/i.test(k) || docVariables.has(k) || k.startsWith('CUFFWATCH_')) continue;
      env[k] = v;
    }
    Object.assign(env, { CW_DOC_BODY: bodyFile, CW_DOC_HEADERS: headerFile });
    for (const [k, v] of Object.entries(vars)) env[k] = envValue(v);
    const r = spawnSync('bash', ['-c', script], { env, encoding: 'utf8', timeout: timeoutMs });
    const bodyText = existsSync(bodyFile) ? readFileSync(bodyFile, 'utf8') : '';
    const headers = existsSync(headerFile) ? parseHeaders(readFileSync(headerFile, 'utf8')) : {};
    const out = (r.stdout || '').trim();
    const status = /^\d{3}$/.test(out.slice(-3)) ? Number(out.slice(-3)) : null;
    return { status, bodyText, headers, stderr: (r.stderr || '') + (r.error ? String(r.error) : ''), exitCode: r.status };
  } finally {
    rmSync(dir, { recursive: true, force: true });
  }
}

/**
 * Runs an example and verifies it; on success applies its saves to `vars`. Throws an Error whose message
 * shows the example, the expected and the actual response.
 */
export function runExample(ex, vars, { docVariables } = {}) {
  const r = execExample(ex, vars, { docVariables });
  const problems = [];
  let body;
  if (r.exitCode !== 0 || r.status === null || r.status === 0) {
    problems.push(`curl did not complete (exit ${r.exitCode}): ${r.stderr.trim() || '(no stderr)'}`);
  } else {
    if (r.status !== ex.status) problems.push(`status: expected ${ex.status}, got ${r.status}`);
    if (ex.status === 204) {
      if (r.bodyText.length) problems.push(`expected an empty body with 204, got ${JSON.stringify(r.bodyText.slice(0, 200))}`);
    } else {
      try { body = JSON.parse(r.bodyText); } catch {
        problems.push(`the response body is not JSON: ${JSON.stringify(r.bodyText.slice(0, 500))}`);
      }
      if (body !== undefined && r.status === ex.status) {
        for (const e of shapeErrors(ex.json, body)) problems.push(`shape: ${e}`);
        for (const c of ex.checks) {
          let msg;
          try { msg = runCheck(c, body, r.headers, vars); } catch (e) { msg = `${c.text}: ${e.message}`; }
          if (msg) problems.push(`check: ${msg}`);
        }
      }
    }
    if (!problems.length) {
      for (const s of ex.saves) {
        const v = s.p.header ? r.headers[s.p.header] : walk(body, s.p.segs);
        if (v === undefined || v === MISSING) problems.push(`save ${s.name}=${s.path}: not in the response`);
        else vars[s.name] = v;
      }
    }
  }
  if (problems.length) {
    const actualHeaders = Object.entries(r.headers).map(([k, v]) => `${k}: ${v}`).join('\n');
    throw new Error([
      `docs/api.md:${ex.line} (${ex.heading}) failed:`,
      ...problems.map((p) => `  - ${p}`),
      '',
      'example:',
      ex.command.replace(/^/gm, '  '),
      '',
      `expected: ${ex.status}${ex.jsonText !== null ? '\n' + ex.jsonText.replace(/^/gm, '  ') : ''}`,
      ...(ex.checks.length ? [`checks: ${ex.checks.map((c) => c.text).join(', ')}`] : []),
      '',
      `actual: ${r.status ?? '(none)'}`,
      ...(actualHeaders ? [actualHeaders.replace(/^/gm, '  ')] : []),
      r.bodyText ? prettyBody(r.bodyText).replace(/^/gm, '  ') : '  (empty body)',
    ].join('\n'));
  }
  return { status: r.status, body };
}

function prettyBody(text) {
  try { return JSON.stringify(JSON.parse(text), null, 2); } catch { return text.slice(0, 2000); }
}

/** Every variable name the doc uses: the runner's own (CW, ADMIN_PASSWORD) and those its examples save. */
export function docVariableNames(examples) {
  return new Set(['CW', 'ADMIN_PASSWORD', ...examples.flatMap((e) => e.saves.map((s) => s.name))]);
}

/** The (method, route) pairs of CONTRACT_ENDPOINTS with no 2xx example in the parsed doc. */
export function uncoveredEndpoints(examples) {
  const ok = new Set(examples.filter((e) => e.status >= 200 && e.status < 300).map((e) => `${e.method} ${e.route}`));
  return CONTRACT_ENDPOINTS.filter(([m, p]) => !ok.has(`${m} ${p}`));
}
