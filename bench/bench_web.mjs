// The web viewer's cost on this machine: bytes and time to the first full
// view of a simulated map, and frames per second with the point budget,
// against the peer of downloading the same map (LAS 1.4, and the standard
// 3D Tiles export as a zip). Server (waymarkd on 127.0.0.1) and browser
// (headless Debian chromium, software rendering: --disable-gpu) share the
// machine. Prints one JSON object; records every setting and seed. The map
// is built in-process and served by a fresh waymarkd.
//   node bench/bench_web.mjs --cli build/client/waymark --waymarkd build/server/waymarkd
//     --dist build/web/dist --modules build/web/node_modules --las-check tests/tools/las_check.py
//     [--sensor vlp16] [--length-m 300] [--seed 5] [--budgets 3000000,50000]
import { join } from 'node:path';
import { pathToFileURL } from 'node:url';
import { mkdtempSync } from 'node:fs';
import { Fixture, parseArgs, waitFor } from '../tests/web/fixture.mjs';

const args = parseArgs(process.argv.slice(2));
const settings = {
  argv: process.argv.slice(2),
  scene: 'urban',
  sensor: args.sensor || 'vlp16',
  trajectory: 'loop',
  length_m: Number(args['length-m'] || 300),
  seed: Number(args.seed || 5),
  viewport: [1280, 720],
  chromium_flags: ['--headless', '--no-sandbox', '--disable-gpu', '--disable-quic', '--no-first-run',
    '--disable-background-networking', '--disable-component-update', '--disable-sync'],
  point_budgets: (args.budgets || '3000000,50000').split(',').map(Number),
  fps_window_s: 5,
};
const { chromium } = await import(pathToFileURL(join(args.modules, 'playwright-core/index.mjs')).href);
const fx = new Fixture(args);
const MAP = 'bench';

// The map is built in-process (`waymark map build`, the same MapBuilder the
// server runs) and given to the bench's tenant, then served: the bench
// measures the viewer, not ingestion.
async function buildMap() {
  const drive = join(fx.work, 'drive');
  const { execFileSync } = await import('node:child_process');
  const run = (argv) => execFileSync(args.cli, argv, { stdio: ['ignore', 'pipe', 'inherit'], encoding: 'utf8' });
  run(['simulate', '--scene', settings.scene, '--sensor', settings.sensor, '--trajectory', settings.trajectory,
    '--length-m', String(settings.length_m), '--seed', String(settings.seed), '--out', drive, '--json']);
  const t = Date.now();
  const built = JSON.parse(run(['map', 'build', drive, '--store', fx.store, '--map', MAP, '--json']));
  const buildSeconds = (Date.now() - t) / 1000;
  fx.key('bench', 'read');  // makes the tenant
  run(['admin', 'grant-map', '--store', fx.store, '--map', MAP, '--tenant', 'bench', '--json']);
  await fx.start();
  return { keyframes_built: built.keyframes, loops: built.loops, build_s: buildSeconds };
}

async function settled(key) {
  let last = -1;
  return waitFor('the map to settle', async () => {
    const r = await fetch(`${fx.base}/api/v1/maps/${MAP}`, { headers: { Authorization: `Bearer ${key}` } });
    const d = await r.json();
    const done = d.version === last && d.tiles.count > 0;
    last = d.version;
    return done && d;
  }, 300000, 2000);
}

async function peerBytes(key, query) {
  const r = await fetch(`${fx.base}/api/v1/maps/${MAP}/export?${query}`, { headers: { Authorization: `Bearer ${key}` } });
  return (await r.arrayBuffer()).byteLength;
}

async function firstFullView(page, key) {
  const bytes = { tiles: 0, tileset_and_api: 0, viewer_assets: 0 };
  let tilesFetched = 0;
  page.on('requestfinished', async (request) => {
    const sizes = await request.sizes();
    const n = sizes.responseBodySize + sizes.responseHeadersSize;
    const url = request.url();
    if (url.includes('.drc')) { bytes.tiles += n; ++tilesFetched; }
    else if (url.includes('/api/')) bytes.tileset_and_api += n;
    else bytes.viewer_assets += n;
  });
  await page.goto(`${fx.base}/`);
  await page.fill('#key-input', key);
  const t0 = Date.now();
  await page.click('#key-form button[type=submit]');
  let stableSince = null;
  let last = -1;
  // Full: nothing left to download and the drawn count unchanged for 1 s.
  await waitFor('the first full view', async () => {
    const s = await page.evaluate(() => ({ p: window.waymark.pointsDrawn,
      done: Boolean(window.waymark.tiles) && window.waymark.tiles.loadProgress === 1 }));
    if (!s.done || s.p === 0 || s.p !== last) { last = s.p; stableSince = null; return false; }
    stableSince = stableSince || Date.now();
    return Date.now() - stableSince >= 1000;
  }, 300000, 100);
  const ms = stableSince - t0;
  await page.waitForTimeout(500);
  return { ms, bytes, tiles_fetched: tilesFetched, bytes_total: bytes.tiles + bytes.tileset_and_api + bytes.viewer_assets };
}

async function fpsWithBudget(page, budget) {
  await page.fill('#budget-input', String(budget));
  await page.waitForTimeout(3000);  // the error target follows the budget
  // Orbit steadily so every frame is a new view.
  await page.evaluate(() => { window.__spin = setInterval(() => window.dispatchEvent(new KeyboardEvent('keydown', { key: 'd' })), 50); });
  const start = await page.evaluate(() => performance.now());
  const frames0 = await page.evaluate(() => new Promise((r) => { let n = 0; const t = performance.now();
    const f = () => { ++n; if (performance.now() - t < 5000) requestAnimationFrame(f); else r(n); }; requestAnimationFrame(f); }));
  const end = await page.evaluate(() => performance.now());
  await page.evaluate(() => { clearInterval(window.__spin); window.dispatchEvent(new KeyboardEvent('keyup', { key: 'd' })); });
  const drawn = await page.evaluate(() => window.waymark.pointsDrawn);
  return { budget, fps: (frames0 * 1000) / (end - start), points_drawn: drawn };
}

let browser = null;
try {
  const built = await buildMap();
  const reader = fx.key('bench', 'read');
  const details = await settled(reader);
  browser = await chromium.launchPersistentContext(mkdtempSync(join(fx.work, 'chromium-')), {
    executablePath: '/usr/bin/chromium', args: settings.chromium_flags, viewport: { width: 1280, height: 720 } });
  const page = browser.pages()[0] || await browser.newPage();
  const view = await firstFullView(page, reader);
  const fps = [];
  for (const budget of settings.point_budgets) fps.push(await fpsWithBudget(page, budget));
  const peer = {
    las14_bytes: await peerBytes(reader, 'format=las'),
    las12_bytes: await peerBytes(reader, 'format=las&version=1.2'),
    pnts_3dtiles_zip_bytes: await peerBytes(reader, 'format=3dtiles'),
  };
  console.log(JSON.stringify({
    bench: 'web_viewer',
    settings,
    chromium: browser.browser() ? browser.browser().version() : null,
    map: { name: MAP, ...built, sessions: details.sessions.length, keyframes: details.keyframes,
      tiles: details.tiles.count, points: details.tiles.points, tile_bytes: details.tiles.bytes },
    first_full_view: view,
    fps,
    peer,
  }, null, 1));
} finally {
  if (browser) await browser.close();
  await fx.stop();
}
