#!/usr/bin/env bash
# One command for a newcomer: set everything up, then run the main job on the simulated rig.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bash "$ROOT/scripts/setup_env.sh"
cd "$ROOT"
exec .venv/bin/lima demo "$@"
