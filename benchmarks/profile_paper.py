"""Where the time of one step of a track case goes: per-kernel GPU time over a few record chunks.

    python benchmarks/profile_paper.py [--device cuda:0] [--preset paper] [--width half]
                                       [--chunks 20] [--out benchmarks/results/profile_<preset>_<width>.json]

Builds and preloads the case of ``warptrack run`` (300 km/h, 20 °C, 50 kN/mm, class 6), then runs
``--chunks`` record intervals twice: once launched one by one under Warp's activity timer (CUDA
events per kernel: name, launches, total and mean time), once replayed from CUDA graphs
(:class:`warptrack.runner.ChunkRunner`) for the wall time per step. The difference between the
graph's ms/step and the sum of the kernels' times is what the replay itself costs.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections import defaultdict
from pathlib import Path

import warp as wp

sys.path.insert(0, str(Path(__file__).parent))
from harness import environment, write_json  # noqa: E402

from warptrack import scenario as sc_mod  # noqa: E402
from warptrack.case import load_case, parse_set_options  # noqa: E402
from warptrack.runner import ChunkRunner, Recorder  # noqa: E402


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--device", default="cuda:0")
    p.add_argument("--preset", default="paper")
    p.add_argument("--width", default="half", choices=["half", "full"])
    p.add_argument("--chunks", type=int, default=20)
    p.add_argument("--set", action="append", default=[])
    p.add_argument("--out", default=None)
    args = p.parse_args(argv)
    wp.config.quiet = True
    wp.init()
    case = load_case(None, {"track.preset": args.preset, "track.model_width": args.width,
                            "run.device": args.device, **parse_set_options(args.set)})
    sc = sc_mod.build_scenario(case)
    model = sc.model
    a, b = model.state(record_stress=True), model.state(record_stress=True)
    recorder = Recorder(model, sc.probes, 4 * args.chunks + 4, sc.extras,
                        envelope_hexes=model.mesh.hex_set("ca_mortar"))
    sc_mod.preload(sc, a)
    b.assign(a)
    k = case.record_every
    eager = ChunkRunner(sc.solver, sc.control, sc.dt, recorder, graph=False)
    a, b = eager(a, b, k)  # compile
    wp.synchronize_device(model.device)
    wp.timing_begin(cuda_filter=wp.TIMING_KERNEL)
    t0 = time.perf_counter()
    for _ in range(args.chunks):
        a, b = eager(a, b, k)
    wp.synchronize_device(model.device)
    t_eager = time.perf_counter() - t0
    results = wp.timing_end()
    per = defaultdict(lambda: [0, 0.0])
    for r in results:
        name = r.name.split("_cuda_kernel")[0] if r.name else "?"
        per[name][0] += 1
        per[name][1] += r.elapsed
    steps = args.chunks * k
    kernels = sorted(({"kernel": n, "launches": c, "ms_total": t, "us_per_step": 1e3 * t / steps}
                      for n, (c, t) in per.items()), key=lambda x: -x["ms_total"])
    graph = ChunkRunner(sc.solver, sc.control, sc.dt, recorder, graph=True)
    a, b = graph(a, b, k)  # capture
    wp.synchronize_device(model.device)
    t0 = time.perf_counter()
    for _ in range(args.chunks):
        a, b = graph(a, b, k)
    wp.synchronize_device(model.device)
    t_graph = time.perf_counter() - t0
    rec = {"elements": model.hex_count, "nodes": model.node_count, "connectors": model.connector_count,
           "absorbing_faces": model.face_count, "record_every": k, "steps": steps,
           "eager_ms_per_step": 1e3 * t_eager / steps, "graph_ms_per_step": 1e3 * t_graph / steps,
           "kernel_sum_us_per_step": sum(x["us_per_step"] for x in kernels), "kernels": kernels}
    for x in kernels:
        print(f"{x['kernel']:48} {x['launches']:7d} launches {x['us_per_step']:9.2f} us/step", flush=True)
    tag = str(wp.get_device(args.device)).replace(":", "")
    out = args.out or f"benchmarks/results/profile_{args.preset}_{args.width}_{tag}.json"
    write_json(out, {"benchmark": "profile_paper", **environment(args.device), "result": rec})


if __name__ == "__main__":
    main()
