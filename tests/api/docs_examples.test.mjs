// Runs every curl example of docs/api.md, in document order, against a freshly started real server, and
// checks each documented status, response shape and `check:` comment (conventions: docs/api.md, "How the
// examples are checked"). Also checks that the doc has a successful example for every endpoint of the
// API reference (the endpoint list in doc_examples.mjs).
import { describe, test, before, after } from 'node:test';
import assert from 'node:assert/strict';
import { readFileSync, mkdirSync, writeFileSync } from 'node:fs';
import path from 'node:path';
import { startServer, repoRoot, artifactsDir } from '../support/server.mjs';
import { parseDoc, runExample, uncoveredEndpoints, docVariableNames, CONTRACT_ENDPOINTS } from './doc_examples.mjs';

const docPath = path.join(repoRoot, 'docs', 'api.md');
const { examples, errors } = parseDoc(readFileSync(docPath, 'utf8'));
const docVariables = docVariableNames(examples);

describe('docs/api.md is well-formed', () => {
  test('every example has a curl command, a Response line and (unless 204) a JSON response', () => {
    assert.ok(examples.length > 0, 'no examples found in docs/api.md');
    assert.deepEqual(errors, [], `docs/api.md has malformed examples:\n${errors.join('\n')}`);
  });

  test('every endpoint of the contract has a successful (2xx) example', () => {
    const missing = uncoveredEndpoints(examples);
    assert.deepEqual(missing.map(([m, p]) => `${m} ${p}`), [],
      `endpoints without a 2xx example in docs/api.md:\n${missing.map(([m, p]) => `  ${m} ${p}`).join('\n')}`);
  });

  test('every example calls an endpoint of the contract', () => {
    const known = new Set(CONTRACT_ENDPOINTS.map(([m, p]) => `${m} ${p}`));
    const unknown = examples.filter((e) => e.method && !known.has(`${e.method} ${e.route}`))
      // a documented 405 is expected to use a method the contract does not have
      .filter((e) => e.status !== 405);
    assert.deepEqual(unknown.map((e) => `docs/api.md:${e.line}: ${e.method} ${e.route}`), []);
  });
});

describe('docs/api.md examples against a live server', () => {
  let server;
  let failed = false;
  const vars = {};

  before(async () => {
    server = await startServer();
    vars.CW = server.base;
    vars.ADMIN_PASSWORD = server.adminPassword;
  });

  after(async () => {
    if (!server) return;
    if (failed) {
      try {
        mkdirSync(artifactsDir, { recursive: true });
        writeFileSync(path.join(artifactsDir, 'api.docs_examples.server.log'),
          `--- stdout ---\n${server.stdout()}\n--- stderr ---\n${server.stderr()}\n`);
      } catch { /* best effort */ }
    }
    await server.stop();
  });

  for (const ex of examples) {
    test(ex.name, () => {
      try {
        runExample(ex, vars, { docVariables });
      } catch (e) {
        failed = true;
        throw e;
      }
    });
  }
});
