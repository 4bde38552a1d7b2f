#!/usr/bin/env bash
# The test command (README, CI): the lint, then every test but the few marked `slow` — the quick tier,
# the scenario flights in asv sim and the flights against the real PX4 SITL (../shared/px4-sitl).
#   bash scripts/test.sh            what CI runs (about 24 min on 2 cores)
#   bash scripts/test.sh --all      the `slow` scenario suites too
#   bash scripts/test.sh ARGS...    extra pytest arguments (e.g. -x, -k NAME)
# Plain `pytest` is the quick tier only (about 7 min): see tests/conftest.py.
set -uo pipefail
cd "$(dirname "$0")/.."
marks="not slow"
if [ "${1:-}" = "--all" ]; then
  marks=""
  shift
fi
.venv/bin/python -m ruff check . || { echo "test: ruff found problems (ruff check --fix . mends many)" >&2; exit 1; }
if [ -n "$marks" ]; then
  .venv/bin/python -m pytest -q -m "$marks" --durations=15 "$@"
else
  .venv/bin/python -m pytest -q -m "scenario or px4 or not scenario" --durations=15 "$@"
fi
rc=$?
# pytest exit code 5 means no test was collected: that is a failure here, never a pass.
[ "$rc" -eq 5 ] && { echo "test: no tests collected" >&2; exit 1; }
exit "$rc"
