#!/usr/bin/env bash
# RMR speed (issue 6, must-show 5), all in one run on this machine:
#  1. build/bench/rmr_bench: the dense SOCP solve and the end-to-end live frame (RmrStream::push), warm-started
#     along a 10 s abduction at 100 Hz with 2 kg at the brace — median / p99 per frame (Google Benchmark).
#  2. cuffwatch-rmr on the same motion and load (bench/rmr/make_motion.py) exporting every frame's problem with our
#     solve time, then tools/rmr_slsqp.py solving the identical frames the way the authors' Python does (SciPy
#     SLSQP) — and the ratio of the two per-frame medians.
# Results: bench/results/rmr_bench.json, bench/results/rmr_scipy_summary.json. Usage: bench/rmr/run.sh
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
root="$(cd "$here/../.." && pwd)"
build="${CW_BUILD_DIR:-$root/build}"
model="$root/../shared/models/right_arm_GH_full_scaled_preservingMass_muscles.osim"
work="$(mktemp -d /tmp/cuffwatch-rmr-bench-XXXXXX)"
trap 'rm -rf "$work"' EXIT
mkdir -p "$root/bench/results"

"$build/bench/rmr_bench" --benchmark_out="$root/bench/results/rmr_bench.json" --benchmark_out_format=json

/usr/bin/python3 "$here/make_motion.py" "$work/motion.sto" "$work/loads.sto"
"$build/tools/cuffwatch-rmr" "$model" --motion "$work/motion.sto" --loads "$work/loads.sto" --load-body ulna \
  --out-prefix "$work/run" --export-frames "$work/frames.jsonl"
/usr/bin/python3 "$root/tools/rmr_slsqp.py" "$work/frames.jsonl" --out "$work/scipy.jsonl" \
  --summary "$root/bench/results/rmr_scipy_summary.json"
echo "summary: bench/results/rmr_scipy_summary.json"
