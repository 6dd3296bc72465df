#!/usr/bin/env bash
# Regenerates every sample log (deterministic: same seeds, same bytes of data).
set -euo pipefail
cd "$(dirname "$0")"
navtool simulate drive --seed 42 --duration 600 --outages 2 -o drive.mcap
navtool simulate tumble --seed 7 --profile raw -o tumble.mcap
navtool simulate mag-sphere --seed 8 --profile raw -o mag_sphere.mcap
navtool simulate gyro-turns --seed 9 --profile raw -o gyro_turns.bag
