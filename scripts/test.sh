#!/usr/bin/env bash
# Set up, then run the whole test suite (11-17 minutes on 2 cores, plus the set-up on a fresh machine; see README).
# It prints how long it all took.
set -euo pipefail
started=$SECONDS
trap 'echo "scripts/test.sh: $(( (SECONDS - started) / 60 )) min $(( (SECONDS - started) % 60 )) s" >&2' EXIT
cd "$(dirname "$0")/.."
bash scripts/setup.sh
# The tmux test of the console drives a real terminal; install tmux where we may (CI runs as root on Debian).
if ! command -v tmux >/dev/null 2>&1 && command -v apt-get >/dev/null 2>&1 && [ "$(id -u)" = 0 ]; then
    (apt-get update -qq && apt-get install -y -qq tmux) >/dev/null 2>&1 || echo "tmux could not be installed: its test will skip"
fi
# Compile the numba kernels into the on-disk cache first, so no timed hardware-in-the-loop test pays for it.
.venv/bin/vo warmup
.venv/bin/python -m pytest "$@"
