#!/usr/bin/env bash
# `waymarkd --health-check`, the probe the image and the Kubernetes probes
# run, against a real waymarkd on 127.0.0.1 speaking TLS: SERVING with the
# CA and the certificate's name; a failure (exit 1) without TLS, with the
# wrong name, for an unknown service and for a port nobody serves; a usage
# error (exit 2) for an unknown flag.
# usage: health_probe_test.sh WAYMARKD
set -euo pipefail
waymarkd="$1"
work="$(mktemp -d)"
server_pid=""
cleanup() {
  if [ -n "$server_pid" ]; then kill "$server_pid" 2>/dev/null || true; fi
  rm -rf "$work"
}
trap cleanup EXIT
fail() {
  echo "FAIL: $*"
  cat "$work/server.err" 2>/dev/null | tail -5
  exit 1
}

# A CA and a server certificate for the name the probes use (waymark).
openssl req -x509 -newkey rsa:2048 -nodes -days 2 -subj /CN=waymark-test-ca \
  -keyout "$work/ca.key" -out "$work/ca.crt" 2>/dev/null
openssl req -newkey rsa:2048 -nodes -subj /CN=waymark -keyout "$work/tls.key" \
  -out "$work/tls.csr" 2>/dev/null
printf 'subjectAltName=DNS:waymark\n' >"$work/san.ext"
openssl x509 -req -in "$work/tls.csr" -CA "$work/ca.crt" -CAkey "$work/ca.key" -CAcreateserial \
  -days 2 -extfile "$work/san.ext" -out "$work/tls.crt" 2>/dev/null

"$waymarkd" --grpc 127.0.0.1:0 --store "sqlite:$work/probe.db" --tls-cert "$work/tls.crt" \
  --tls-key "$work/tls.key" >"$work/server.out" 2>"$work/server.err" &
server_pid=$!
port=""
for _ in $(seq 1 100); do
  port="$(awk '$1 == "port" {print $2}' "$work/server.out")"
  [ -n "$port" ] && break
  kill -0 "$server_pid" 2>/dev/null || fail "waymarkd did not start"
  sleep 0.1
done
[ -n "$port" ] || fail "waymarkd printed no port"
address="127.0.0.1:$port"

expect() {
  local want="$1" said code
  shift
  set +e
  said="$("$waymarkd" --health-check "$address" --timeout 3 "$@" 2>&1)"
  code=$?
  set -e
  [ "$code" = "$want" ] || fail "--health-check $* exited $code, not $want: $said"
  echo "exit $code: --health-check $*: $said"
}
tls=(--tls-ca "$work/ca.crt" --tls-server-name waymark)
expect 0 "${tls[@]}"
expect 0 "${tls[@]}" --service waymark.v1.MapService
expect 1 "${tls[@]}" --service waymark.v1.NoSuchService
expect 1                                        # plain text to a TLS port
expect 1 --tls-ca "$work/ca.crt" --tls-server-name someone-else
expect 1 --tls-ca "$work/missing.crt"
expect 2 "${tls[@]}" --no-such-flag x
address="127.0.0.1:1"
expect 1 "${tls[@]}"
[ "$("$waymarkd" --health-check "127.0.0.1:$port" "${tls[@]}")" = SERVING ] ||
  fail "the probe did not print SERVING"
echo "health probe test passed"
