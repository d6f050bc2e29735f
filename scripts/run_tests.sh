#!/usr/bin/env bash
# Install everything (once) and run the test suite: the full suite, what CI runs (~15 min on 2 cores).
# Arguments go to pytest; the fast tier, every module in a few minutes:
#   bash scripts/run_tests.sh -m "not slow"
set -euo pipefail
. "$(dirname "${BASH_SOURCE[0]}")/setup.sh"
python -m pytest -q -p no:cacheprovider "$@"
