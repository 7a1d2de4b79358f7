#!/usr/bin/env bash
# The Python tests, against the real cairn-server binary (build it first:
# cargo build --workspace --bins; the tests find it at
# target/debug/cairn-server or $CAIRN_SERVER_BIN).
#
# The interpreter is $CAIRN_PYTHON, else the repository's .venv, else
# python3; it needs python/requirements-test.txt installed (.ci/run does
# that). The package is reinstalled from this checkout first, so the stubs
# under test are generated from the proto/ beside them.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
repo="$(dirname "$here")"
py="${CAIRN_PYTHON:-}"
if [ -z "$py" ]; then
    if [ -x "$repo/.venv/bin/python" ]; then py="$repo/.venv/bin/python"; else py=python3; fi
fi

"$py" -m pip install --quiet --no-deps --no-build-isolation --force-reinstall "$here"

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
