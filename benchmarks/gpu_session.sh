#!/usr/bin/env bash
# One GPU session (run from a copy of the repository on the device machine, warp installed in
# /tmp/site): CUDA test suite, step benchmarks, the default (coarse) case for CPU agreement and the
# paper case. Results under $OUT.
set -x
export PYTHONPATH=/tmp/site PYTHONUNBUFFERED=1 WARP_CACHE_PATH=/tmp/wpcache
[ -d warptrack/kernels ] || cp -r kernels warptrack/kernels   # source tree importable as installed
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv
timeout ${TEST_TIMEOUT:-150} python3 -m pytest -q -m "not slow" -k "cuda or agree" -p no:cacheprovider \
  tests/test_core.py tests/test_static.py tests/test_hourglass.py tests/test_vehicle_model.py tests/test_io.py \
  tests/test_vehicle_track.py 2>&1 | tee $OUT/tests_cuda.log | tail -15
timeout 90 python3 benchmarks/bench_step.py --device cuda:0 --sizes 10000 100000 1000000 --materials elastic prony --out $OUT/step_cuda0.json 2>&1 | grep -E "elements|rror"
timeout 40 python3 benchmarks/bench_step.py --device cuda:0 --sizes 100000 1000000 --materials elastic --hourglass enhanced --out $OUT/step_cuda0_enhanced.json 2>&1 | grep -E "elements|rror"
# the default case (coarse preset, half model) on the GPU: compared with docs/table8_coarse_cpu.json
timeout 90 python3 benchmarks/bench_paper.py --device cuda:0 --preset coarse --width half --window bogie --run-dir /tmp/run_coarse --out $OUT/coarse_cuda0.json 2>&1 | tail -5
cp /tmp/run_coarse/summary.json $OUT/coarse_summary.json 2>/dev/null
timeout ${PAPER_TIMEOUT:-120} python3 benchmarks/bench_paper.py --device cuda:0 --width full --window bogie --run-dir /tmp/run_paper --out $OUT/paper_cuda0.json 2>&1 | tail -5
cp /tmp/run_paper/summary.json $OUT/paper_summary.json 2>/dev/null
cp /tmp/run_paper/figure10_histories.png $OUT/ 2>/dev/null
