#!/usr/bin/env bash
# The whole test suite. pytest exits non-zero when any test fails and 5 when none ran:
# both fail this script (and CI) on purpose.
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/venv.sh"
cd "$root"
exec python -m pytest test -q "$@"
