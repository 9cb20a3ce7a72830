// Bundles the viewer with esbuild into OUT (default ./dist): the page, its
// script and Draco decode worker, and the Draco decoder that three.js ships
// (copied from node_modules, so nothing is fetched at run time).
//   node build.mjs [--out DIR] [--modules DIR]
// --modules names the node_modules folder `npm ci` filled (the CMake build
// keeps it in the build tree); default: the one beside this file.
import { cpSync, mkdirSync } from 'node:fs';
import { dirname, join, resolve } from 'node:path';
import { fileURLToPath, pathToFileURL } from 'node:url';

const here = dirname(fileURLToPath(import.meta.url));
const option = (name, fallback) => {
  const at = process.argv.indexOf(name);
  return resolve(at > 0 ? process.argv[at + 1] : fallback);
};
const out = option('--out', join(here, 'dist'));
const modules = option('--modules', join(here, 'node_modules'));
const { build } = await import(pathToFileURL(join(modules, 'esbuild/lib/main.js')).href);
mkdirSync(join(out, 'draco'), { recursive: true });

const common = {
  bundle: true, minify: true, sourcemap: true, target: 'es2022', logLevel: 'warning', nodePaths: [modules],
};
await build({ ...common, entryPoints: [join(here, 'src/main.js')], outfile: join(out, 'viewer.js'), format: 'esm' });
await build({ ...common, entryPoints: [join(here, 'src/decode-worker.js')], outfile: join(out, 'decode-worker.js'), format: 'iife' });

for (const file of ['index.html', 'style.css']) cpSync(join(here, 'src', file), join(out, file));
const draco = join(modules, 'three/examples/jsm/libs/draco');
for (const file of ['draco_wasm_wrapper.js', 'draco_decoder.wasm']) cpSync(join(draco, file), join(out, 'draco', file));
console.log(`web: viewer bundled into ${out}`);
