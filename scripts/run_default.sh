#!/usr/bin/env bash
# Install everything and run the default job: SAC with RAPS vs raw actions on Metaworld drawer-open
# from state (15 minutes per run, both side by side), then print both success rates and write the plot.
set -euo pipefail
. "$(dirname "${BASH_SOURCE[0]}")/setup.sh"
python examples/default_job.py "$@"
