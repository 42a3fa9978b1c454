"""The paper's case end to end: build, preload, compile and the dynamic run timed apart.

    python benchmarks/bench_paper.py [--device cuda:0] [--preset paper] [--window full]
                                     [--set key=value ...] [--out benchmarks/results/paper_<device>.json]

Runs :func:`warptrack.runner.run_case` (300 km/h, 20 °C, 50 kN/mm, class 6 unless overridden) into
a run directory and writes a JSON record with the device, Warp version, git commit, elements, dt,
steps, ms/step, element-updates/s, and the wall times of build, preload, compile and dynamic run.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import warp as wp

sys.path.insert(0, str(Path(__file__).parent))
from harness import environment, write_json  # noqa: E402

from warptrack.case import load_case, parse_set_options  # noqa: E402
from warptrack.runner import run_case  # noqa: E402


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--device", default="cpu")
    p.add_argument("--preset", default="paper")
    p.add_argument("--width", default="full", choices=["half", "full"])
    p.add_argument("--window", default="full", choices=["bogie", "full"])
    p.add_argument("--set", action="append", default=[])
    p.add_argument("--run-dir", default=None)
    p.add_argument("--out", default=None)
    args = p.parse_args(argv)
    wp.config.quiet = True
    wp.init()
    overrides = {"track.preset": args.preset, "track.model_width": args.width, "run.window": args.window,
                 "run.device": args.device, "run.checkpoint_every_s": 0.0, **parse_set_options(args.set)}
    case = load_case(None, overrides)
    tag = str(wp.get_device(args.device)).replace(":", "")
    run_dir = Path(args.run_dir or f"benchmarks/results/run_{args.preset}_{args.width}_{tag}")
    s = run_case(case, run_dir, overwrite=True, progress=False)
    keys = ["status", "error", "elements", "nodes", "element_classes", "dt_s", "steps", "steps_done",
            "streams_used", "build_s", "preload_s", "compile_s", "dynamic_run_s", "ms_per_step", "hourglass_to_internal",
            "rail_displacement_mm", "slab_displacement_mm", "ca_mortar_stress_kPa", "ca_mortar_element_stress_kPa",
            "fastener_force_kN",
            "ca_mortar_displacement_mm", "ca_mortar_compression_mm", "ca_mortar_acceleration_g",
            "base_displacement_mm", "wheel_rail_force_kN", "car_body_acceleration_m_s2", "energy",
            "preload_solves"]
    rec = {k: s.get(k) for k in keys}
    rec["element_updates_per_s"] = s["elements"] / (s["ms_per_step"] * 1e-3) if s.get("ms_per_step") else None
    out = args.out or f"benchmarks/results/paper_{args.preset}_{args.width}_{tag}.json"
    write_json(out, {"benchmark": "bench_paper", **environment(args.device), "case": case.to_toml_dict(),
                     "run_dir": str(run_dir), "result": rec})


if __name__ == "__main__":
    main()
