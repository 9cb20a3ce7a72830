#!/usr/bin/env bash
# Builds the waymarkd container image from the binaries already in build/
# (nothing is compiled in the image):
#   1. the runtime packages: every shared library the binaries load (ldd),
#      mapped to its Debian package (dpkg -S); no -dev package gets in;
#   2. a Debian 12 root: debootstrap --variant=minbase bookworm with those
#      packages, from the mirror apt is set up with, imported with podman;
#      the root is cached as a tarball under build/image/ and as the podman
#      image waymark-base:<key>, keyed by the package list, so a second run
#      (also from a fresh build directory on the same machine) skips it;
#   3. podman build of deploy/Containerfile on that base, with the stripped
#      binaries and the web assets (build/web or web/dist, when there).
# Usage: scripts/image.sh [IMAGE]   (default waymark:dev)
# Environment: WAYMARK_BUILD_DIR, WAYMARK_DEBIAN_MIRROR (default: apt's).
# Prints the image name, its size in bytes and the seconds each step took.
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
build_dir="${WAYMARK_BUILD_DIR:-$root/build}"
image="${1:-waymark:dev}"
work="$build_dir/image"
suite=bookworm
# podman as root on these machines: runc, and explicit limits (the
# inherited ones are refused).
podman_run_flags=(--runtime runc --ulimit nofile=1024:1024 --ulimit nproc=4096:4096)

say() { echo "image.sh: $*" >&2; }
die() {
  say "$*"
  exit 1
}

binaries=("$build_dir/server/waymarkd" "$build_dir/client/waymark")
for b in "${binaries[@]}"; do
  [ -x "$b" ] || die "$b is missing: build first (scripts/build.sh)"
done
for tool in podman debootstrap dpkg ldd; do
  command -v "$tool" >/dev/null || die "$tool is not installed (scripts/install-deps.sh installs it)"
done

# The Debian packages that own the shared libraries the binaries load. With
# merged /usr, dpkg may know a file under /lib or /usr/lib, by its link or
# its target: every spelling is asked, in one dpkg query.
runtime_packages() {
  local pairs
  pairs="$(ldd "${binaries[@]}" |
    awk '$2 == "=>" && $3 ~ /^\// {print $3} $1 ~ /^\// && $1 !~ /:$/ {print $1}' | sort -u |
    while read -r lib; do
      real="$(readlink -f "$lib")"
      for s in "$lib" "$real" "${lib#/usr}" "/usr$lib" "${real#/usr}" "/usr$real"; do
        [ "${s#/}" != "$s" ] && echo "$lib $s"
      done
    done)"
  # Most spellings are unknown to dpkg (it then exits 1): only the found count.
  # shellcheck disable=SC2046 # one argument per spelling
  { dpkg-query -S -- $(cut -d' ' -f2 <<<"$pairs" | sort -u) 2>/dev/null || true; } |
    awk -v pairs="$pairs" '
      { i = index($0, ": "); owner[substr($0, i + 2)] = substr($0, 1, i - 1) }
      END {
        n = split(pairs, line, "\n")
        for (k = 1; k <= n; k++) {
          split(line[k], f, " ")
          libs[f[1]] = 1
          if (f[2] in owner && !(f[1] in found)) found[f[1]] = owner[f[2]]
        }
        for (lib in libs) {
          if (!(lib in found)) { print "MISSING " lib; continue }
          m = split(found[lib], pkgs, ", ")
          for (j = 1; j <= m; j++) { sub(/:.*/, "", pkgs[j]); print pkgs[j] }
        }
      }' | sort -u
}

mirror() {
  if [ -n "${WAYMARK_DEBIAN_MIRROR:-}" ]; then
    echo "$WAYMARK_DEBIAN_MIRROR"
    return
  fi
  local found=""
  if compgen -G "/etc/apt/sources.list.d/*.sources" >/dev/null; then
    found="$(awk -v s="$suite" '/^URIs:/ {u = $2} /^Suites:/ {for (i = 2; i <= NF; i++) if ($i == s) {print u; exit}}' \
      /etc/apt/sources.list.d/*.sources)"
  fi
  if [ -z "$found" ] && [ -f /etc/apt/sources.list ]; then
    found="$(awk -v s="$suite" '$1 == "deb" && $3 == s {print $2; exit}' /etc/apt/sources.list)"
  fi
  [ -n "$found" ] || die "no $suite mirror in apt's sources; set WAYMARK_DEBIAN_MIRROR"
  echo "$found"
}

make_base_tarball() {
  local tarball="$1" packages="$2" tree="$work/rootfs.tmp"
  rm -rf "$tree"
  say "debootstrap $suite (minbase) with: $packages"
  debootstrap --variant=minbase --include="$packages" "$suite" "$tree" "$(mirror)" \
    >"$work/debootstrap.log" 2>&1 || die "debootstrap failed; see $work/debootstrap.log"
  # Package caches and indexes are not needed at run time.
  rm -rf "$tree"/var/cache/apt/archives/*.deb "$tree"/var/lib/apt/lists/* \
    "$tree"/usr/share/doc/* "$tree"/usr/share/man/* "$tree"/usr/share/locale/*
  tar --numeric-owner -C "$tree" -cf "$tarball.tmp" .
  mv "$tarball.tmp" "$tarball"
  rm -rf "$tree"
}

mkdir -p "$work"
started=$(date +%s)
packages="$(runtime_packages)"
if grep -q '^MISSING ' <<<"$packages"; then
  die "no Debian package owns $(grep '^MISSING ' <<<"$packages" | cut -d' ' -f2 | paste -sd' ' -)"
fi
packages="$(paste -sd, - <<<"$packages")"
if echo ",$packages," | grep -q -- '-dev,'; then
  die "a -dev package would enter the image: $packages"
fi
key="$(printf '%s %s minbase\n' "$suite" "$packages" | sha256sum | cut -c1-12)"
tarball="$work/base-$key.tar"
base="localhost/waymark-base:$key"
# The base is keyed by its package list: podman may hold it already (from
# another build directory on this machine), else the cached tarball has it.
base_made=cached
if ! podman image exists "$base"; then
  if [ ! -f "$tarball" ]; then
    make_base_tarball "$tarball" "$packages"
    base_made=made
  fi
  podman import --quiet "$tarball" "$base" >/dev/null
fi
base_done=$(date +%s)

context="$work/context"
rm -rf "$context"
mkdir -p "$context/bin" "$context/web"
for b in "${binaries[@]}"; do
  strip --strip-unneeded -o "$context/bin/$(basename "$b")" "$b"
done
for web in "$build_dir/web" "$root/web/dist"; do
  if [ -d "$web" ]; then
    cp -r "$web/." "$context/web/"
    say "web assets from $web"
    break
  fi
done
cp "$root/deploy/Containerfile" "$context/Containerfile"
previous="$(podman image inspect --format '{{.Id}}' "$image" 2>/dev/null || true)"
podman build --quiet --format docker "${podman_run_flags[@]}" --build-arg "BASE=$base" \
  -t "$image" -f "$context/Containerfile" "$context" >/dev/null
done_at=$(date +%s)
# The image this one replaces under the tag, unless a container still uses it.
current="$(podman image inspect --format '{{.Id}}' "$image")"
if [ -n "$previous" ] && [ "$previous" != "$current" ]; then
  podman rmi "$previous" >/dev/null 2>&1 || true
fi

size="$(podman image inspect --format '{{.Size}}' "$image")"
say "$image: $size bytes; base $base_made in $((base_done - started)) s," \
  "image in $((done_at - base_done)) s"
printf '{"image": "%s", "bytes": %s, "base": "%s", "base_s": %d, "build_s": %d}\n' \
  "$image" "$size" "$base_made" $((base_done - started)) $((done_at - base_done))
