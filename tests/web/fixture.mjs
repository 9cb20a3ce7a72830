// A real waymarkd on 127.0.0.1 (free ports, gRPC and HTTP) over a fresh
// SQLite store, keys made with `waymark admin create-key`, and simulated
// drives streamed into it through the client (`waymark stream`).
import { spawn, execFileSync } from 'node:child_process';
import { mkdtempSync, rmSync } from 'node:fs';
import { tmpdir } from 'node:os';
import { join } from 'node:path';
import { createInterface } from 'node:readline';

export function parseArgs(argv) {
  const args = {};
  for (let i = 0; i < argv.length; i += 2) args[argv[i].replace(/^--/, '')] = argv[i + 1];
  for (const needed of ['cli', 'waymarkd', 'dist', 'modules', 'las-check']) {
    if (!args[needed]) throw new Error(`missing --${needed}`);
  }
  return args;
}

function runJson(cli, args) {
  const out = execFileSync(cli, [...args, '--json'], { encoding: 'utf8', stdio: ['ignore', 'pipe', 'pipe'] });
  return JSON.parse(out);
}

export class Fixture {
  constructor(args) {
    this.args = args;
    this.work = mkdtempSync(join(tmpdir(), 'waymark-web-test-'));
    this.store = `sqlite:${join(this.work, 'store.db')}`;
    this.daemon = null;
  }

  key(tenant, role) {
    return runJson(this.args.cli, ['admin', 'create-key', '--store', this.store, '--tenant', tenant, '--role', role]).key;
  }

  // A short urban loop seen by a VLP-16; `seed` and `length` vary the drive.
  simulate(name, { length = 60, seed = 3, speed } = {}) {
    const out = join(this.work, name);
    const args = ['simulate', '--scene', 'urban', '--sensor', 'vlp16', '--trajectory', 'loop',
      '--length-m', String(length), '--seed', String(seed), '--out', out];
    if (speed) args.push('--speed', String(speed));
    runJson(this.args.cli, args);
    return out;
  }

  // `extra`: more waymarkd options (e.g. --http-cors-origin).
  async start(extra = []) {
    const daemon = spawn(this.args.waymarkd, ['--grpc', '127.0.0.1:0', '--http', '127.0.0.1:0',
      '--web-root', this.args.dist, '--store', this.store, '--drain-seconds', '2', ...extra],
    { stdio: ['ignore', 'pipe', 'pipe'] });
    this.daemon = daemon;
    this.log = [];
    daemon.stderr.on('data', (d) => this.log.push(String(d)));
    const lines = createInterface({ input: daemon.stdout });
    const ports = await new Promise((resolve, reject) => {
      const found = {};
      const timer = setTimeout(() => reject(new Error(`waymarkd did not start: ${this.log.join('')}`)), 30000);
      daemon.on('exit', (code) => reject(new Error(`waymarkd exited ${code}: ${this.log.join('')}`)));
      lines.on('line', (line) => {
        const m = /^(http )?port (\d+)$/.exec(line.trim());
        if (!m) return;
        found[m[1] ? 'http' : 'grpc'] = Number(m[2]);
        if (found.http && found.grpc) {
          clearTimeout(timer);
          resolve(found);
        }
      });
    });
    this.grpc = `127.0.0.1:${ports.grpc}`;
    this.base = `http://127.0.0.1:${ports.http}`;
  }

  // Streams a simulated drive into the map as a session (resolves with the
  // CLI's JSON once every scan is acknowledged).
  stream(map, input, key, extra = []) {
    return new Promise((resolve, reject) => {
      const child = spawn(this.args.cli, ['stream', '--server', this.grpc, '--key', key, '--map', map, input, '--json', ...extra],
        { stdio: ['ignore', 'pipe', 'pipe'] });
      let out = '';
      let err = '';
      child.stdout.on('data', (d) => { out += d; });
      child.stderr.on('data', (d) => { err += d; });
      child.on('exit', (code) => (code === 0 ? resolve(JSON.parse(out)) : reject(new Error(`stream failed (${code}): ${err}`))));
    });
  }

  async stop() {
    if (this.daemon && this.daemon.exitCode === null) {
      const exited = new Promise((resolve) => this.daemon.on('exit', resolve));
      this.daemon.kill('SIGTERM');
      await exited;
    }
    rmSync(this.work, { recursive: true, force: true });
  }
}

// Polls `probe` until it returns a truthy value or `ms` pass.
export async function waitFor(what, probe, ms, every = 250) {
  const until = Date.now() + ms;
  for (;;) {
    const value = await probe();
    if (value) return value;
    if (Date.now() > until) throw new Error(`timed out after ${ms} ms waiting for ${what}`);
    await new Promise((r) => setTimeout(r, every));
  }
}
