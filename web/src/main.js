// The waymark map viewer: a key form, then the chosen map's live tileset
// drawn with 3d-tiles-renderer (levels of detail, culling, caching), its
// trajectories and loop closures, colour modes, a point budget, a measure
// tool, a scale bar, downloads and live updates by polling tile versions.
// window.waymark exposes the figures the browser tests read.
import * as THREE from 'three';
import { OrbitControls } from 'three/examples/jsm/controls/OrbitControls.js';
import { TilesRenderer } from '3d-tiles-renderer';
import { Api, ApiError } from './api.js';
import { DecodePool, DracoTilesPlugin, makeUniforms, ColourMode, LAS_CLASSES } from './points.js';
import { Overlays } from './overlays.js';
import { MeasureTool } from './measure.js';

const KEY_STORAGE = 'waymark.key';
const POLL_MS = 2000;
const BASE_ERROR_TARGET = 2;  // pixels of geometric error before refining

const $ = (id) => document.getElementById(id);
const state = {
  api: null,
  map: null,
  details: null,
  tiles: null,        // the TilesRenderer shown
  nextTiles: null,    // a reload loading behind it
  mapVersion: -1,
  pointsDrawn: 0,
  tilesVisible: 0,
  fps: 0,
  firstFullViewMs: null,
  lastMeasure: null,
  reloads: 0,
  errors: [],
  lasClasses: LAS_CLASSES,  // the LAS colours (the tests check the drawn pixels against them)
};
window.waymark = state;

// ---- scene ------------------------------------------------------------------

const canvas = $('canvas');
const renderer = new THREE.WebGLRenderer({ canvas, antialias: false });
renderer.setPixelRatio(Math.min(window.devicePixelRatio, 2));
const scene = new THREE.Scene();
scene.background = new THREE.Color(0x0d1117);
const camera = new THREE.PerspectiveCamera(60, 1, 0.1, 50000);
camera.up.set(0, 0, 1);  // the map frame is east-north-up
camera.position.set(-60, -60, 60);
const controls = new OrbitControls(camera, canvas);
controls.enableDamping = true;
controls.screenSpacePanning = false;
controls.keys = {};  // W A S D and arrows are ours (below)
const uniforms = makeUniforms();
const pool = new DecodePool();
const overlays = new Overlays(scene);
const measure = new MeasureTool(scene, camera, canvas, () => (state.tiles ? [state.tiles.group] : []),
  (metres) => {
    state.lastMeasure = metres;
    $('measure-result').textContent = `distance ${metres.toFixed(2)} m`;
  });

function resize() {
  const { clientWidth: w, clientHeight: h } = canvas;
  renderer.setSize(w, h, false);
  camera.aspect = w / Math.max(h, 1);
  camera.updateProjectionMatrix();
  if (state.tiles) state.tiles.setResolutionFromRenderer(camera, renderer);
}
window.addEventListener('resize', resize);

// ---- tiles ------------------------------------------------------------------

function makeTiles(version) {
  const url = state.api.mapPath(state.map, `/tileset.json?v=${version}`);
  const tiles = new TilesRenderer(url);
  tiles.fetchOptions.headers = state.api.headers();
  tiles.registerPlugin(new DracoTilesPlugin(pool, uniforms));
  tiles.errorTarget = state.tiles ? state.tiles.errorTarget : BASE_ERROR_TARGET;
  tiles.lruCache.maxSize = 4000;
  tiles.setCamera(camera);
  tiles.setResolutionFromRenderer(camera, renderer);
  tiles.addEventListener('load-model', ({ scene: model }) => widenRanges(model));
  tiles.addEventListener('load-error', ({ error, url: failed }) => {
    state.errors.push(`${failed}: ${error}`);
    console.warn(`tile ${failed}: ${error}`);
  });
  scene.add(tiles.group);
  return tiles;
}

// Height and intensity colour ranges grow with what has been loaded.
const zRange = { min: Infinity, max: -Infinity };
function widenRanges(model) {
  model.updateMatrixWorld(true);
  const box = model.geometry.boundingBox.clone().applyMatrix4(model.matrixWorld);
  zRange.min = Math.min(zRange.min, box.min.z);
  zRange.max = Math.max(zRange.max, box.max.z);
  uniforms.zMin.value = zRange.min;
  uniforms.zMax.value = zRange.max;
  if (model.userData.intensityMax) {
    uniforms.intensityMax.value = Math.max(uniforms.intensityMax.value, model.userData.intensityMax);
  }
}

function disposeTiles(tiles) {
  scene.remove(tiles.group);
  tiles.dispose();
}

// A newer map version: a second renderer loads the new tileset (unchanged
// tiles come from the browser cache, their URLs name their version) and
// replaces the shown one once it has loaded.
function reloadTiles(version) {
  if (state.nextTiles) disposeTiles(state.nextTiles);
  const next = makeTiles(version);
  state.nextTiles = next;
  next.addEventListener('tiles-load-end', () => {
    if (state.nextTiles !== next) return;
    if (state.tiles) disposeTiles(state.tiles);
    state.tiles = next;
    state.nextTiles = null;
    state.reloads++;
  });
}

function countPoints(tiles) {
  let points = 0;
  let visible = 0;
  for (const tile of tiles.visibleTiles) {
    const model = tile.engineData && tile.engineData.scene;
    if (model && model.geometry) {
      points += model.geometry.attributes.position.count;
      ++visible;
    }
  }
  return { points, visible };
}

// The point budget: the error target rises while too many points are drawn
// and falls back once there is room, so detail follows the budget.
function applyBudget(tiles) {
  const budget = Number($('budget-input').value) || 3e6;
  if (state.pointsDrawn > budget) tiles.errorTarget = Math.min(tiles.errorTarget * 1.15, 2000);
  else if (state.pointsDrawn < 0.8 * budget && tiles.errorTarget > BASE_ERROR_TARGET) {
    tiles.errorTarget = Math.max(BASE_ERROR_TARGET, tiles.errorTarget / 1.05);
  }
}

// ---- frame loop ---------------------------------------------------------------

const moveKeys = new Set();
let frames = 0;
let fpsSince = performance.now();
const loadStart = performance.now();

function frame() {
  requestAnimationFrame(frame);
  keyboardMove();
  controls.update();
  camera.updateMatrixWorld();
  camera.userData.targetDistance = camera.position.distanceTo(controls.target);
  for (const tiles of [state.tiles, state.nextTiles]) if (tiles) tiles.update();
  if (state.tiles) {
    const { points, visible } = countPoints(state.tiles);
    state.pointsDrawn = points;
    state.tilesVisible = visible;
    applyBudget(state.tiles);
    if (state.firstFullViewMs === null && points > 0 && state.tiles.loadProgress === 1) {
      state.firstFullViewMs = performance.now() - loadStart;
    }
  }
  renderer.render(scene, camera);
  ++frames;
  const now = performance.now();
  if (now - fpsSince >= 1000) {
    state.fps = (frames * 1000) / (now - fpsSince);
    frames = 0;
    fpsSince = now;
    updateStatus();
  }
}

function updateStatus() {
  const drawn = state.pointsDrawn.toLocaleString('en');
  $('stats').textContent = `${drawn} points · ${state.tilesVisible} tiles · ${state.fps.toFixed(0)} fps`;
  updateScaleBar();
}

// A bar of a round length near 120 px at the orbit target's distance.
function updateScaleBar() {
  const distance = camera.position.distanceTo(controls.target);
  const metresPerPixel = (2 * distance * Math.tan((camera.fov * Math.PI) / 360)) / canvas.clientHeight;
  const want = 120 * metresPerPixel;
  const step = 10 ** Math.floor(Math.log10(want));
  const length = [1, 2, 5, 10].map((m) => m * step).filter((m) => m <= want).pop() || step;
  $('scale-bar').style.width = `${Math.round(length / metresPerPixel)}px`;
  $('scale-label').textContent = length >= 1000 ? `${length / 1000} km` : `${+length.toPrecision(3)} m`;
}

// ---- navigation ------------------------------------------------------------------

function keyboardMove() {
  if (!moveKeys.size) return;
  const distance = camera.position.distanceTo(controls.target);
  const step = Math.max(0.2, distance * 0.02);
  const forward = new THREE.Vector3().subVectors(controls.target, camera.position).setZ(0).normalize();
  const right = new THREE.Vector3().crossVectors(forward, camera.up).normalize();
  const move = new THREE.Vector3();
  if (moveKeys.has('w') || moveKeys.has('arrowup')) move.add(forward);
  if (moveKeys.has('s') || moveKeys.has('arrowdown')) move.sub(forward);
  if (moveKeys.has('d') || moveKeys.has('arrowright')) move.add(right);
  if (moveKeys.has('a') || moveKeys.has('arrowleft')) move.sub(right);
  if (moveKeys.has('e')) move.z += 1;
  if (moveKeys.has('q')) move.z -= 1;
  move.multiplyScalar(step);
  camera.position.add(move);
  controls.target.add(move);
}

function setFirstPerson(on) {
  $('fly-button').setAttribute('aria-pressed', String(on));
  // Looking around from where one stands: the orbit centre sits just ahead.
  if (on) {
    const ahead = new THREE.Vector3().subVectors(controls.target, camera.position).normalize();
    controls.target.copy(camera.position).add(ahead);
  }
  controls.enableZoom = !on;
}

function setMeasuring(on) {
  $('measure-button').setAttribute('aria-pressed', String(on));
  measure.setActive(on);
  $('measure-result').textContent = on ? 'pick two points' : '';
}

function fitMap() {
  const box = new THREE.Box3();
  if (!state.tiles || !state.tiles.getBoundingBox(box)) return;
  const centre = box.getCenter(new THREE.Vector3());
  const size = box.getSize(new THREE.Vector3()).length();
  controls.target.copy(centre);
  camera.position.copy(centre).add(new THREE.Vector3(-0.45, -0.6, 0.65).multiplyScalar(size * 0.5));
  camera.far = Math.max(5000, size * 10);
  camera.updateProjectionMatrix();
}

window.addEventListener('keydown', (event) => {
  if (event.target.closest('input, select, textarea')) return;
  const key = event.key.toLowerCase();
  if (['w', 'a', 's', 'd', 'q', 'e', 'arrowup', 'arrowdown', 'arrowleft', 'arrowright'].includes(key)) {
    moveKeys.add(key);
    event.preventDefault();
  } else if (key === 'm') setMeasuring(!measure.active);
  else if (key === 'f') setFirstPerson($('fly-button').getAttribute('aria-pressed') !== 'true');
  else if (key === 'h') fitMap();
  else if (key === 'escape') setMeasuring(false);
});
window.addEventListener('keyup', (event) => moveKeys.delete(event.key.toLowerCase()));
window.addEventListener('blur', () => moveKeys.clear());

let pressedAt = null;
canvas.addEventListener('pointerdown', (e) => { pressedAt = [e.clientX, e.clientY]; });
canvas.addEventListener('pointerup', (e) => {
  // A click, not the end of a drag.
  if (pressedAt && Math.hypot(e.clientX - pressedAt[0], e.clientY - pressedAt[1]) < 4) {
    measure.click(e.clientX, e.clientY);
  }
  pressedAt = null;
});

// ---- map data and live updates -------------------------------------------------

function showFacts(details) {
  const facts = [
    ['version', details.version],
    ['sessions', details.sessions.length],
    ['keyframes', details.keyframes],
    ['tiles', details.tiles.count],
    ['points', details.tiles.points.toLocaleString('en')],
    ['tile edge', `${details.tiling.tile_edge_m} m`],
  ];
  $('map-facts').replaceChildren(...facts.flatMap(([k, v]) => {
    const dt = document.createElement('dt');
    const dd = document.createElement('dd');
    dt.textContent = k;
    dd.textContent = String(v);
    return [dt, dd];
  }));
  $('crs').textContent = `CRS: ${details.crs.name}`;
  $('crs').title = details.crs.wkt;
  $('frame-select').querySelector('[value=utm]').disabled = !details.crs.utm_available;
}

async function refreshMap() {
  const [details, trajectories] = await Promise.all([
    state.api.json(state.api.mapPath(state.map)),
    state.api.json(state.api.mapPath(state.map, '/trajectories')),
  ]);
  state.details = details;
  showFacts(details);
  overlays.update(trajectories);
  return details;
}

let pollTimer = null;
async function poll() {
  pollTimer = null;
  try {
    const index = await state.api.json(state.api.mapPath(state.map, `/tiles?since=${Math.max(state.mapVersion, 0)}`));
    if (index.map_version !== state.mapVersion) {
      state.mapVersion = index.map_version;
      await refreshMap();
      reloadTiles(index.map_version);
    }
  } catch (error) {
    console.warn(`live update: ${error.message}`);
  } finally {
    if ($('live-toggle').checked && !pollTimer) pollTimer = setTimeout(poll, POLL_MS);
  }
}

async function openMap(name) {
  state.map = name;
  for (const tiles of [state.tiles, state.nextTiles]) if (tiles) disposeTiles(tiles);
  state.tiles = state.nextTiles = null;
  const details = await refreshMap();
  state.mapVersion = details.version;
  state.tiles = makeTiles(details.version);
  state.tiles.addEventListener('load-tileset', () => fitMap(), { once: true });
  state.tiles.addEventListener('load-root-tileset', () => fitMap(), { once: true });
  if (pollTimer) clearTimeout(pollTimer);
  pollTimer = setTimeout(poll, POLL_MS);
}

// ---- panels ------------------------------------------------------------------------

async function download() {
  const status = $('download-status');
  status.textContent = 'preparing a link...';
  try {
    const query = `?format=${$('format-select').value}&frame=${$('frame-select').value}`;
    const link = await state.api.json(state.api.mapPath(state.map, `/export-link${query}`));
    const a = document.createElement('a');
    a.href = link.url;
    a.download = '';
    document.body.append(a);
    a.click();
    a.remove();
    const minutes = Math.round((link.expires_unix * 1000 - Date.now()) / 60000);
    status.textContent = `download started (link valid ${minutes} min)`;
  } catch (error) {
    status.textContent = error.message;
  }
}

// The legend of the LAS colours, shown while the points are coloured by them.
function fillLasLegend() {
  $('las-legend').replaceChildren(...LAS_CLASSES.map(({ code, name, rgb }) => {
    const item = document.createElement('li');
    const swatch = document.createElement('span');
    swatch.className = 'swatch';
    swatch.style.background = `rgb(${rgb.join(',')})`;
    item.append(swatch, `${code >= 0 ? code : '…'} ${name}`);
    item.dataset.code = String(code);
    return item;
  }));
}

function setColourMode(mode) {
  uniforms.mode.value = mode;
  $('las-legend').hidden = mode !== ColourMode.las;
}

function wirePanels() {
  fillLasLegend();
  $('colour-select').addEventListener('change', (e) => setColourMode(Number(e.target.value)));
  $('size-input').addEventListener('input', (e) => { uniforms.pointSize.value = Number(e.target.value) || 2; });
  $('show-trajectories').addEventListener('change', (e) => { overlays.trajectories.visible = e.target.checked; });
  $('show-loops').addEventListener('change', (e) => { overlays.loops.visible = e.target.checked; });
  $('live-toggle').addEventListener('change', (e) => { if (e.target.checked && !pollTimer) poll(); });
  $('measure-button').addEventListener('click', () => setMeasuring(!measure.active));
  $('fly-button').addEventListener('click', () => setFirstPerson($('fly-button').getAttribute('aria-pressed') !== 'true'));
  $('home-button').addEventListener('click', fitMap);
  $('download-button').addEventListener('click', download);
  $('map-select').addEventListener('change', (e) => openMap(e.target.value));
  $('forget-key').addEventListener('click', () => {
    sessionStorage.removeItem(KEY_STORAGE);
    window.location.reload();
  });
}

// ---- start -------------------------------------------------------------------------

async function start(key) {
  const api = new Api(key);
  const { maps } = await api.json('/api/v1/maps');
  state.api = api;
  sessionStorage.setItem(KEY_STORAGE, key);
  $('key-form').hidden = true;
  $('viewer').hidden = false;
  resize();
  const select = $('map-select');
  select.replaceChildren(...maps.map((m) => new Option(m.name, m.name)));
  const wanted = new URLSearchParams(window.location.hash.slice(1)).get('map');
  const chosen = maps.find((m) => m.name === wanted) || maps[0];
  if (!chosen) {
    $('crs').textContent = 'no maps for this key yet';
    return;
  }
  select.value = chosen.name;
  await openMap(chosen.name);
}

$('key-form').addEventListener('submit', async (event) => {
  event.preventDefault();
  $('key-error').textContent = '';
  try {
    await start($('key-input').value.trim());
  } catch (error) {
    sessionStorage.removeItem(KEY_STORAGE);
    $('key-error').textContent = error instanceof ApiError && error.status === 401
      ? 'This key is not accepted.' : error.message;
  }
});

wirePanels();
requestAnimationFrame(frame);
const saved = sessionStorage.getItem(KEY_STORAGE);
if (saved) start(saved).catch(() => sessionStorage.removeItem(KEY_STORAGE));
export { ColourMode };
