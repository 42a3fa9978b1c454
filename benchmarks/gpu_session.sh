#!/usr/bin/env bash
# One GPU session (run from a copy of the repository on the device machine, warp installed in
# /tmp/site). Parts run in the order of $PARTS, each time-capped, and none past $DEADLINE (epoch
# seconds; default: 590 s after this script starts):
#   bench   step benchmarks (100k and 1M elements, elastic and Prony)
#   coarse  the default case (coarse, half model) for the GPU-CPU agreement
#   paper   the paper's case (paper preset, full width), timed; if its preload is refused (a device
#           CG that stopped at its iteration cap), again with run.preload_method = amg
#   studies the four studies of section 3 on the paper preset (benchmarks/gpu_studies.sh; all the
#           time left but $RESERVE_S seconds)
#   tests   the CUDA test subset (the tests with a cuda device id, and the graph-capture tests that
#           skip themselves without CUDA)
#   fine    the fine preset (half model) for mesh convergence
#   paper_half  the paper preset's half model (its CPU run is in docs/)
#   blocks  step benchmarks at element-kernel block sizes 64, 128, 256 (SolverConfig.element_block_dim)
#   profile per-kernel GPU time of a paper-preset step, half and full width (profile_paper.py;
#           $PROFILE_WIDTHS), at each solver.short_spring_entries of $PROFILE_SHORTS (default 0)
#   graph   each launch of one paper-preset step timed alone as CUDA-graph nodes, each stream's chain,
#           and the whole step at each STREAMS:SHORT of $GRAPH_VARIANTS (profile_graph.py; $PROFILE_WIDTHS)
#   paper_atomic  the paper's case with solver.force_assembly = "atomic"
#   graded  coarse, paper and fine presets (half model) with mesh.subgrade_grading = $GRADING
#           (default 1.3), for the mesh convergence of issue 6 (presets: $GRADED_PRESETS)
#   preload preload_check.py (device CG against the host's float64 CG) on $PRELOAD_CASES
#           (default "coarse:full paper:full")
#   coarse_full  the coarse case full width (its CPU run: CA mortar acceleration 0.391 g)
#   coarse_full_direct  the same with run.preload_method = direct (the CPU's exact preload)
#   fine2   a uniform 2x refinement of the fine preset (every count doubled, every size halved:
#           refine_preset(fine, every group 2); half model, ~3.0M hexahedra) with mesh.subgrade_grading = $GRADING: the fourth level of
#           the convergence study (cap $FINE2_CAP s, default 520)
#   paper_streams3  the paper's case with solver.streams = 3 (timing)
#   paper_streams   the paper's case with solver.streams = each of $STREAM_SET (default "3 4")
#   paper_short  the paper's case with solver.short_spring_entries = each of $SHORTS (default
#           "8 18": 8 takes the ties one thread per spring and the nodes of up to 8 entries one
#           thread each, 18 also the nodes of 9 to 18 entries; timing against "paper")
#   paper_previous  the paper's case on the presets before 326ff1c (one cell through the CA mortar
#           and the subgrade surface, three through the body): the timing baseline on the same machine
#   cpu_threads  bench_step on the device machine's CPU at 100k elements with SolverConfig.cpu_threads
#           = each of $CPU_THREADS (default "1 2 4 8 16"): how a CPU step scales with host threads
#   pack    the kept runs ($OUT/runs) as one tarball $OUT/runs<k>.tgz and the JSON records and logs as
#           $OUT/results<k>.tgz (a call returns at most 8 files; done at the end anyway when more are left)
#   ncu     Nsight Compute on the element and integrator kernels at $NCU_SIZE elements (default 1M)
#           for each of $NCU_MATERIALS (default "elastic prony"): the text report under $OUT/ncu_*.txt
# Results under $OUT.
set -x
export PYTHONPATH=/tmp/site:$PWD PYTHONUNBUFFERED=1 WARP_CACHE_PATH=/tmp/wpcache
[ -d warptrack/kernels ] || cp -r kernels warptrack/kernels   # source tree importable as installed
DEADLINE=${DEADLINE:-$(( $(date +%s) + 590 ))}
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv
left() { echo $(( DEADLINE - $(date +%s) )); }
cap() {  # cap SECONDS: the smaller of SECONDS and the time left
  local l; l=$(left); [ "$1" -lt "$l" ] && echo "$1" || echo "$l"; }
keep() {  # copy a run's small files (and its plots) under $OUT/runs/$1
  mkdir -p $OUT/runs/$1 && cp /tmp/runs/$1/{summary.json,case.toml,histories.npz} /tmp/runs/$1/*.png $OUT/runs/$1/ 2>/dev/null; }
run_case() {  # run_case LABEL CAP ARGS...: benchmarks/bench_paper.py on cuda:0
  local label=$1 c; c=$(cap "$2"); shift 2
  [ "$c" -gt 10 ] || return 0
  timeout "$c" python3 benchmarks/bench_paper.py --device cuda:0 --window bogie --run-dir /tmp/runs/$label \
    --out $OUT/${label}_cuda0.json "$@" 2>&1 | tee $OUT/${label}.log | tail -3
  keep "$label"
}
refused_preload() {  # refused_preload LABEL: did run_case LABEL stop at a preload that did not converge?
  [ ! -s $OUT/${1}_cuda0.json ] && grep -q "preload: static solve .* did not converge" $OUT/${1}.log 2>/dev/null; }
pack_out() {  # a call returns at most 8 files: the kept runs as runs<k>.tgz, the JSON and logs as
  # results<k>.tgz, k counting the packs (a later pack adds archives, it does not replace them)
  local k loose; k=$(ls $OUT/results*.tgz $OUT/runs*.tgz 2>/dev/null | wc -l)
  [ -d $OUT/runs ] && tar -czf $OUT/runs$k.tgz -C $OUT runs && rm -rf $OUT/runs
  loose=$(cd $OUT && ls *.json *.log 2>/dev/null)
  [ -n "$loose" ] && (cd $OUT && tar -czf results$k.tgz $loose && rm -f $loose)
  return 0
}
for part in ${PARTS:-bench coarse paper tests fine}; do
  [ "$(left)" -gt 10 ] || break
  case $part in
    bench) timeout "$(cap 75)" python3 benchmarks/bench_step.py --device cuda:0 --sizes 100000 1000000 \
             --materials elastic prony --assembly ${ASSEMBLY:-gather} --out $OUT/step_cuda0.json 2>&1 | grep -E "elements|rror" ;;
    coarse) run_case coarse_half 60 --preset coarse --width half ;;
    paper) run_case paper_full 90 --width full   # its plots are kept with the run (keep)
           # a device CG that stopped at its cap is refused (NOTES.md §30): time the run with the AMG host CG
           # (and so the later paper-preset parts: PAPER_PRELOAD)
           if refused_preload paper_full; then PAPER_PRELOAD="--set run.preload_method=amg"
             run_case paper_full_amg 150 --width full $PAPER_PRELOAD; fi ;;
    paper_short) for n in ${SHORTS:-8 18}; do
           run_case paper_full_short$n 90 --width full --set solver.short_spring_entries=$n $PAPER_PRELOAD
         done ;;
    paper_streams3) run_case paper_full_streams3 90 --width full --set solver.streams=3 ;;
    paper_streams) for n in ${STREAM_SET:-3 4}; do
           run_case paper_full_streams$n 90 --width full --set solver.streams=$n $PAPER_PRELOAD
         done ;;
    paper_previous) run_case paper_full_previous 90 --width full --set mesh.ca_cells_z=1 \
             --set mesh.surface_cells_z=1 --set mesh.body_cells_z=3 ;;
    cpu_threads) timeout "$(cap 120)" python3 benchmarks/bench_step.py --device cpu --sizes 100000 \
             --materials elastic prony --cpu-threads ${CPU_THREADS:-1 2 4 8 16} --steps 20 \
             --out $OUT/step_cpu_threads_devicehost.json 2>&1 | grep -E "elements|rror" ;;
    pack) pack_out ;;
    paper_atomic) run_case paper_full_atomic 90 --width full --set solver.force_assembly=atomic ;;
    graded) for pr in ${GRADED_PRESETS:-coarse paper fine}; do
           run_case ${pr}_half_graded 150 --preset $pr --width half --set mesh.subgrade_grading=${GRADING:-1.3}
         done ;;
    preload) for pc in ${PRELOAD_CASES:-coarse:full paper:full}; do
           timeout "$(cap 150)" python3 benchmarks/preload_check.py --device cuda:0 --preset ${pc%%:*} --width ${pc##*:} \
             --out $OUT/preload_${pc%%:*}_${pc##*:}_cuda0.json 2>&1 | cut -c1-600 | grep -vE "^\{|^ "
         done ;;
    coarse_full) run_case coarse_full 60 --preset coarse --width full ;;
    coarse_full_direct) run_case coarse_full_direct 120 --preset coarse --width full --set run.preload_method=direct ;;
    fine2) run_case fine2_half_graded ${FINE2_CAP:-520} --preset fine --width half --set mesh.subgrade_grading=${GRADING:-1.3} \
             --set mesh.rail_cells_per_fastener=24 --set mesh.rail_web_cells=8 --set mesh.track_cells_per_fastener=8 \
             --set mesh.lateral_division=8 --set mesh.subgrade_dy_m=0.3125 \
             --set mesh.boss_radial_cells=8 --set mesh.notch_radial_cells=8 \
             --set mesh.slab_cells_z=8 --set mesh.ca_cells_z=8 --set mesh.base_cells_z=8 --set mesh.surface_cells_z=8 \
             --set mesh.bottom_cells_z=8 --set mesh.body_cells_z=8 ;;
    paper_half) run_case paper_half 70 --preset paper --width half ;;
    fine) run_case fine_half 150 --preset fine --width half ;;
    tests) timeout "$(cap ${TEST_TIMEOUT:-120})" python3 -m pytest -q -m "not slow" -k "cuda or graph_capturable" -p no:cacheprovider \
             tests/test_core.py tests/test_static.py tests/test_precision.py tests/test_hourglass.py \
             tests/test_vehicle_model.py tests/test_io.py tests/test_vehicle_track.py tests/test_run.py \
             tests/test_springs.py 2>&1 | tee $OUT/tests_cuda.log | tail -15 ;;
    studies) STUDY_BUDGET_S=$(( $(left) - 10 - ${RESERVE_S:-0} )) bash benchmarks/gpu_studies.sh ;;
    blocks) timeout "$(cap 200)" python3 benchmarks/bench_step.py --device cuda:0 --sizes 100000 1000000 \
             --materials elastic prony --block-dims ${BLOCK_DIMS:-64 128 256} --out $OUT/step_blocks_cuda0.json 2>&1 | grep -E "elements|rror" ;;
    profile) for w in ${PROFILE_WIDTHS:-half full}; do for n in ${PROFILE_SHORTS:-0}; do
           timeout "$(cap 120)" python3 benchmarks/profile_paper.py --device cuda:0 --width $w \
             --set solver.short_spring_entries=$n $PAPER_PRELOAD \
             --out $OUT/profile_paper_${w}_short${n}_cuda0.json 2>&1 | grep -E "us/step|ms_per_step|rror"
         done; done ;;
    graph) for w in ${PROFILE_WIDTHS:-half full}; do
           timeout "$(cap 150)" python3 benchmarks/profile_graph.py --device cuda:0 --width $w \
             --variants ${GRAPH_VARIANTS:-4:8 4:8:defer 2:8 2:8:defer} --out $OUT/graph_paper_${w}_cuda0.json 2>&1 | grep -E " us|rror"
         done ;;
    ncu) for m in ${NCU_MATERIALS:-elastic prony}; do
           timeout "$(cap 120)" ${NCU:-$(command -v ncu || ls /opt/nvidia/nsight-compute/*/ncu 2>/dev/null | head -1)} --clock-control none -k regex:"eval_hex8|integrate_nodes" -s 4 -c 2 \
             --set full python3 benchmarks/profile_kernels.py --device cuda:0 --size ${NCU_SIZE:-1000000} --material $m \
             > $OUT/ncu_${m}_${NCU_SIZE:-1000000}.txt 2>&1; tail -5 $OUT/ncu_${m}_${NCU_SIZE:-1000000}.txt
         done ;;
    *) echo "unknown part $part" ;;
  esac
done
# past the deadline the loop skips "pack": more than 8 files would not all come back
[ "$(find $OUT -type f | wc -l)" -gt 8 ] && pack_out
ls -R $OUT | head -60
