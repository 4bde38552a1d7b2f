#!/usr/bin/env bash
# The test command (README): the whole suite, scenario flights included, on a fresh checkout.
set -uo pipefail
cd "$(dirname "$0")/.."
.venv/bin/python -m pytest -q "$@"
rc=$?
# pytest exit code 5 means no test was collected: that is a failure here, never a pass.
[ "$rc" -eq 5 ] && { echo "test: no tests collected" >&2; exit 1; }
exit "$rc"
