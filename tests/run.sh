#!/usr/bin/env bash
# The whole test suite, the README's test command:
#   0. check that the Rerun recordings stay optional: without the `rerun`
#      features nothing of Rerun is in the dependency graph;
#   1. build every binary (the end-to-end tests start them), with the
#      `rerun` features of cairn-client and cairn-sim, so that everything
#      below tests them too (docs/VISUALIZE.md);
#   2. start a throwaway PostgreSQL cluster (tests/postgres.sh) on a free
#      loopback port, stopped again on exit, and export its URL as
#      CAIRN_TEST_POSTGRES;
#   3. the Rust tests: unit, property and end-to-end on SQLite, and the
#      PostgreSQL-only ones (two replicas on one database, an outage);
#   4. the end-to-end suite again with every server on PostgreSQL
#      (CAIRN_TEST_BACKEND=postgres);
#   5. the Python tests (python/run_tests.sh sets up its own virtualenv).
# It needs Debian's postgresql package; .ci/run installs it when missing.
set -euo pipefail
cd "$(dirname "$0")/.."

if cargo tree --workspace -e normal,build --prefix none | grep -q '^re_sdk '; then
    echo "tests/run.sh: re_sdk is in the default build; the rerun features must keep it optional" >&2
    exit 1
fi
features=(--features cairn-client/rerun,cairn-sim/rerun)

# --tests too: the binaries then share one build of the dependencies with
# `cargo test` below (dev-dependencies change the features they resolve).
cargo build --workspace --bins --tests "${features[@]}"

pgroot="$(mktemp -d)"
# The cluster may run as the postgres user (PostgreSQL refuses root).
chmod 755 "$pgroot"
trap 'tests/postgres.sh stop "$pgroot/pg"; rm -rf "$pgroot"' EXIT
CAIRN_TEST_POSTGRES="$(tests/postgres.sh start "$pgroot/pg")"
export CAIRN_TEST_POSTGRES
echo "tests/run.sh: PostgreSQL for the tests at $CAIRN_TEST_POSTGRES" >&2

cargo test --workspace "${features[@]}"
echo "tests/run.sh: the end-to-end suite again, on PostgreSQL" >&2
CAIRN_TEST_BACKEND=postgres cargo test -p cairn-tests
python/run_tests.sh
