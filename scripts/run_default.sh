#!/usr/bin/env bash
# Install everything and run the default job (for now: the scripted toy-robot demo).
set -euo pipefail
. "$(dirname "${BASH_SOURCE[0]}")/setup.sh"
python examples/demo.py "$@"
