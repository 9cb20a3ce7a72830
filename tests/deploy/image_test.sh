#!/usr/bin/env bash
# The container image end to end: builds it from build/ (scripts/image.sh),
# starts it on 127.0.0.1 with an ephemeral host port, waits for the gRPC
# health service, checks what the image promises (a non-root user, every
# library resolved, no -dev package), streams one small simulated session
# into it with `waymark stream --server`, and stops it by its container id
# (SIGTERM: the server drains and exits 0).
# Exit 77 (CTest: skipped) when podman is not installed.
# usage: image_test.sh SOURCE_DIR BUILD_DIR
set -euo pipefail
source_dir="$1"
build_dir="$2"
if ! command -v podman >/dev/null 2>&1; then
  echo "SKIPPED: podman is not installed (scripts/install-deps.sh installs it); the image is not tested"
  exit 77
fi
image="localhost/waymark:test"
cli="$build_dir/client/waymark"
podman_flags=(--runtime runc --ulimit nofile=1024:1024 --ulimit nproc=4096:4096)
# One-off commands need no health check (podman schedules periodic checks
# through systemd, which these machines lack: the server's is run by hand).
once=(--rm --no-healthcheck "${podman_flags[@]}")
work="$(mktemp -d)"
container=""
cleanup() {
  if [ -n "$container" ]; then
    podman rm --force --time 0 "$container" >/dev/null 2>&1 || true
  fi
  rm -rf "$work"
}
trap cleanup EXIT
fail() {
  echo "FAIL: $*"
  if [ -n "$container" ]; then podman logs "$container" 2>&1 | tail -20; fi
  exit 1
}
json_field() { /usr/bin/python3 -c "import json,sys; print(json.load(sys.stdin)[sys.argv[1]])" "$1"; }

started=$(date +%s)
WAYMARK_BUILD_DIR="$build_dir" bash "$source_dir/scripts/image.sh" "$image" >"$work/image.json" ||
  fail "scripts/image.sh failed"
echo "image: $(cat "$work/image.json") ($(($(date +%s) - started)) s)"

# What the image promises, checked inside it.
user="$(podman run "${once[@]}" --entrypoint id "$image" -u)"
[ "$user" != 0 ] || fail "the image runs as root"
unresolved="$(podman run "${once[@]}" --entrypoint ldd "$image" \
  /usr/local/bin/waymarkd /usr/local/bin/waymark | grep 'not found' || true)"
[ -z "$unresolved" ] || fail "libraries missing in the image: $unresolved"
dev="$(podman run "${once[@]}" --entrypoint dpkg-query "$image" -W -f '${Package}\n' |
  grep -- '-dev$' || true)"
[ -z "$dev" ] || fail "development packages in the image: $dev"

# The default command (port 50051 inside, SQLite in the data volume),
# published on an ephemeral loopback port.
container="$(podman run -d "${podman_flags[@]}" -p 127.0.0.1::50051 "$image" 2>"$work/run.err")" ||
  fail "podman run failed: $(cat "$work/run.err")"
port="$(podman port "$container" 50051/tcp | head -1 | sed 's/.*://')"
[ -n "$port" ] || fail "no host port published"
address="127.0.0.1:$port"
healthy=""
for _ in $(seq 1 60); do
  if "$build_dir/server/waymarkd" --health-check "$address" --service waymark.v1.MapService \
    --timeout 1 >/dev/null 2>&1; then
    healthy=yes
    break
  fi
  [ "$(podman inspect --format '{{.State.Running}}' "$container")" = true ] ||
    fail "the container stopped before serving"
  sleep 0.5
done
[ -n "$healthy" ] || fail "no SERVING health answer on $address within 30 s"
# The image's own HEALTHCHECK runs the same probe inside the container.
podman healthcheck run "$container" >/dev/null || fail "the image's HEALTHCHECK does not pass"

key="$(podman exec "$container" waymark admin create-key --store sqlite:/var/lib/waymark/waymark.db \
  --tenant fleet --role ingest --json | json_field key)"
"$cli" simulate --scene indoor --sensor os0 --trajectory loop --length-m 5 --seed 3 \
  --out "$work/drive" >/dev/null || fail "waymark simulate failed"
streamed="$("$cli" stream --server "$address" --key "$key" --map depot --session first \
  --max-scans 6 --json "$work/drive")" || fail "waymark stream failed"
acked="$(echo "$streamed" | json_field acked)"
[ "$acked" = 6 ] || fail "6 scans sent, $acked acknowledged: $streamed"

# SIGTERM by container id: the server drains and exits 0.
podman stop --time 30 "$container" >/dev/null
code="$(podman inspect --format '{{.State.ExitCode}}' "$container")"
[ "$code" = 0 ] || fail "waymarkd exited $code on SIGTERM"
# The log is read once and searched afterwards: `podman logs | grep -q` fails
# under pipefail when grep stops reading before podman has written it all.
log="$(podman logs "$container" 2>&1)"
grep -q "waymarkd: stopped" <<<"$log" || fail "no drain in the log"
grep -Eq "schema version [0-9]+ \(created\)" <<<"$log" ||
  fail "the log does not say the store's schema version"
echo "image test passed: health on $address, 6 scans streamed and acknowledged, stopped cleanly" \
  "($(($(date +%s) - started)) s in all)"
