#!/usr/bin/env bash
# Installs every Debian 12 package waymark needs to build, test and run.
# Idempotent and quiet: when everything is present it only checks and exits.
set -euo pipefail

packages=(
  # toolchain
  build-essential cmake ninja-build ccache pkg-config clang libclang-rt-14-dev python3
  # libraries
  libeigen3-dev libpcl-dev libceres-dev libgeographiclib-dev libdraco-dev
  libgrpc++-dev protobuf-compiler-grpc libprotobuf-dev protobuf-compiler
  libsqlite3-dev sqlite3 libpq-dev nlohmann-json3-dev libssl-dev
  # tests and benchmarks
  libgtest-dev libgmock-dev libbenchmark-dev
  draco  # draco_decoder: an independent reader of our 3D Tiles in the tests
  openssl  # test certificates for the TLS tests
  python3-grpcio python3-protobuf  # the Python client (client/python), its stubs made by grpc_python_plugin
  postgresql  # a throwaway server for the PostgreSQL store tests (tests/tools/pg_temp.sh)
)

missing=()
for p in "${packages[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
[ ${#missing[@]} -eq 0 ] && exit 0

echo "install-deps: installing ${#missing[@]} package(s): ${missing[*]}" >&2
sudo=""
[ "$(id -u)" -ne 0 ] && sudo="sudo"
export DEBIAN_FRONTEND=noninteractive
$sudo apt-get update -qq
# --no-install-recommends keeps PCL from pulling in a desktop stack.
$sudo apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
