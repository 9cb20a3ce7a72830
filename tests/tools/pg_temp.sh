#!/bin/sh
# A throwaway PostgreSQL server for the store tests.
#   pg_temp.sh start STATE   creates a fresh cluster in a new directory under
#                            /tmp, starts it and writes its connection URI to
#                            the file STATE (the directory to STATE.dir)
#   pg_temp.sh stop STATE    stops that server and removes its directory
# The server listens on a Unix socket in its own directory only (no TCP at
# all) and trusts the local user `waymark`. It is thrown away afterwards, so
# it runs without fsync and stops without a checkpoint: the store tests check
# what a killed client leaves behind, not a power cut. Run as root, the cluster belongs
# to the `postgres` system user (PostgreSQL refuses to run as root).
set -eu
command="$1"
state="$2"

bin=$(ls -d /usr/lib/postgresql/*/bin 2>/dev/null | sort -V | tail -n 1)
if [ -z "$bin" ] || [ ! -x "$bin/initdb" ]; then
  echo "pg_temp.sh: no PostgreSQL server found under /usr/lib/postgresql (package postgresql)" >&2
  exit 1
fi

as_owner() {
  if [ "$(id -u)" = 0 ]; then runuser -u postgres -- "$@"; else "$@"; fi
}

case "$command" in
  start)
    dir=$(mktemp -d /tmp/waymark-pg.XXXXXX)
    [ "$(id -u)" = 0 ] && chown postgres "$dir"
    echo "$dir" >"$state.dir"
    as_owner "$bin/initdb" -D "$dir/data" -U waymark -A trust -E UTF8 --no-sync \
      >"$dir/initdb.log" 2>&1 || { cat "$dir/initdb.log" >&2; exit 1; }
    as_owner "$bin/pg_ctl" -D "$dir/data" -l "$dir/server.log" -w -t 60 \
      -o "-c listen_addresses= -k $dir -p 5432 -c fsync=off -c full_page_writes=off" start >/dev/null ||
      { cat "$dir/server.log" >&2; exit 1; }
    echo "postgresql://waymark@/postgres?host=$dir&port=5432" >"$state"
    ;;
  stop)
    [ -f "$state.dir" ] || exit 0
    dir=$(cat "$state.dir")
    if [ -d "$dir/data" ]; then
      as_owner "$bin/pg_ctl" -D "$dir/data" -m immediate -w -t 60 stop >/dev/null 2>&1 || true
    fi
    case "$dir" in /tmp/waymark-pg.*) rm -rf "$dir" ;; esac
    rm -f "$state" "$state.dir"
    ;;
  *)
    echo "usage: pg_temp.sh start|stop STATE_FILE" >&2
    exit 2
    ;;
esac
