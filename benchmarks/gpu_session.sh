#!/usr/bin/env bash
# One GPU session (run from a copy of the repository on the device machine, warp installed in
# /tmp/site). In order of priority, each step time-capped: step benchmarks, the default case
# (coarse) for the GPU-CPU agreement, the paper's case (full width, timed), the fine preset (half
# model) for mesh convergence, the CUDA test subset, and (PAPER_HALF=1) the paper preset's half
# model (its CPU run is in docs/). Results under $OUT.
set -x
export PYTHONPATH=/tmp/site PYTHONUNBUFFERED=1 WARP_CACHE_PATH=/tmp/wpcache
[ -d warptrack/kernels ] || cp -r kernels warptrack/kernels   # source tree importable as installed
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv
timeout 75 python3 benchmarks/bench_step.py --device cuda:0 --sizes 100000 1000000 --materials elastic prony --out $OUT/step_cuda0.json 2>&1 | grep -E "elements|rror"
keep() {  # copy a run's small files under $OUT/runs/$1
  mkdir -p $OUT/runs/$1 && cp /tmp/runs/$1/{summary.json,case.toml,histories.npz} $OUT/runs/$1/ 2>/dev/null; }
timeout 60 python3 benchmarks/bench_paper.py --device cuda:0 --preset coarse --width half --window bogie --run-dir /tmp/runs/coarse_half --out $OUT/coarse_half_cuda0.json 2>&1 | tail -3; keep coarse_half
timeout ${PAPER_TIMEOUT:-90} python3 benchmarks/bench_paper.py --device cuda:0 --width full --window bogie --run-dir /tmp/runs/paper_full --out $OUT/paper_full_cuda0.json 2>&1 | tail -3; keep paper_full
cp /tmp/runs/paper_full/figure10_histories.png $OUT/ 2>/dev/null
timeout ${FINE_TIMEOUT:-120} python3 benchmarks/bench_paper.py --device cuda:0 --preset fine --width half --window bogie --run-dir /tmp/runs/fine_half --out $OUT/fine_half_cuda0.json 2>&1 | tail -3; keep fine_half
timeout ${TEST_TIMEOUT:-120} python3 -m pytest -q -m "not slow" -k "cuda" -p no:cacheprovider \
  tests/test_core.py tests/test_static.py tests/test_precision.py tests/test_hourglass.py tests/test_vehicle_model.py \
  tests/test_io.py tests/test_vehicle_track.py 2>&1 | tee $OUT/tests_cuda.log | tail -15
[ -n "$PAPER_HALF" ] && { timeout 70 python3 benchmarks/bench_paper.py --device cuda:0 --preset paper --width half --window bogie --run-dir /tmp/runs/paper_half --out $OUT/paper_half_cuda0.json 2>&1 | tail -3; keep paper_half; }
ls -R $OUT | head -40
