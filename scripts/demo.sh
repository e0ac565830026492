#!/usr/bin/env bash
# Main job: run the embedded default demo (no arguments needed).
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/venv.sh"
exec tissue-sim demo "$@"
