#!/usr/bin/env bash
# Install everything and run the test suite (what CI runs).
set -euo pipefail
. "$(dirname "${BASH_SOURCE[0]}")/setup.sh"
python -m pytest -q -p no:cacheprovider "$@"
