#!/usr/bin/env bash
# The main job: set up, then the ICEX20 replay report (tables, anomaly events, per-event CSV and a figure in out/).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
mkdir -p out
.venv/bin/vo warmup
.venv/bin/vo replay --progress --csv out/replay_events.csv --plot out/replay_errors.png "$@"
