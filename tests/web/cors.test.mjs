// CORS on waymarkd's HTTP API against real servers on 127.0.0.1: without
// --http-cors-origin no answer carries a CORS header (preflight or not);
// with it, the configured origin gets the preflight's methods and headers
// and the answers' allow-origin, and any other origin gets none of them.
//   node cors.test.mjs --cli waymark --waymarkd waymarkd --dist DIR --modules DIR
//        --las-check las_check.py
import assert from 'node:assert/strict';
import { Fixture, parseArgs } from './fixture.mjs';

const ALLOWED = 'https://maps.allowed.example';
const DENIED = 'https://elsewhere.example';
const CORS_HEADERS = ['access-control-allow-origin', 'access-control-allow-methods',
  'access-control-allow-headers', 'access-control-expose-headers', 'access-control-max-age'];

const args = parseArgs(process.argv.slice(2));

function corsHeadersOf(response) {
  return Object.fromEntries(CORS_HEADERS.map((h) => [h, response.headers.get(h)]).filter(([, v]) => v !== null));
}

// What a browser sends before a cross-origin GET with an Authorization header.
function preflight(fx, origin) {
  return fetch(`${fx.base}/api/v1/maps`, {
    method: 'OPTIONS',
    headers: { Origin: origin, 'Access-Control-Request-Method': 'GET',
      'Access-Control-Request-Headers': 'authorization' },
  });
}

function get(fx, origin, key) {
  return fetch(`${fx.base}/api/v1/maps`, { headers: { Origin: origin, Authorization: `Bearer ${key}` } });
}

async function withServer(extra, body) {
  const fx = new Fixture(args);
  try {
    const key = fx.key('acme', 'read');
    await fx.start(extra);
    await body(fx, key);
  } finally {
    await fx.stop();
  }
}

const results = {};
try {
  await withServer([], async (fx, key) => {
    for (const origin of [ALLOWED, DENIED]) {
      const pre = await preflight(fx, origin);
      assert.deepEqual(corsHeadersOf(pre), {}, `unconfigured preflight from ${origin}`);
      const answer = await get(fx, origin, key);
      assert.equal(answer.status, 200);
      assert.deepEqual(corsHeadersOf(answer), {}, `unconfigured GET from ${origin}`);
    }
    results.unconfigured = 'no CORS headers';
  });

  await withServer(['--http-cors-origin', ALLOWED], async (fx, key) => {
    const pre = await preflight(fx, ALLOWED);
    assert.equal(pre.status, 204);
    const headers = corsHeadersOf(pre);
    assert.equal(headers['access-control-allow-origin'], ALLOWED);
    assert.match(headers['access-control-allow-methods'] || '', /\bGET\b/);
    assert.match(headers['access-control-allow-headers'] || '', /\bAuthorization\b/i);
    assert.ok(Number(headers['access-control-max-age']) > 0, 'the preflight may be cached');
    assert.match(pre.headers.get('vary') || '', /Origin/);

    const answer = await get(fx, ALLOWED, key);
    assert.equal(answer.status, 200);
    assert.equal(answer.headers.get('access-control-allow-origin'), ALLOWED);
    assert.match(answer.headers.get('access-control-expose-headers') || '', /ETag/);
    assert.match(answer.headers.get('vary') || '', /Origin/);
    // An error answer still lets the allowed page read why.
    const refused = await fetch(`${fx.base}/api/v1/maps`, { headers: { Origin: ALLOWED } });
    assert.equal(refused.status, 401);
    assert.equal(refused.headers.get('access-control-allow-origin'), ALLOWED);

    const denied = await preflight(fx, DENIED);
    assert.deepEqual(corsHeadersOf(denied), {}, 'preflight from another origin');
    const deniedGet = await get(fx, DENIED, key);
    assert.deepEqual(corsHeadersOf(deniedGet), {}, 'GET from another origin');
    // A cache between must not hand the allowed origin's answer to another.
    assert.match(deniedGet.headers.get('vary') || '', /Origin/);
    results.configured = { allowed: headers, denied: 'no CORS headers' };
  });
  console.log(JSON.stringify({ ok: true, ...results }, null, 1));
} catch (error) {
  console.error(`FAILED: ${error.stack || error}`);
  process.exitCode = 1;
}
