// Connection-level limits on the real server: the connection cap, the read timeout, and oversized headers.
import { test, after } from 'node:test';
import assert from 'node:assert/strict';
import net from 'node:net';
import { startServer } from '../support/server.mjs';

const servers = [];
after(async () => { for (const s of servers) await s.stop(); });

/** Opens a raw TCP connection; resolves with everything the server sends until it closes (or `ms` pass). */
function rawExchange(port, payload, ms = 5000) {
  return new Promise((resolve, reject) => {
    const sock = net.connect(port, '127.0.0.1');
    let data = '';
    const timer = setTimeout(() => { sock.destroy(); resolve({ data, closed: false }); }, ms);
    sock.on('connect', () => { if (payload) sock.write(payload); });
    sock.on('data', (d) => { data += d; });
    sock.on('close', () => { clearTimeout(timer); resolve({ data, closed: true }); });
    sock.on('error', (e) => { clearTimeout(timer); if (data) resolve({ data, closed: true }); else reject(e); });
  });
}

test('connections beyond server.max_connections get a 503 JSON answer, and capacity comes back when they close', async () => {
  const s = await startServer({ env: { CUFFWATCH_SERVER_MAX_CONNECTIONS: '2' }, args: ['--no-demo'] });
  servers.push(s);
  const held = [];
  for (let i = 0; i < 2; i++) {
    const sock = net.connect(s.port, '127.0.0.1');
    await new Promise((r) => sock.on('connect', r));
    held.push(sock);
  }
  await new Promise((r) => setTimeout(r, 100));
  const third = await rawExchange(s.port, 'GET /api/v1/health HTTP/1.1\r\nHost: x\r\n\r\n');
  assert.match(third.data, /^HTTP\/1\.1 503/);
  assert.match(third.data, /"code":"unavailable"/);
  assert.match(third.data, /Content-Security-Policy:/i);
  for (const sock of held) sock.destroy();
  await new Promise((r) => setTimeout(r, 200));
  const res = await fetch(`${s.base}/api/v1/health`);
  assert.equal(res.status, 200);
});

test('a request that is not finished within server.read_timeout_seconds is dropped, and the server keeps serving', async () => {
  const s = await startServer({ env: { CUFFWATCH_SERVER_READ_TIMEOUT_SECONDS: '1' }, args: ['--no-demo'] });
  servers.push(s);
  const t0 = Date.now();
  const r = await rawExchange(s.port, 'GET /api/v1/health HTTP/1.1\r\nHost: x\r\n', 5000);  // headers never end
  const elapsed = Date.now() - t0;
  assert.equal(r.closed, true, 'the server closed the connection');
  assert.equal(r.data, '', 'no response is written to a client too slow to send its request');
  assert.ok(elapsed >= 900 && elapsed < 4000, `closed after ${elapsed} ms`);
  assert.equal((await fetch(`${s.base}/api/v1/health`)).status, 200);
  // An idle keep-alive connection that sends nothing is closed quietly.
  const idle = await rawExchange(s.port, '', 5000);
  assert.equal(idle.closed, true);
  assert.equal(idle.data, '');
});

test('headers larger than server.header_limit_bytes get 431 JSON', async () => {
  const s = await startServer({ args: ['--no-demo'] });
  servers.push(s);
  const big = 'x'.repeat(20000);
  const r = await rawExchange(s.port, `GET /api/v1/health HTTP/1.1\r\nHost: x\r\nX-Big: ${big}\r\n\r\n`);
  assert.match(r.data, /^HTTP\/1\.1 431/);
  assert.match(r.data, /"code":"headers_too_large"/);
});

test('garbage instead of HTTP gets 400 JSON and the server keeps serving', async () => {
  const s = await startServer({ args: ['--no-demo'] });
  servers.push(s);
  const r = await rawExchange(s.port, '\x16\x03\x01 this is not http\r\n\r\n');
  assert.match(r.data, /^HTTP\/1\.1 400/);
  assert.match(r.data, /"code":"malformed_request"/);
  assert.equal((await fetch(`${s.base}/api/v1/health`)).status, 200);
});
