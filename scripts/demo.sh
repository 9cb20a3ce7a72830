#!/usr/bin/env bash
# The main job: installs dependencies, builds, starts waymarkd on an embedded
# SQLite store on 127.0.0.1, simulates a drive with ground truth (no
# download), streams it to the server through the client as a sensor would,
# scores the poses the server acknowledged against the simulator's truth and
# fetches the map from the server as 3D Tiles and LAS into build/demo/.
# WAYMARK_DEMO_LENGTH_M sets the drive length (default 200 m),
# WAYMARK_DEMO_RATE_HZ the send rate (default 0: as fast as acknowledged).
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
bash "$root/scripts/install-deps.sh"
bash "$root/scripts/build.sh"
build="${WAYMARK_BUILD_DIR:-$root/build}"
bin="$build/client/waymark"
waymarkd="$build/server/waymarkd"
demo="${WAYMARK_DEMO_DIR:-$root/build/demo}"
length="${WAYMARK_DEMO_LENGTH_M:-200}"
rate="${WAYMARK_DEMO_RATE_HZ:-0}"
rm -rf "$demo"
mkdir -p "$demo"
step() { echo "demo.sh: $*" >&2; }

store="sqlite:$demo/map.store"
server_pid=""
stop_server() {
  [ -n "$server_pid" ] || return 0
  kill -TERM "$server_pid" 2>/dev/null || true
  # waymarkd drains within --drain-seconds; a hung one is killed after 30 s.
  for _ in $(seq 300); do
    kill -0 "$server_pid" 2>/dev/null || break
    sleep 0.1
  done
  kill -KILL "$server_pid" 2>/dev/null || true
  wait "$server_pid" 2>/dev/null || true
  server_pid=""
}
trap stop_server EXIT

step "an API key for tenant 'demo' in $store"
key="$("$bin" admin create-key --store "$store" --tenant demo --role ingest --json |
  sed -n 's/.*"key": *"\([^"]*\)".*/\1/p')"
[ -n "$key" ] || { step "could not make an API key"; exit 1; }

step "starting waymarkd on 127.0.0.1 (a free port)"
"$waymarkd" --grpc 127.0.0.1:0 --store "$store" --drain-seconds 10 \
  >"$demo/waymarkd.out" 2>"$demo/waymarkd.log" &
server_pid=$!
port=""
for _ in $(seq 600); do
  port="$(sed -n 's/^port \([0-9][0-9]*\)$/\1/p' "$demo/waymarkd.out")"
  [ -n "$port" ] && break
  kill -0 "$server_pid" 2>/dev/null || { cat "$demo/waymarkd.log" >&2; exit 1; }
  sleep 0.1
done
[ -n "$port" ] || { step "waymarkd did not start (see $demo/waymarkd.log)"; exit 1; }
server="127.0.0.1:$port"
export WAYMARK_KEY="$key"

step "simulating a ${length} m urban drive (hdl64, loop trajectory)"
"$bin" simulate --scene urban --sensor hdl64 --trajectory loop --length-m "$length" --seed 1 \
  --gnss rtk --out "$demo/drive" --json >"$demo/simulate.json"

step "streaming the drive to waymarkd at $server (map 'demo')"
"$bin" stream --server "$server" --map demo --session drive --rate "$rate" \
  --poses "$demo/stream-poses.txt" "$demo/drive" --json | tee "$demo/stream.json"

step "scoring the acknowledged poses against the simulator's ground truth"
"$bin" eval --gt "$demo/drive/poses.txt" --est "$demo/stream-poses.txt" --segments 25,50,100 \
  --json | tee "$demo/eval.json"

step "fetching the map from the server: 3D Tiles and LAS"
"$bin" export --server "$server" --map demo --format 3dtiles --out "$demo/tiles" --json \
  >"$demo/export-3dtiles.json"
"$bin" export --server "$server" --map demo --format las --out "$demo/map.las" --json \
  >"$demo/export-las.json"
"$bin" info "$demo/map.las"

stop_server
step "done. Map fetched from the server into $demo: 3D Tiles $demo/tiles/tileset.json, LAS" \
  "$demo/map.las; trajectory error in $demo/eval.json. The map lives in $store: serve it" \
  "again with '$waymarkd --grpc 127.0.0.1:50051 --store $store' and fetch it with" \
  "'waymark export --server 127.0.0.1:50051 --map demo --format las --out map.las' (key:" \
  "waymark admin create-key --store $store --tenant demo --role read)"
