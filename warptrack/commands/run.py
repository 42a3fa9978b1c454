"""``warptrack run``: the paper's scenario (or a case file) end to end."""

from __future__ import annotations

import sys
from pathlib import Path


def register(sub):
    from ..case import SECTIONS, Case  # its sections and defaults, for the help text

    p = sub.add_parser("run", help="run a vehicle-track-subgrade case (default: coarse CPU case)")
    p.add_argument("case_file", nargs="?", default=None,
                   help=f"case TOML file (sections {', '.join(SECTIONS)}); options below override it")
    p.add_argument("--preset", choices=["coarse", "paper", "fine"], default=None,
                   help=f"mesh level (track.preset; default {Case.preset}; hexahedra of the half model: "
                   "coarse 10.7k, the CPU case; paper 56.6k, 113k at full width, about the paper's 100k; fine 397k)")
    p.add_argument("--speed-kmh", type=float, default=None,
                   help=f"train speed (vehicle.speed_kmh) in (0, 540] km/h; default {Case.speed * 3.6:g}; "
                   "the paper: 200-350")
    p.add_argument("--temperature-c", type=float, default=None,
                   help="CA mortar temperature (track.temperature_C) in [-20, 40] degC (the paper's Prony "
                   f"tables at -20, 0, 20, 40, interpolated between them); default {Case.temperature:g}")
    p.add_argument("--fastener-stiffness-kN-per-mm", type=float, default=None, dest="fastener_kN_per_mm",
                   help="fastener vertical stiffness (track.fastener_stiffness_kN_per_mm) > 0 kN/mm; "
                   f"default {Case.fastener_stiffness / 1e6:g}; the paper: 40-60")
    p.add_argument("--irregularity-class", type=int, default=None,
                   help="US PSD vertical irregularity class (irregularity.class) 1..6, 0 for a smooth rail; "
                   f"default {Case.irregularity_class}")
    p.add_argument("--seed", type=int, default=None,
                   help=f"seed of the irregularity's random phases (irregularity.seed) >= 0; default {Case.seed}")
    p.add_argument("--device", default=None, help=f"cpu | cuda | cuda:0 (run.device; default {Case.device})")
    p.add_argument("--cpu-threads", type=int, default=None,
                   help=f"host threads of a CPU step (solver.cpu_threads; default {Case.cpu_threads}; the "
                   "same numbers whatever the count)")
    p.add_argument("--out", default="warptrack-run", help="output directory")
    p.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                   help="override any case key (repeatable)")
    p.add_argument("--overwrite", action="store_true", help="replace a run already in --out")
    p.add_argument("--resume", action="store_true", help="continue from the checkpoint in --out")
    p.add_argument("--usd", action="store_true", help="also write a USD stage of mesh snapshots "
                   "(every run.snapshot_every steps; default ~200 snapshots)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def run(args) -> int:
    from ..case import CaseError, load_case, parse_set_options
    from ..cli import UserError

    overrides = parse_set_options(args.set)
    for key, value in [("track.preset", args.preset), ("vehicle.speed_kmh", args.speed_kmh),
                       ("track.temperature_C", args.temperature_c),
                       ("track.fastener_stiffness_kN_per_mm", args.fastener_kN_per_mm),
                       ("irregularity.class", args.irregularity_class), ("irregularity.seed", args.seed),
                       ("run.device", args.device), ("solver.cpu_threads", args.cpu_threads),
                       ("run.usd", True if args.usd else None)]:
        if value is not None:
            overrides[key] = value
    try:
        case = load_case(args.case_file, overrides)
    except CaseError as exc:
        raise UserError(str(exc)) from None
    import warp as wp

    wp.config.quiet = True
    from ..runner import run_case

    summary = run_case(case, Path(args.out), overwrite=args.overwrite, resume=args.resume,
                       progress=not args.quiet)
    keys = ["rail_displacement_mm", "slab_displacement_mm", "ca_mortar_stress_kPa", "fastener_force_kN",
            "wheel_rail_force_kN", "car_body_acceleration_m_s2"]
    for k in keys:
        v = summary.get(k)
        print(f"  {k:32} {v:.4g}" if isinstance(v, float) else f"  {k:32} {v}")
    print(f"status: {summary['status']}; {summary['steps_done']}/{summary['steps']} steps in "
          f"{summary['dynamic_run_s']:.1f} s ({summary['ms_per_step']:.3f} ms/step); results in {args.out}")
    if summary["status"] != "completed":
        print(f"error: {summary['error']}", file=sys.stderr)
        return 1
    return 0
