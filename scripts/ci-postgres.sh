#!/usr/bin/env bash
# Starts a throwaway PostgreSQL server for the test suite and prints its database URL.
#
#   export DEIXIS_TEST_POSTGRES=$(scripts/ci-postgres.sh)
#
# Installs PostgreSQL from Debian's packages when no server binaries are found (as root with
# apt-get), initialises a cluster in $DEIXIS_CI_PG_DIR (default /tmp/deixis-ci-postgres),
# starts it on 127.0.0.1 on a free port (as the `postgres` user when run as root, since the
# server refuses to run as root), creates the database `deixis` and prints
# postgresql+psycopg://postgres@127.0.0.1:PORT/deixis on stdout; everything else goes to stderr.
# Idempotent: a second run finds the running server and prints the same URL.
# Stop it with: scripts/ci-postgres.sh stop
# The cluster is for tests only: trust authentication on loopback, fsync off.
set -euo pipefail

PG_DIR=${DEIXIS_CI_PG_DIR:-/tmp/deixis-ci-postgres}
DATA=$PG_DIR/data
DATABASE=deixis
SUPERUSER=postgres

say() { echo "ci-postgres: $*" >&2; }
die() { say "$*"; exit 1; }

find_bindir() {
  local dir
  for dir in $(ls -d /usr/lib/postgresql/*/bin 2>/dev/null | sort -V -r); do
    [ -x "$dir/initdb" ] && [ -x "$dir/pg_ctl" ] && { echo "$dir"; return 0; }
  done
  command -v pg_ctl >/dev/null 2>&1 && [ -x "$(dirname "$(command -v pg_ctl)")/initdb" ] \
    && { dirname "$(readlink -f "$(command -v pg_ctl)")"; return 0; }
  return 1
}

install_postgres() {
  [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1 \
    || die "no PostgreSQL server binaries found; install them with: sudo apt-get install postgresql"
  say "installing PostgreSQL from the Debian packages ..."
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -qq >/dev/null || true
  # policy-rc.d-less containers may try to start the packaged cluster; that is harmless.
  apt-get install -y -qq --no-install-recommends postgresql >/dev/null
}

# Run a command as the cluster's owner: `postgres` when we are root, else ourselves.
as_owner() {
  if [ "$(id -u)" = 0 ]; then
    id postgres >/dev/null 2>&1 || useradd --system --home-dir "$PG_DIR" --shell /bin/sh postgres
    chown -R postgres: "$PG_DIR"
    su postgres -s /bin/sh -c "$(printf '%q ' "$@")"
  else
    "$@"
  fi
}

# A free port on 127.0.0.1: the one used last time if it is still free (the URL stays the same).
free_port() {
  local python previous
  python=$(command -v python3 || command -v python) || die "python3 is needed to find a free port"
  previous=$(cat "$PG_DIR/port" 2>/dev/null || echo 0)
  "$python" - "$previous" <<'PY'
import socket, sys
for port in (int(sys.argv[1]), 0):
    try:
        with socket.socket() as s:
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as the server binds
            s.bind(("127.0.0.1", port))
            print(s.getsockname()[1])
            break
    except OSError:
        continue
PY
}

url() { echo "postgresql+psycopg://$SUPERUSER@127.0.0.1:$(cat "$PG_DIR/port")/$DATABASE"; }

running() { [ -f "$PG_DIR/port" ] && [ -d "$DATA" ] && as_owner "$BIN/pg_ctl" -D "$DATA" status >/dev/null 2>&1; }

init_cluster() {
  say "initialising a cluster in $DATA"
  rm -rf "$DATA"
  mkdir -p "$PG_DIR"
  as_owner "$BIN/initdb" -D "$DATA" -U "$SUPERUSER" --auth=trust --encoding=UTF8 \
    --locale=C.UTF-8 >/dev/null 2>&1 \
    || as_owner "$BIN/initdb" -D "$DATA" -U "$SUPERUSER" --auth=trust --encoding=UTF8 --locale=C >/dev/null
}

start_cluster() {
  local port
  port=$(free_port)
  echo "$port" > "$PG_DIR/port"
  mkdir -p "$PG_DIR/socket"
  say "starting PostgreSQL on 127.0.0.1:$port"
  as_owner "$BIN/pg_ctl" -D "$DATA" -l "$PG_DIR/server.log" -w -t 60 start -o \
    "-c listen_addresses=127.0.0.1 -p $port -k $PG_DIR/socket -c max_connections=300 \
     -c fsync=off -c synchronous_commit=off -c full_page_writes=off" >/dev/null \
    || { tail -n 20 "$PG_DIR/server.log" >&2; die "PostgreSQL did not start (log: $PG_DIR/server.log)"; }
}

create_database() {
  local exists
  exists=$(as_owner "$BIN/psql" -h 127.0.0.1 -p "$(cat "$PG_DIR/port")" -U "$SUPERUSER" -d postgres \
    -tAc "SELECT 1 FROM pg_database WHERE datname = '$DATABASE'")
  [ "$exists" = 1 ] || as_owner "$BIN/createdb" -h 127.0.0.1 -p "$(cat "$PG_DIR/port")" \
    -U "$SUPERUSER" "$DATABASE"
}

BIN=$(find_bindir) || { install_postgres; BIN=$(find_bindir) || die "PostgreSQL installed but no initdb found"; }

if [ "${1:-start}" = stop ]; then
  running && as_owner "$BIN/pg_ctl" -D "$DATA" -m fast stop >/dev/null && say "stopped"
  exit 0
fi

if ! running; then
  [ -f "$DATA/PG_VERSION" ] || init_cluster
  start_cluster
fi
create_database
url
