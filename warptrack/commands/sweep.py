"""``warptrack sweep STUDY --out DIR``: run every case of a parametric study and write its report.

Locally by default (one case after another, or ``--workers N`` processes), or on a Dask distributed
cluster with ``--scheduler ADDRESS`` (``pip install warptrack[distributed]``). Rerunning into the
same DIR runs only the cases not completed there. The exit code is 0 when every case completed,
1 when some failed (listed in DIR/sweep_summary.json), 130 on Ctrl-C.
"""

from __future__ import annotations

import argparse
from pathlib import Path


def register(subparsers) -> None:
    p = subparsers.add_parser("sweep", help="run a parametric study (locally or on a Dask cluster)")
    p.add_argument("study", metavar="STUDY.toml|NAME", help="study file, or a shipped study (`warptrack study list`)")
    p.add_argument("--out", type=Path, required=True, help="output directory (cases/, results.csv, plots/, trends.md)")
    p.add_argument("--workers", type=int, default=1, help="local worker processes (default 1: serial)")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="Dask scheduler address (e.g. tcp://host:8786): run the cases on that cluster")
    p.add_argument("--preset", default=None, choices=("coarse", "paper", "fine"), help="mesh preset of every case")
    p.add_argument("--device", default=None, help="Warp device of every case (cpu, cuda, cuda:0)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="case override for every case, e.g. run.duration_s=0.5 (repeatable; not a swept key)")
    p.add_argument("--report-only", action="store_true", help="run nothing; rewrite the table, plots and trends")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run_sweep_command)


def run_sweep_command(args: argparse.Namespace) -> int:
    from ..case import parse_set_options
    from ..cli import UserError
    from ..studies import load_study
    from ..sweep import run_sweep

    if args.workers < 1:
        raise UserError(f"--workers must be >= 1, got {args.workers}")
    study = load_study(args.study)
    overrides = parse_set_options(args.set)
    if args.preset:
        overrides["track.preset"] = args.preset
    if args.device:
        overrides["run.device"] = args.device
    device = overrides.get("run.device")
    # checked here once, not case by case (a cluster's workers have their own devices)
    if isinstance(device, str) and not args.scheduler and not args.report_only:
        from ..cli import check_device_option

        check_device_option(device, "run.device")
    result = run_sweep(study, args.out, overrides=overrides, workers=args.workers, scheduler=args.scheduler,
                       progress=not args.no_progress, report_only=args.report_only)
    done = sum(o.status == "completed" for o in result.outcomes)
    print(f"study {study.name}: {done} of {len(result.outcomes)} cases completed "
          f"({len(result.ran)} run now) -> {result.out_dir}")
    for o in result.failed:
        print(f"  {o.case_id}: {o.status}" + (f": {o.error}" if o.error else ""))
    print(f"  table {result.report['csv']}")
    for p in result.report["plots"]:
        print(f"  plot  {p}")
    if result.report["trends"]:
        print(f"  trends {result.report['trends']}")
    if result.interrupted:
        return 130
    return 0 if not result.failed else 1
