#!/usr/bin/env bash
# A throwaway PostgreSQL cluster for the tests.
#
#   tests/postgres.sh start DIR   initialise a cluster in DIR (empty or new),
#                                 start it on a free loopback port, print its
#                                 URL (postgres://cairn@127.0.0.1:PORT/postgres)
#   tests/postgres.sh stop DIR    stop it (and remove DIR)
#   tests/postgres.sh crash DIR   stop it at once, as a crash would
#                                 (pg_ctl --mode immediate), keeping DIR
#   tests/postgres.sh resume DIR  start it again on the same port
#
# It needs Debian's postgresql package (initdb and pg_ctl under
# /usr/lib/postgresql/*/bin); .ci/run installs it when missing. PostgreSQL
# refuses to run as root, so as root the cluster runs as the package's
# `postgres` user. Authentication is `trust` on loopback only: a test
# cluster, never a real one.
set -euo pipefail
cmd="${1:?usage: tests/postgres.sh start|stop DIR}"
dir="${2:?usage: tests/postgres.sh start|stop DIR}"

bindir="$(ls -d /usr/lib/postgresql/*/bin 2>/dev/null | sort -V | tail -n 1 || true)"
if [ -z "$bindir" ] || [ ! -x "$bindir/initdb" ]; then
    echo "tests/postgres.sh: no PostgreSQL server found; install Debian's postgresql package (apt-get install postgresql)" >&2
    exit 1
fi

as_owner() {
    if [ "$(id -u)" -eq 0 ]; then
        runuser -u postgres -- "$@"
    else
        "$@"
    fi
}

case "$cmd" in
start)
    mkdir -p "$dir"
    if [ "$(id -u)" -eq 0 ]; then
        chown postgres "$dir"
        if ! runuser -u postgres -- test -w "$dir"; then
            echo "tests/postgres.sh: the postgres user cannot reach $dir (make its parent directories searchable: chmod o+x)" >&2
            exit 1
        fi
    fi
    port="$(python3 -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')"
    as_owner "$bindir/initdb" --pgdata "$dir/data" --username cairn --auth trust --encoding UTF8 --no-locale >"$dir/initdb.log" 2>&1 \
        || { cat "$dir/initdb.log" >&2; exit 1; }
    as_owner "$bindir/pg_ctl" --pgdata "$dir/data" --log "$dir/postgres.log" --wait --timeout 60 \
        -o "-c listen_addresses=127.0.0.1 -p $port -k $dir -c max_connections=200 -c fsync=on" start >"$dir/pg_ctl.log" 2>&1 \
        || { cat "$dir/pg_ctl.log" "$dir/postgres.log" >&2; exit 1; }
    echo "$port" >"$dir/port"
    echo "postgres://cairn@127.0.0.1:$port/postgres"
    ;;
crash)
    as_owner "$bindir/pg_ctl" --pgdata "$dir/data" --mode immediate --wait stop >/dev/null
    ;;
resume)
    port="$(cat "$dir/port")"
    as_owner "$bindir/pg_ctl" --pgdata "$dir/data" --log "$dir/postgres.log" --wait --timeout 60 \
        -o "-c listen_addresses=127.0.0.1 -p $port -k $dir -c max_connections=200 -c fsync=on" start >"$dir/pg_ctl.log" 2>&1 \
        || { cat "$dir/pg_ctl.log" "$dir/postgres.log" >&2; exit 1; }
    ;;
stop)
    if [ -d "$dir/data" ]; then
        as_owner "$bindir/pg_ctl" --pgdata "$dir/data" --mode fast --wait stop >/dev/null 2>&1 || true
    fi
    rm -rf "$dir"
    ;;
*)
    echo "usage: tests/postgres.sh start|stop|crash|resume DIR" >&2
    exit 2
    ;;
esac
