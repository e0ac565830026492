#!/usr/bin/env bash
# The whole test suite, in two phases (docs/development.md):
#   1. every test not marked `serial`, on two pytest-xdist workers, each worker on a ROS
#      domain of its own (test/conftest.py);
#   2. the `serial` tests alone: they measure the node's timing at 1 kHz or load every core
#      on purpose, so they must not share the machine with phase 1.
# Each phase ends with the time per test file and its 15 slowest tests; the last line sums
# both. pytest exits non-zero when any test fails and 5 when none ran: both fail this
# script (and CI) on purpose. Extra arguments run one plain pytest with them instead.
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/venv.sh"
cd "$root"
# The demo report is checked in headless Chromium (test_cli.py): Debian's packages.
if [ ! -x /usr/bin/chromium ] || [ ! -x /usr/bin/chromedriver ]; then
  if command -v apt-get >/dev/null && [ "$(id -u)" = 0 ]; then
    echo "[setup] installing Debian's chromium and chromium-driver for the report check" >&2
    apt-get install -y -q chromium chromium-driver >/dev/null 2>&1 \
      || { apt-get update -q >/dev/null 2>&1 && apt-get install -y -q chromium chromium-driver >/dev/null 2>&1; } \
      || echo "[setup] could not install chromium: the browser check will be skipped" >&2
  fi
fi
if [ -x /usr/bin/chromium ] && [ -x /usr/bin/chromedriver ]; then
  export TISSUE_SIM_REQUIRE_BROWSER=1
fi
if [ "$#" -gt 0 ]; then
  exec python -m pytest "$@"
fi
summary="$(mktemp)"
trap 'rm -f "$summary"' EXIT
export TISSUE_SIM_SUITE_SUMMARY="$summary"
# The machine's reference figure before and after: times scale with it (docs/performance.md).
python bench/bench_core.py --reference | tee -a "$summary.ref"
status=0
# Phase 1's two xdist workers fill both cores, so each runs its fits and diagnoses in its own
# process (TISSUE_SIM_WORKERS=1: forked pools would only add processes) and BLAS on one
# thread (OpenBLAS's spinning second thread took a core from the other worker): on the two
# diagnosis test files 150 s instead of 200 s (docs/development.md).
TISSUE_SIM_WORKERS=1 OPENBLAS_NUM_THREADS=1 \
  python -m pytest test -q -n 2 --dist loadgroup -m 'not serial' --durations=15 || status=$?
python -m pytest test -q -p no:xdist -m serial --durations=15 || { s=$?; [ "$status" -ne 0 ] || status=$s; }
python bench/bench_core.py --reference | tee -a "$summary.ref"
awk '{n += $1; s += $2; printf "phase %d: %d tests in %.0f s\n", NR, $1, $2}
     END {printf "suite: %d tests in %.0f s of pytest (%d min %02d s)\n", n, s, s / 60, s % 60}' \
  "$summary"
# the issue's budget: 7 min at a 1.50 us reference, scaled by this machine's mean reference
awk '{m += $4; k++} END {if (k) printf "reference %.2f us: the 7-min budget here is %.0f s\n", m / k, 420 * m / k / 1.5}' \
  "$summary.ref"
rm -f "$summary.ref"
exit "$status"
