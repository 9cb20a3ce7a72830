// Map tiles as three.js points: a pool of Draco decode workers, one shader
// that colours by height, intensity, class label, LAS class, session or RGB, and the
// 3d-tiles-renderer plugin that turns a tile's bytes into points.
import * as THREE from 'three';
import { fetchRetrying } from './api.js';

export class DecodePool {
  constructor(size = Math.max(1, Math.min(4, (navigator.hardwareConcurrency || 2) - 1))) {
    this.workers = Array.from({ length: size }, () => new Worker('decode-worker.js'));
    this.pending = new Map();
    this.next = 0;
    for (const worker of this.workers) {
      worker.onmessage = ({ data }) => {
        const job = this.pending.get(data.id);
        this.pending.delete(data.id);
        if (data.error) job.reject(new Error(`tile decode: ${data.error}`));
        else job.resolve(data.tile);
      };
    }
  }

  decode(buffer) {
    const id = this.next++;
    const worker = this.workers[id % this.workers.length];
    return new Promise((resolve, reject) => {
      this.pending.set(id, { resolve, reject });
      worker.postMessage({ id, buffer }, [buffer]);
    });
  }
}

export const ColourMode = { height: 0, intensity: 1, label: 2, session: 3, rgb: 4, las: 5 };

// The LAS classification codes a segmented map carries (core/segment): one
// fixed colour each, shared by the shader and the legend. Codes not listed
// take the last entry's colour.
export const LAS_CLASSES = [
  { code: 0, name: 'never classified', rgb: [70, 70, 70] },
  { code: 1, name: 'unclassified (object)', rgb: [175, 175, 175] },
  { code: 2, name: 'ground', rgb: [166, 118, 72] },
  { code: 3, name: 'low vegetation', rgb: [160, 220, 100] },
  { code: 4, name: 'medium vegetation', rgb: [70, 180, 70] },
  { code: 5, name: 'high vegetation', rgb: [20, 110, 40] },
  { code: 6, name: 'building, wall', rgb: [230, 60, 60] },
  { code: 7, name: 'low noise', rgb: [255, 0, 255] },
  { code: 9, name: 'water', rgb: [40, 120, 255] },
  { code: 64, name: 'overhead obstacle', rgb: [255, 170, 0] },
  { code: -1, name: 'other code', rgb: [255, 255, 255] },
];
const LAS_SLOTS = LAS_CLASSES.length;

const vertexShader = /* glsl */ `
  attribute vec3 color;
  attribute float intensity;
  attribute float label;
  attribute float session;
  uniform int mode;
  uniform float zMin;
  uniform float zMax;
  uniform float intensityMax;
  uniform float pointSize;
  uniform float lasCodes[${LAS_SLOTS}];
  uniform vec3 lasColours[${LAS_SLOTS}];
  varying vec3 vColor;

  vec3 lasColour(float code) {
    for (int i = 0; i < ${LAS_SLOTS - 1}; ++i) {
      if (abs(code - lasCodes[i]) < 0.5) return lasColours[i];
    }
    return lasColours[${LAS_SLOTS - 1}];
  }

  vec3 ramp(float t) {  // blue - cyan - green - yellow - red
    t = clamp(t, 0.0, 1.0);
    return clamp(vec3(1.5 - abs(4.0 * t - 3.0), 1.5 - abs(4.0 * t - 2.0), 1.5 - abs(4.0 * t - 1.0)), 0.0, 1.0);
  }
  vec3 palette(float id) {  // distinct hues for small integers
    float h = fract(id * 0.61803 + 0.1);
    return clamp(abs(mod(h * 6.0 + vec3(0.0, 4.0, 2.0), 6.0) - 3.0) - 1.0, 0.0, 1.0) * 0.8 + 0.2;
  }
  void main() {
    vec4 world = modelMatrix * vec4(position, 1.0);
    if (mode == 0) vColor = ramp((world.z - zMin) / max(zMax - zMin, 0.01));
    else if (mode == 1) vColor = ramp(intensity / max(intensityMax, 1e-6));
    else if (mode == 2) vColor = palette(label);
    else if (mode == 3) vColor = palette(session);
    else if (mode == 5) vColor = lasColour(label);
    else vColor = color;
    gl_Position = projectionMatrix * viewMatrix * world;
    gl_PointSize = pointSize;
  }
`;

const fragmentShader = /* glsl */ `
  varying vec3 vColor;
  void main() { gl_FragColor = vec4(vColor, 1.0); }
`;

// One set of uniforms for every tile; each tile gets its own material object
// over them (the renderer disposes a tile's material with the tile) while
// three.js compiles the shader once.
export function makeUniforms() {
  return {
    mode: { value: ColourMode.height },
    zMin: { value: 0 },
    zMax: { value: 10 },
    intensityMax: { value: 1 },
    pointSize: { value: 2 },
    lasCodes: { value: LAS_CLASSES.map((c) => c.code) },
    lasColours: { value: LAS_CLASSES.map((c) => new THREE.Vector3(...c.rgb.map((v) => v / 255))) },
  };
}

function tileMaterial(uniforms) {
  return new THREE.ShaderMaterial({ uniforms, vertexShader, fragmentShader });
}

function pointsOf(tile, uniforms) {
  const n = tile.count;
  const geometry = new THREE.BufferGeometry();
  geometry.setAttribute('position', new THREE.BufferAttribute(tile.position, 3));
  geometry.setAttribute('color', new THREE.BufferAttribute(tile.color || new Uint8Array(3 * n), 3, true));
  for (const name of ['intensity', 'label', 'session']) {
    geometry.setAttribute(name, new THREE.BufferAttribute(tile[name] || new Float32Array(n), 1));
  }
  geometry.computeBoundingBox();
  geometry.computeBoundingSphere();
  const points = new THREE.Points(geometry, tileMaterial(uniforms));
  points.userData.hasColor = Boolean(tile.color);
  if (tile.intensity) {
    let max = 0;
    for (const v of tile.intensity) max = v > max ? v : max;
    points.userData.intensityMax = max;
  }
  return points;
}

// Content of the live tileset: bare Draco point clouds (.drc).
export class DracoTilesPlugin {
  constructor(pool, uniforms) {
    this.name = 'WAYMARK_DRACO_TILES';
    this.pool = pool;
    this.uniforms = uniforms;
  }

  // Tiles and tilesets are fetched again after a network-level failure
  // rather than marked failed for good.
  fetchData(url, options) {
    return fetchRetrying(url, options);
  }

  parseToMesh(buffer, tile, extension) {
    if (extension !== 'drc') return null;
    // A copy: the worker takes ownership of what it is sent.
    const bytes = buffer instanceof ArrayBuffer
      ? buffer.slice(0)
      : buffer.buffer.slice(buffer.byteOffset, buffer.byteOffset + buffer.byteLength);
    return this.pool.decode(bytes).then((decoded) => pointsOf(decoded, this.uniforms));
  }
}
