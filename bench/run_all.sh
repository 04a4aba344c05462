#!/usr/bin/env bash
# Runs every benchmark once with its default settings and keeps each one's printed report in OUT_DIR
# (default bench-results/). About 6 minutes on this project's 2-core machine; run it on a quiet machine,
# since the figures move with the load (each report prints the load average it ran under).
#   bash bench/run_all.sh [OUT_DIR]
set -uo pipefail
cd "$(dirname "$0")/.."
out=${1:-bench-results}
mkdir -p "$out"
py=.venv/bin/python
export MUJOCO_GL=${MUJOCO_GL:-egl}
status=0
for cmd in \
  "bench_ik.py" \
  "bench_gait_tick.py" \
  "bench_control_loop.py --seconds 10 --load vision" \
  "bench_command_latency.py --seconds 10" \
  "bench_vision.py --seconds 30" \
  "bench_match_bands.py --frames 1200" \
  "bench_codec.py" \
  "bench_sim.py" \
  "bench_console.py --seconds 10" \
  "bench_recording.py"; do
  name=${cmd%%.py*}
  echo "== $cmd"
  if ! $py bench/$cmd > "$out/$name.txt" 2>&1; then
    echo "   FAILED (see $out/$name.txt)"; status=1
  else
    tail -n 3 "$out/$name.txt" | sed 's/^/   /'
  fi
done
exit $status
