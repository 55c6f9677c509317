#!/usr/bin/env bash
# Provision a local PostgreSQL server for the test suite (idempotent).
#   - installs the Debian "postgresql" package when missing (needs root and apt-get)
#   - starts the cluster
#   - creates role "telerehab" (password from $TELEREHAB_PG_PASSWORD, default "telerehab")
#     with CREATEDB, and database "telerehab_test" owned by it
# Prints the URL to export as TELEREHAB_TEST_POSTGRES_URL on the last line of stdout.
set -euo pipefail

ROLE="${TELEREHAB_PG_ROLE:-telerehab}"
PASSWORD="${TELEREHAB_PG_PASSWORD:-telerehab}"
DATABASE="${TELEREHAB_PG_DATABASE:-telerehab_test}"
HOST=127.0.0.1
log() { echo "provision_postgres: $*" >&2; }

if ! ls /usr/lib/postgresql/*/bin/pg_ctl >/dev/null 2>&1; then
  if [ "$(id -u)" -ne 0 ]; then log "PostgreSQL is missing and we are not root"; exit 1; fi
  log "installing postgresql with apt-get"
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -qq >&2
  apt-get install -y -qq postgresql >&2
fi

VERSION="$(ls /usr/lib/postgresql | sort -V | tail -1)"
if ! pg_lsclusters -h 2>/dev/null | grep -q "^$VERSION "; then
  log "creating cluster $VERSION/main"
  pg_createcluster "$VERSION" main >&2
fi
if ! pg_lsclusters -h | awk -v v="$VERSION" '$1 == v && $2 == "main"' | grep -q online; then
  log "starting cluster $VERSION/main"
  pg_ctlcluster "$VERSION" main start >&2
fi
PORT="$(pg_lsclusters -h | awk -v v="$VERSION" '$1 == v && $2 == "main" {print $3}')"

as_postgres() {
  if [ "$(id -u)" -eq 0 ]; then su postgres -c "$*"; else sh -c "$*"; fi
}
psql_admin() { as_postgres "psql -p $PORT -v ON_ERROR_STOP=1 -tAq -c \"$1\""; }

for _ in $(seq 1 30); do
  if as_postgres "pg_isready -q -p $PORT"; then break; fi
  sleep 1
done

if [ "$(psql_admin "SELECT 1 FROM pg_roles WHERE rolname = '$ROLE'")" != "1" ]; then
  log "creating role $ROLE"
  psql_admin "CREATE ROLE $ROLE LOGIN CREATEDB PASSWORD '$PASSWORD'"
else
  psql_admin "ALTER ROLE $ROLE LOGIN CREATEDB PASSWORD '$PASSWORD'"
fi
if [ "$(psql_admin "SELECT 1 FROM pg_database WHERE datname = '$DATABASE'")" != "1" ]; then
  log "creating database $DATABASE"
  psql_admin "CREATE DATABASE $DATABASE OWNER $ROLE"
fi

echo "postgresql+psycopg://$ROLE:$PASSWORD@$HOST:$PORT/$DATABASE"
