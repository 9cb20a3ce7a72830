// The web viewer and the HTTP API against a real waymarkd on 127.0.0.1
// holding a simulated map streamed through the client, in headless Debian
// chromium driven by playwright-core. Fails on any console error.
//   node viewer.test.mjs --cli waymark --waymarkd waymarkd --dist DIR --modules DIR
//        --las-check las_check.py [--artifacts DIR]
// Exit 77 (skipped) when /usr/bin/chromium is absent.
import assert from 'node:assert/strict';
import { execFileSync } from 'node:child_process';
import { existsSync, mkdirSync, mkdtempSync, writeFileSync } from 'node:fs';
import { tmpdir } from 'node:os';
import { join } from 'node:path';
import { pathToFileURL } from 'node:url';
import { Fixture, parseArgs, waitFor } from './fixture.mjs';
import { countForeground, decodePng, foregroundPixels } from './png_pixels.mjs';

const CHROMIUM = '/usr/bin/chromium';
const BACKGROUND = [0x0d, 0x11, 0x17];  // the viewer's clear colour
const MAP = 'site';

const args = parseArgs(process.argv.slice(2));
if (!existsSync(CHROMIUM)) {
  console.log('skipped: no /usr/bin/chromium (scripts/install-deps.sh installs it)');
  process.exit(77);
}
const { chromium } = await import(pathToFileURL(join(args.modules, 'playwright-core/index.mjs')).href);
const artifacts = args.artifacts || mkdtempSync(join(tmpdir(), 'waymark-web-artifacts-'));
mkdirSync(artifacts, { recursive: true });

const fx = new Fixture(args);
const figures = {};
let browser = null;

function request(path, key, headers = {}) {
  const auth = key ? { Authorization: `Bearer ${key}` } : {};
  return fetch(fx.base + path, { headers: { ...auth, ...headers } });
}

async function json(path, key) {
  const r = await request(path, key);
  assert.equal(r.status, 200, `${path}: ${r.status} ${await r.clone().text()}`);
  return r.json();
}

function lasCheck(file) {
  return JSON.parse(execFileSync('/usr/bin/python3', [args['las-check'], file], { encoding: 'utf8' }));
}

// The map once re-tiling has settled: the same version twice, 1.5 s apart.
async function settledMap(key) {
  let last = -1;
  return waitFor('the map to settle', async () => {
    const details = await json(`/api/v1/maps/${MAP}`, key);
    const settled = details.version === last && details.tiles.count > 0;
    last = details.version;
    return settled && details;
  }, 120000, 1500);
}

async function expectRefused(path, key, status) {
  const r = await request(path, key);
  assert.equal(r.status, status, `${path} with ${key ? 'that key' : 'no key'}: ${r.status}`);
  const body = await r.json();
  assert.equal(body.error.status, status);
  assert.ok(body.error.message.length > 10, `${path}: a message that says what to fix`);
}

async function checkRefusals(reader, stranger, tile) {
  const paths = ['/api/v1/maps', `/api/v1/maps/${MAP}`, `/api/v1/maps/${MAP}/trajectories`,
    `/api/v1/maps/${MAP}/tiles`, `/api/v1/maps/${MAP}/tiles/${tile.name}.drc`,
    `/api/v1/maps/${MAP}/tileset.json`, `/api/v1/maps/${MAP}/3dtiles/tileset.json`,
    `/api/v1/maps/${MAP}/export?format=las`, `/api/v1/maps/${MAP}/export-link?format=las`];
  const forged = `wmk_${'0'.repeat(16)}_${'0'.repeat(64)}`;
  for (const path of paths) {
    await expectRefused(path, null, 401);
    await expectRefused(path, forged, 401);
    // Another tenant's key does not learn that the map exists.
    if (path !== '/api/v1/maps') await expectRefused(path, stranger, 404);
  }
  assert.deepEqual((await json('/api/v1/maps', stranger)).maps, []);
  await expectRefused(`/api/v1/maps/${MAP}/export?format=xyz`, reader, 400);
  await expectRefused(`/api/v1/maps/${MAP}/export?format=las&version=1.3`, reader, 400);
  await expectRefused(`/api/v1/maps/${MAP}/export?frame=utm`, reader, 409);
  await expectRefused(`/api/v1/maps/${MAP}/tiles/L0_999999_0_0.drc`, reader, 400);
  await expectRefused(`/api/v1/maps/${MAP}/tiles?since=-1`, reader, 400);
  await expectRefused('/api/v1/nothing-here', reader, 404);
  const post = await fetch(`${fx.base}/api/v1/maps`, { method: 'POST', body: '{}', headers: { Authorization: `Bearer ${reader}` } });
  assert.equal(post.status, 405);
  const big = await fetch(`${fx.base}/api/v1/maps`, { method: 'POST', body: 'x'.repeat(100000) });
  assert.equal(big.status, 413);
  // CORS is off unless configured: no header lets another origin read answers.
  const cross = await request('/api/v1/maps', reader, { Origin: 'http://elsewhere.example' });
  assert.equal(cross.headers.get('access-control-allow-origin'), null);
}

async function checkCaching(reader, tile) {
  const path = `/api/v1/maps/${MAP}/tiles/${tile.name}.drc?v=${tile.version}`;
  const first = await request(path, reader);
  assert.equal(first.status, 200);
  const etag = first.headers.get('etag');
  assert.equal(etag, `"tile-${tile.version}"`);
  assert.match(first.headers.get('cache-control'), /immutable/);
  const bytes = Buffer.from(await first.arrayBuffer());
  assert.equal(bytes.length, tile.bytes);
  assert.equal(bytes.toString('ascii', 0, 5), 'DRACO');
  const again = await request(path, reader, { 'If-None-Match': etag });
  assert.equal(again.status, 304);
  const stale = await request(`/api/v1/maps/${MAP}/tiles/${tile.name}.drc`, reader, { 'If-None-Match': '"tile-0"' });
  assert.equal(stale.status, 200);
  assert.match(stale.headers.get('cache-control'), /no-cache/);
}

async function checkStandardTileset(reader) {
  const tileset = await json(`/api/v1/maps/${MAP}/3dtiles/tileset.json`, reader);
  assert.equal(tileset.asset.version, '1.0');
  const uris = [];
  const walk = (node) => {
    if (node.content) uris.push(node.content.uri);
    for (const child of node.children || []) walk(child);
  };
  walk(tileset.root);
  assert.ok(uris.length > 0);
  const r = await request(`/api/v1/maps/${MAP}/3dtiles/${uris[0]}`, reader);
  assert.equal(r.status, 200);
  assert.equal(Buffer.from(await r.arrayBuffer()).toString('ascii', 0, 4), 'pnts');
}

async function signedLink(reader, query) {
  const link = await json(`/api/v1/maps/${MAP}/export-link?${query}`, reader);
  assert.match(link.url, /sig=[0-9a-f]{64}$/);
  return link.url;
}

async function download(url, file) {
  const r = await fetch(fx.base + url);
  assert.equal(r.status, 200, `${url}: ${r.status}`);
  assert.match(r.headers.get('content-disposition'), /^attachment; filename="site\./);
  writeFileSync(file, Buffer.from(await r.arrayBuffer()));
  return Number(r.headers.get('x-waymark-points'));
}

async function checkLinks(reader, points) {
  const url = await signedLink(reader, 'format=las&version=1.2');
  const file = join(artifacts, 'site-1.2.las');
  assert.equal(await download(url, file), points);
  const las = lasCheck(file);
  assert.equal(las.version, '1.2');
  assert.equal(las.points, points, 'LAS 1.2 point count read back by the independent reader');
  // The signature covers the query: another version, or no signature, is refused.
  const tampered = await fetch(fx.base + url.replace('version=1.2', 'version=1.4'));
  assert.equal(tampered.status, 401);
  const unsigned = await fetch(fx.base + url.replace(/&sig=.*$/, ''));
  assert.equal(unsigned.status, 401);
  const ranged = await fetch(fx.base + url, { headers: { Range: 'bytes=0-3' } });
  assert.equal(ranged.status, 206);
  assert.equal(Buffer.from(await ranged.arrayBuffer()).toString('ascii'), 'LASF');
}

function watchConsole(page) {
  const problems = { errors: [], warnings: [], networkChanged: 0 };
  page.on('console', (m) => {
    // A network-level failure the viewer retried (the machine's interfaces
    // changed under chromium): counted; a tile that then failed for good
    // shows in window.waymark.errors and fails the test.
    if (m.type() === 'error' && m.text().includes('net::ERR_NETWORK_CHANGED')) problems.networkChanged++;
    else if (m.type() === 'error') problems.errors.push(m.text());
    if (m.type() === 'warning') problems.warnings.push(m.text());
  });
  page.on('pageerror', (e) => problems.errors.push(`uncaught: ${e.message}`));
  return problems;
}

const viewerState = (page) => page.evaluate(() => {
  const s = window.waymark;
  return { points: s.pointsDrawn, tiles: s.tilesVisible, version: s.mapVersion, fps: s.fps,
    sessions: s.details ? s.details.sessions.length : 0, reloads: s.reloads, firstFullViewMs: s.firstFullViewMs };
});

async function openViewer(reader) {
  // A fresh profile (playwright passes it as --user-data-dir).
  browser = await chromium.launchPersistentContext(mkdtempSync(join(fx.work, 'chromium-')), {
    executablePath: CHROMIUM,
    args: ['--headless', '--no-sandbox', '--disable-gpu', '--disable-quic', '--no-first-run',
      '--disable-background-networking', '--disable-component-update', '--disable-sync'],
    viewport: { width: 1280, height: 720 },
    acceptDownloads: true,
  });
  const page = browser.pages()[0] || await browser.newPage();
  const problems = watchConsole(page);
  await page.goto(fx.base + '/');
  await page.fill('#key-input', reader);
  await page.click('#key-form button[type=submit]');
  await page.waitForSelector('#viewer:not([hidden]) #canvas');
  const stored = await page.evaluate(() => sessionStorage.getItem('waymark.key'));
  assert.equal(stored, reader, 'the key is kept in session storage');
  return { page, problems };
}

async function checkDrawn(page, details) {
  const threshold = Math.max(5000, Math.floor(0.25 * details.tiles.points));
  const state = await waitFor(`more than ${threshold} points drawn`, async () => {
    const s = await viewerState(page);
    return s.points > threshold && s;
  }, 60000);
  figures.points_drawn = state.points;
  figures.map_points = details.tiles.points;
  await page.waitForTimeout(1500);  // a frame rate over a whole second
  figures.fps = (await viewerState(page)).fps;
  const shot = join(artifacts, 'viewer.png');
  await page.screenshot({ path: shot });
  // The map area, right of the side panel and between the help and status bars.
  const clip = { x: 270, y: 80, width: 1000, height: 580 };
  const png = decodePng(await page.screenshot({ clip }));
  const foreground = countForeground(png, BACKGROUND);
  figures.map_pixels = foreground;
  assert.ok(foreground > 0.01 * clip.width * clip.height, `only ${foreground} map pixels in the screenshot`);
  await checkMeasure(page, png, clip);
  await checkLasColours(page, clip);
  return state;
}

// The measure tool (M, then two clicks) on two drawn pixels far apart: a
// distance in metres, positive and within the map.
async function checkMeasure(page, png, clip) {
  const lit = foregroundPixels(png, BACKGROUND);
  const centre = [clip.width / 2, clip.height / 2];
  const near = (p, q) => Math.hypot(p[0] - q[0], p[1] - q[1]);
  const a = lit.reduce((best, p) => (near(p, centre) < near(best, centre) ? p : best));
  const b = lit.reduce((best, p) => (near(p, a) > near(best, a) && near(p, a) < 300 ? p : best), a);
  await page.keyboard.press('m');
  for (const [x, y] of [a, b]) await page.mouse.click(clip.x + x, clip.y + y);
  const metres = await page.evaluate(() => window.waymark.lastMeasure);
  await page.keyboard.press('Escape');
  figures.measured_m = metres;
  figures.measured_px = near(a, b);
  assert.ok(metres > 0.5 && metres < 500, `measured ${metres} m between two map pixels ${near(a, b)} px apart`);
}

// Colour by segmentation: the first drive was streamed with --segment road,
// so its tiles carry LAS codes. In that mode the map shows the legend's
// ground and building colours (seen from above at an angle, a street shows
// both: in the run that set these bounds, 13 % and about half of the lit pixels);
// in height mode the legend is hidden and the ground colour is gone.
async function checkLasColours(page, clip) {
  const classes = await page.evaluate(() => window.waymark.lasClasses);
  const colourOf = (code) => classes.find((c) => c.code === code).rgb;
  const matching = (png, rgb) => png.width * png.height - countForeground(png, rgb, 6);
  const shot = async () => {
    await page.waitForTimeout(400);  // a few frames in the new mode
    return decodePng(await page.screenshot({ clip }));
  };
  await page.selectOption('#colour-select', '5');
  const legend = await page.$$eval('#las-legend li', (items) => items.map((li) => ({
    code: Number(li.dataset.code), text: li.textContent, visible: li.offsetParent !== null })));
  for (const code of [2, 6, 9, 64]) {
    const item = legend.find((l) => l.code === code);
    assert.ok(item && item.visible && item.text.startsWith(`${code} `), `legend entry for LAS ${code}: ${JSON.stringify(item)}`);
  }
  const las = await shot();
  await page.screenshot({ path: join(artifacts, 'viewer-las.png') });
  const lit = countForeground(las, BACKGROUND);
  const ground = matching(las, colourOf(2));
  const building = matching(las, colourOf(6));
  figures.las_view = { lit_pixels: lit, ground_pixels: ground, building_pixels: building };
  assert.ok(ground > 0.05 * lit, `ground colour on ${ground} of ${lit} map pixels`);
  assert.ok(building > 0.05 * lit, `building colour on ${building} of ${lit} map pixels`);
  await page.selectOption('#colour-select', '0');
  const height = await shot();
  assert.equal(await page.$eval('#las-legend', (e) => e.hidden), true, 'the legend hides in height mode');
  const groundInHeight = matching(height, colourOf(2));
  figures.las_view.ground_pixels_in_height_mode = groundInHeight;
  assert.ok(groundInHeight < 0.1 * ground, `ground colour on ${groundInHeight} pixels in height mode`);
}

async function checkLiveGrowth(page, before, second, ingest) {
  let streamEnded = false;
  const streaming = fx.stream(MAP, second, ingest).finally(() => { streamEnded = true; });
  const started = Date.now();
  const grown = await waitFor('the live view to grow', async () => {
    const s = await viewerState(page);
    return s.sessions === 2 && s.points > before.points && s.version > before.version && s;
  }, 180000, 500);
  figures.live_growth_ms = Date.now() - started;
  figures.grew_while_streaming = !streamEnded;
  figures.points_drawn_after_second_session = grown.points;
  figures.stream_b = await streaming;
}

async function checkBrowserDownload(page, reader) {
  const details = await settledMap(reader);
  await page.selectOption('#format-select', 'las&version=1.4');
  const [file] = await Promise.all([page.waitForEvent('download'), page.click('#download-button')]);
  assert.match(file.suggestedFilename(), /^site\.las$/);
  const path = join(artifacts, 'site-1.4.las');
  await file.saveAs(path);
  const las = lasCheck(path);
  assert.equal(las.version, '1.4');
  assert.equal(las.points, details.tiles.points, 'LAS 1.4 from the download panel: every map point');
  assert.deepEqual(las.extra_bytes.map((f) => f.name), ['session']);
  return details;
}

try {
  const started = Date.now();
  const first = fx.simulate('drive-a', { length: 60, seed: 3 });
  const second = fx.simulate('drive-b', { length: 40, seed: 3, speed: 4 });
  const ingest = fx.key('acme', 'ingest');
  const reader = fx.key('acme', 'read');
  const stranger = fx.key('elsewhere', 'read');
  await fx.start();
  figures.stream_a = await fx.stream(MAP, first, ingest, ['--segment', 'road']);
  const details = await settledMap(reader);
  const { tiles } = await json(`/api/v1/maps/${MAP}/tiles`, reader);
  const expiring = await signedLink(reader, 'format=ply&seconds=10');

  await checkRefusals(reader, stranger, tiles[0]);
  await checkCaching(reader, tiles[0]);
  await checkStandardTileset(reader);
  await checkLinks(reader, details.tiles.points);

  const { page, problems } = await openViewer(reader);
  const before = await checkDrawn(page, details);
  await checkLiveGrowth(page, before, second, ingest);
  const final = await checkBrowserDownload(page, reader);
  assert.equal(final.sessions.length, 2);

  // The link asked for at the start has expired by now.
  await waitFor('the short link to expire', async () => (await fetch(fx.base + expiring)).status === 401, 15000, 1000);
  await page.waitForTimeout(500);
  figures.console_warnings = problems.warnings;
  figures.network_changed_retried = problems.networkChanged;
  assert.deepEqual(problems.errors, [], 'no console errors');
  assert.deepEqual(await page.evaluate(() => window.waymark.errors), [], 'no tile failed to load');
  figures.seconds = (Date.now() - started) / 1000;
  const report = JSON.stringify({ ok: true, artifacts, ...figures }, null, 1);
  writeFileSync(join(artifacts, 'figures.json'), `${report}\n`);
  console.log(report);
} catch (error) {
  console.error(`FAILED: ${error.stack || error}`);
  if (fx.log) console.error(`waymarkd log:\n${fx.log.join('').slice(-4000)}`);
  process.exitCode = 1;
} finally {
  if (browser) await browser.close();
  await fx.stop();
}
