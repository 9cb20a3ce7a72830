#!/usr/bin/env bash
# The main job: installs dependencies, builds, simulates a drive with ground
# truth (no download), runs odometry on it and scores it, builds a map in an
# embedded SQLite store and exports it as 3D Tiles and LAS.
# WAYMARK_DEMO_LENGTH_M sets the drive length (default 200 m).
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
bash "$root/scripts/install-deps.sh"
bash "$root/scripts/build.sh"
bin="${WAYMARK_BUILD_DIR:-$root/build}/client/waymark"
demo="${WAYMARK_DEMO_DIR:-$root/build/demo}"
length="${WAYMARK_DEMO_LENGTH_M:-200}"
rm -rf "$demo"
mkdir -p "$demo"
step() { echo "demo.sh: $*" >&2; }

step "simulating a ${length} m urban drive (hdl64, loop trajectory)"
"$bin" simulate --scene urban --sensor hdl64 --trajectory loop --length-m "$length" --seed 1 \
  --gnss rtk --out "$demo/drive" --json >"$demo/simulate.json"
step "odometry"
"$bin" odometry "$demo/drive" --out "$demo/odometry.txt" --json >"$demo/odometry.json"
step "scoring odometry against the simulator's ground truth"
"$bin" eval --gt "$demo/drive/poses.txt" --est "$demo/odometry.txt" --segments 25,50,100 --json \
  | tee "$demo/eval.json"
step "building the map into $demo/map.store (SQLite)"
"$bin" map build "$demo/drive" --store "$demo/map.store" --map demo --json >"$demo/map-build.json"
step "exporting 3D Tiles and LAS"
"$bin" map export --store "$demo/map.store" --map demo --format 3dtiles --out "$demo/tiles" --json \
  >"$demo/export-3dtiles.json"
"$bin" map export --store "$demo/map.store" --map demo --format las --level 1 --out "$demo/map.las" \
  --json >"$demo/export-las.json"
"$bin" info "$demo/map.las"
step "done; results in $demo (3D Tiles: $demo/tiles/tileset.json)"
