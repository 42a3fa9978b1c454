"""The paper's case end to end: build, preload, compile and the dynamic run timed apart.

    python benchmarks/bench_paper.py [--device cuda:0] [--preset paper] [--window full]
                                     [--set key=value ...] [--out benchmarks/results/paper_<device>.json]

Runs :func:`warptrack.runner.run_case` (300 km/h, 20 °C, 50 kN/mm, class 6 unless overridden) into
a run directory and writes a JSON record with the device, Warp version, git commit, elements, dt,
steps, ms/step, element-updates/s, and the wall times of build, preload, compile and dynamic run.

    python benchmarks/bench_paper.py --from-run RUN_DIR --out ... [--note TEXT]

writes the same record from a run already made (``warptrack run``, resumed across sessions if
need be: its summary.json and case.toml) without running; ``--note`` says with which code and
how it was run, since the record's git commit is the one it was written with. The run's
``dynamic_run_s_all_parts`` (every part's step loop, when resumed) is kept beside the last
part's ``dynamic_run_s``.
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
from warptrack.studies import read_summary  # noqa: E402


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--device", default="cpu")
    p.add_argument("--preset", default="paper")
    p.add_argument("--width", default="full", choices=["half", "full"])
    p.add_argument("--window", default="full", choices=["bogie", "full"])
    p.add_argument("--set", action="append", default=[])
    p.add_argument("--run-dir", default=None)
    p.add_argument("--out", default=None)
    p.add_argument("--from-run", type=Path, default=None, help="record this finished run instead of running")
    p.add_argument("--note", default="")
    args = p.parse_args(argv)
    wp.config.quiet = True
    wp.init()
    if args.from_run is not None:
        return record_run(args.from_run, args.out, args.note)
    overrides = {"track.preset": args.preset, "track.model_width": args.width, "run.window": args.window,
                 "run.device": args.device, "run.checkpoint_every_s": 0.0, **parse_set_options(args.set)}
    case = load_case(None, overrides)
    tag = str(wp.get_device(args.device)).replace(":", "")
    run_dir = Path(args.run_dir or f"benchmarks/results/run_{args.preset}_{args.width}_{tag}")
    s = run_case(case, run_dir, overwrite=True, progress=False)
    out = args.out or f"benchmarks/results/paper_{args.preset}_{args.width}_{tag}.json"
    write_json(out, {"benchmark": "bench_paper", **environment(args.device), "case": case.to_toml_dict(),
                     "run_dir": str(run_dir), "result": result_record(s)})


def result_record(s: dict) -> dict:
    """The record's ``result`` from a run's summary ``s``."""
    keys = ["status", "error", "elements", "nodes", "element_classes", "dt_s", "steps", "steps_done",
            "streams_used", "build_s", "preload_s", "compile_s", "dynamic_run_s", "ms_per_step", "hourglass_to_internal",
            "rail_displacement_mm", "slab_displacement_mm", "ca_mortar_stress_kPa", "ca_mortar_element_stress_kPa",
            "fastener_force_kN",
            "ca_mortar_displacement_mm", "ca_mortar_compression_mm", "ca_mortar_acceleration_g",
            "base_displacement_mm", "wheel_rail_force_kN", "car_body_acceleration_m_s2", "energy",
            "preload_solves", "preload_kept", "dynamic_run_s_all_parts", "cpu_threads_used", "programmatic_edges"]
    rec = {k: s.get(k) for k in keys}
    rec["element_updates_per_s"] = s["elements"] / (s["ms_per_step"] * 1e-3) if s.get("ms_per_step") else None
    return rec


def record_run(run_dir: Path, out, note: str) -> None:
    """Write the bench_paper record of the run in ``run_dir`` (finished: summary.json) to ``out``."""
    if out is None:
        raise SystemExit("--from-run needs --out")
    s = read_summary(run_dir)
    if s is None:
        raise SystemExit(f"--from-run {run_dir}: no readable summary.json (the run has not finished)")
    if s.get("status") != "completed":
        raise SystemExit(f"--from-run {run_dir}: the run's status is {s.get('status')!r}, not 'completed'")
    case = load_case(run_dir / "case.toml")
    rec = {"benchmark": "bench_paper", **environment(s.get("device", "cpu")), "case": case.to_toml_dict(),
           "run_dir": str(run_dir), "from_run": True, "result": result_record(s)}
    if note:
        rec["note"] = note
    write_json(out, rec)


if __name__ == "__main__":
    main()
