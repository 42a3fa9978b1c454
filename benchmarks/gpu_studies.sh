#!/usr/bin/env bash
# The four studies of section 3 with the paper preset on one GPU (run after gpu_session.sh on the
# same machine, warp in /tmp/site). Sweeps are resumable: a second call continues where a timed-out
# one stopped, and the cases already in docs/studies_paper_gpu/ (finished on an earlier machine) are
# seeded into the work folder so that only the missing ones run. Tables, trends and plots (no
# histories) come back as one tarball under $OUT.
set -x
export PYTHONPATH=/tmp/site:$PWD PYTHONUNBUFFERED=1 WARP_CACHE_PATH=/tmp/wpcache
[ -d warptrack/kernels ] || cp -r kernels warptrack/kernels
W=${STUDY_ROOT:-/tmp/studies}
budget=${STUDY_BUDGET_S:-540}
t0=$(date +%s)
for s in ${STUDIES:-temperature fastener position speed}; do
  if [ -d docs/studies_paper_gpu/$s/cases ] && [ ! -d $W/$s/cases ]; then
    mkdir -p $W/$s && cp -r docs/studies_paper_gpu/$s/cases $W/$s/
  fi
done
for s in ${STUDIES:-speed temperature fastener position}; do
  left=$(( budget - ($(date +%s) - t0) ))
  [ $left -gt 20 ] || break
  timeout $left python3 -m warptrack sweep $s --preset paper --device cuda:0 --out $W/$s --no-progress 2>&1 | tail -4
done
tar --exclude='histories.*' --exclude='model.npz' --exclude='checkpoint*' -czf $OUT/studies_paper.tgz -C $W . 2>/dev/null
ls -la $OUT
