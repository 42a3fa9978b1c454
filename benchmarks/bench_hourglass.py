"""Per-step cost of the hourglass modes: stiffness (Flanagan–Belytschko) vs enhanced (assumed strain).

    python benchmarks/bench_hourglass.py [--device cpu] [--elements 10000] [--rounds 5]
                                         [--modes stiffness enhanced viscous] [--out ...json]

Both modes run the same element kernel (the mode is a runtime branch), so the module is compiled
once: that compile + first step is reported apart (``compile_and_first_step_s``; ``--cold`` compiles
into an empty kernel cache so that it is the cold compile time, not a cache load). The modes are
timed in interleaved rounds on the same model and states (the CPU may be shared: the median over
rounds is the figure to quote, min and max show the noise). The enhanced mode also reads 7 mat33
per element (252 B) instead of one float; ``model_bytes_per_element`` records it.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import warp as wp

sys.path.insert(0, str(Path(__file__).parent))
from bench_step import build  # noqa: E402
from harness import environment, time_steps, write_json  # noqa: E402

from warptrack.model import Control  # noqa: E402
from warptrack.solver import ExplicitSolver, SolverConfig  # noqa: E402


def bench_hourglass(device="cpu", elements: int = 10_000, rounds: int = 5,
                    modes=("stiffness", "enhanced"), steps: int = 0) -> dict:
    """ms/step of each hourglass mode on a ~``elements`` block (elastic, ν = 0.45, bottom fixed)."""
    device = wp.get_device(device)
    t0 = time.perf_counter()
    model = build(elements, "elastic", device)
    t_build = time.perf_counter() - t0
    control = Control(gravity=(0.0, 0.0, -9.81))
    solvers = {m: ExplicitSolver(model, SolverConfig(hourglass=m)) for m in modes}
    dt = min(s.stable_dt() for s in solvers.values())
    a, b = model.state(track_energy=False), model.state(track_energy=False)
    a.node_v.fill_(wp.vec3(0.0, 0.0, 1e-3))
    t0 = time.perf_counter()
    solvers[modes[0]].step(a, b, control, dt)  # module load / compile
    wp.synchronize_device(device)
    t_compile = time.perf_counter() - t0
    first = {}
    for m in modes:
        t0 = time.perf_counter()
        solvers[m].step(a, b, control, dt)
        wp.synchronize_device(device)
        first[m] = time.perf_counter() - t0
    steps = steps or (200 if device.is_cuda else max(20, int(2e6 / model.hex_count)))
    samples = {m: [] for m in modes}
    for _ in range(rounds):
        for m in modes:
            s = solvers[m]

            def pair(s=s):
                s.step(a, b, control, dt)
                s.step(b, a, control, dt)

            samples[m].append(time_steps(pair, device, steps)["ms_per_step"])
    results = {}
    for m in modes:
        med = statistics.median(samples[m])
        results[m] = {"ms_per_step_median": med, "ms_per_step_min": min(samples[m]),
                      "ms_per_step_max": max(samples[m]), "first_step_s": first[m],
                      "element_updates_per_s": model.hex_count / (med * 1e-3)}
    base = results[modes[0]]["ms_per_step_median"]
    for m in modes:
        results[m]["relative_to_" + modes[0]] = results[m]["ms_per_step_median"] / base
    per_el = {"stiffness": 4, "viscous": 4, "enhanced": 7 * 9 * 4, "none": 0}
    return {
        "benchmark": "bench_hourglass", **environment(device),
        "elements": model.hex_count, "nodes": model.node_count, "steps_per_round": 2 * max(1, steps // 2),
        "rounds": rounds, "dt_s": dt, "build_s": t_build, "compile_and_first_step_s": t_compile,
        "model_bytes_per_element": {m: per_el[m] for m in modes},
        "modes": results,
    }


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--device", default="cpu")
    p.add_argument("--elements", type=int, default=10_000)
    p.add_argument("--rounds", type=int, default=5)
    p.add_argument("--steps", type=int, default=0)
    p.add_argument("--modes", nargs="+", default=["stiffness", "enhanced"])
    p.add_argument("--out", default=None)
    p.add_argument("--cold", action="store_true", help="compile into a fresh kernel cache (cold compile time)")
    args = p.parse_args(argv)
    wp.config.quiet = True
    if args.cold:
        import tempfile

        wp.config.kernel_cache_dir = tempfile.mkdtemp(prefix="warp_cache_")
    wp.init()
    payload = bench_hourglass(args.device, args.elements, args.rounds, tuple(args.modes), args.steps)
    out = args.out or f"benchmarks/results/hourglass_{str(wp.get_device(args.device)).replace(':', '')}.json"
    write_json(out, payload)


if __name__ == "__main__":
    main()
