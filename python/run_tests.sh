#!/usr/bin/env bash
# The Python tests, against the real cairn-server binary (build it first:
# cargo build --workspace --bins --features cairn-client/rerun,cairn-sim/rerun,
# as tests/run.sh does; the tests find it at
# target/debug/cairn-server or $CAIRN_SERVER_BIN).
#
# The interpreter is $CAIRN_PYTHON if set. Otherwise the script uses the
# repository's .venv, creating it on first use with python3 -m venv and
# installing the pinned python/requirements-test.txt into it (again
# whenever that file changes), so that on a fresh machine this script is
# all the set-up the tests need. The package is reinstalled from this
# checkout every time, so the stubs under test are generated from the
# proto/ beside them.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
repo="$(dirname "$here")"
requirements="$here/requirements-test.txt"
py="${CAIRN_PYTHON:-}"
if [ -z "$py" ]; then
    venv="$repo/.venv"
    py="$venv/bin/python"
    if [ ! -x "$py" ]; then
        echo "python/run_tests.sh: creating $venv" >&2
        python3 -m venv "$venv"
    fi
    stamp="$venv/.cairn-test-requirements"
    if ! cmp -s "$requirements" "$stamp"; then
        echo "python/run_tests.sh: installing $requirements into $venv" >&2
        "$py" -m pip install --quiet --disable-pip-version-check -r "$requirements"
        cp "$requirements" "$stamp"
    fi
fi

"$py" -m pip install --quiet --disable-pip-version-check --no-deps --no-build-isolation --force-reinstall "$here"

cd "$repo"
set +e
"$py" -m pytest python/tests "$@"
rc=$?
set -e
if [ "$rc" -eq 5 ]; then
    echo "python/run_tests.sh: pytest collected no tests, which counts as a failure" >&2
    exit 1
fi
exit "$rc"
