"""Where one captured step of a track case goes, kernel by kernel, without the launch wait.

    python benchmarks/profile_graph.py [--device cuda:0] [--preset paper] [--width full]
                                       [--repeat 100] [--variants 4:8 4:8:defer ...]
                                       [--set KEY=VALUE ...] [--out benchmarks/results/graph_<preset>_<width>.json]

``profile_paper.py`` times the kernels launched one by one from Python, so a small kernel's figure
holds the wait for its launch. Here every launch of one step is recorded (kernel, arguments,
stream), then:

- each launch is replayed ``--repeat`` times in one CUDA graph on one stream: its cost as a node
  of a graph [µs], execution and the gap to the next node;
- each stream's chain before the join (the side streams' node forces and element group; the
  device stream's element kernels), and the integrator with what follows it, is replayed the same
  way on one stream: the chain alone [µs]. Replayed alone, a kernel finds more of its data in the
  L2 cache than in the whole step, so these are lower bounds;
- the whole step (``solver.step``, a→b, b→a) is captured ``--repeat`` times and replayed, for each
  ``--variants`` entry STREAMS:SHORT[:defer][:pdl] (``SolverConfig.streams``, ``short_spring_entries``;
  ``pdl``: every kernel edge made programmatic, ``warptrack.launch_order.make_programmatic``;
  ``defer``: the first step of each pair defers the extensions' energy account to the second's
  side stream, as every step of a run's chunk but its last does).

The model starts at rest without the preload: the step's cost does not depend on the values
(every kernel runs the same instructions; the contact's branch is the only data-dependent one).
Compile time is excluded (one eager step first). JSON out.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

import warp as wp

sys.path.insert(0, str(Path(__file__).parent))
from harness import environment, write_json  # noqa: E402

from warptrack import launch_order  # noqa: E402
from warptrack import scenario as sc_mod  # noqa: E402
from warptrack.case import load_case, parse_set_options  # noqa: E402
from warptrack.solver import ExplicitSolver  # noqa: E402


def record_step(solver, a, b, control, dt) -> list:
    """The launches of one ``solver.step(a, b)``, in launch order: (launch function, kernel key,
    args, kwargs without the stream, stream). Runs the step."""
    device = solver.model.device
    launch, launch_tiled = wp.launch, wp.launch_tiled
    records = []

    def recorder(fn):
        def wrapped(kernel, *args, **kwargs):
            stream = kwargs.pop("stream", None) or (wp.get_stream(device) if device.is_cuda else None)
            records.append((fn, kernel.key, kernel, args, dict(kwargs), stream))
            return fn(kernel, *args, stream=stream, **kwargs)
        return wrapped

    wp.launch, wp.launch_tiled = recorder(launch), recorder(launch_tiled)
    try:
        solver.step(a, b, control, dt)
    finally:
        wp.launch, wp.launch_tiled = launch, launch_tiled
    return records


def graph_time(device, body, repeat: int, replays: int = 5, prepare=None) -> float:
    """Seconds per call of ``body()`` when ``repeat`` calls are one CUDA graph (replayed
    ``replays`` times after a warm-up; ``prepare(graph)`` edits it first, e.g.
    ``ExplicitSolver.prepare_graph``). On the CPU (to check this script) the calls run eagerly."""
    if device.is_cpu:
        body()
        t0 = time.perf_counter()
        for _ in range(replays):
            body()
        return (time.perf_counter() - t0) / replays
    with wp.ScopedCapture(device=device) as cap:
        for _ in range(repeat):
            body()
    if prepare is not None:
        prepare(cap.graph)
    wp.capture_launch(cap.graph)
    wp.synchronize_device(device)
    t0 = time.perf_counter()
    for _ in range(replays):
        wp.capture_launch(cap.graph)
    wp.synchronize_device(device)
    return (time.perf_counter() - t0) / (replays * repeat)


def replay(records):
    def body():
        for fn, _, kernel, args, kwargs, _ in records:
            fn(kernel, *args, **kwargs)
    return body


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--device", default="cuda:0")
    p.add_argument("--preset", default="paper")
    p.add_argument("--width", default="full", choices=["half", "full"])
    p.add_argument("--repeat", type=int, default=100)
    p.add_argument("--variants", nargs="*", default=["4:8", "4:8:defer", "2:8", "2:8:defer"],
                   help="STREAMS:SHORT_SPRING_ENTRIES[:defer][:pdl] of each whole-step timing")
    p.add_argument("--set", action="append", default=[])
    p.add_argument("--out", default=None)
    args = p.parse_args(argv)
    wp.config.quiet = True
    wp.init()
    device = wp.get_device(args.device)
    case = load_case(None, {"track.preset": args.preset, "track.model_width": args.width,
                            "run.device": args.device, **parse_set_options(args.set)})
    sc = sc_mod.build_scenario(case)
    model, solver, control, dt = sc.model, sc.solver, sc.control, sc.dt
    a, b = model.state(), model.state()
    solver.step(a, b, control, dt)  # compile
    solver.step(b, a, control, dt)
    wp.synchronize_device(device)
    records = record_step(solver, a, b, control, dt)
    wp.synchronize_device(device)
    main_stream = wp.get_stream(device) if device.is_cuda else None
    labels = {id(main_stream): "main"}  # side streams numbered in the order they first launch
    for rec in records:
        labels.setdefault(id(rec[5]), f"side{len(labels) - 1}")
    kernels = []
    for i, rec in enumerate(records):
        us = 1e6 * graph_time(device, replay([rec]), args.repeat)
        kernels.append({"order": i, "kernel": rec[1], "stream": labels[id(rec[5])], "us": us})
        print(f"{i:3d} {kernels[-1]['stream']:5} {rec[1]:60} {us:8.2f} us", flush=True)
    first_post = next(i for i, r in enumerate(records) if r[1].endswith("integrate_nodes"))
    chains = {}  # each stream's launches before the join, then everything from the integrator on
    for i in range(first_post):
        chains.setdefault(f"{kernels[i]['stream']}_before_join", []).append(i)
    chains["after_join"] = list(range(first_post, len(records)))
    chain_us = {}
    for name, ids in chains.items():
        chain_us[name] = 1e6 * graph_time(device, replay([records[i] for i in ids]), args.repeat) if ids else 0.0
        print(f"chain {name:18} {len(ids):3d} launches {chain_us[name]:8.2f} us "
              f"(sum of alone {sum(kernels[i]['us'] for i in ids):8.2f})", flush=True)
    steps = []
    for v in args.variants:
        parts = v.split(":")
        streams, short = int(parts[0]), int(parts[1])
        defer, pdl = "defer" in parts[2:], "pdl" in parts[2:]
        cfg = dataclasses.replace(solver.config, streams=streams, short_spring_entries=short)
        s = ExplicitSolver(model, cfg)
        s.step(a, b, control, dt)
        s.step(b, a, control, dt)
        wp.synchronize_device(device)

        def pair(s=s, defer=defer):
            s.step(a, b, control, dt, defer_extensions=defer)
            s.step(b, a, control, dt)
        # :pdl makes every eligible edge programmatic, also over several streams (which the
        # solver itself does not: ExplicitSolver.programmatic_launch_used)
        pdl = pdl and launch_order.supported(device)
        us = 1e6 * graph_time(device, pair, max(1, args.repeat // 2),
                              prepare=launch_order.make_programmatic if pdl else None) / 2
        steps.append({"streams": streams, "short_spring_entries": short, "defer_extensions": defer,
                      "programmatic_launch": pdl,
                      "streams_used": s.streams_used, "us_per_step": us})
        print(f"step streams {streams} short {short}{' defer' if defer else ''}{' pdl' if pdl else ''}: "
              f"{us:8.2f} us", flush=True)
    rec = {"preset": args.preset, "width": args.width, "elements": model.hex_count, "nodes": model.node_count,
           "springs": model.spring_count, "absorbing_faces": model.face_count, "dt_s": dt, "repeat": args.repeat,
           "config": dataclasses.asdict(solver.config), "launches_per_step": len(records),
           "kernels": kernels, "chains": chains, "chains_us": chain_us,
           "critical_path_estimate_us": max([v for k, v in chain_us.items() if k != "after_join"], default=0.0)
           + chain_us["after_join"],
           "steps": steps}
    tag = str(device).replace(":", "")
    out = args.out or f"benchmarks/results/graph_{args.preset}_{args.width}_{tag}.json"
    write_json(out, {"benchmark": "profile_graph", **environment(args.device), "result": rec})


if __name__ == "__main__":
    main()
