"""``warptrack study list`` and ``warptrack study show NAME``: the shipped parametric studies.

A study is a TOML file (format in :mod:`warptrack.studies`); ``show`` also takes a path to one.
Run a study with ``warptrack sweep NAME --out DIR``.
"""

from __future__ import annotations

import argparse


def register(subparsers) -> None:
    p = subparsers.add_parser("study", help="list or show the parametric studies (run them with `sweep`)")
    sub = p.add_subparsers(dest="study_command", metavar="ACTION")
    ls = sub.add_parser("list", help="the shipped studies")
    ls.set_defaults(func=run_list)
    show = sub.add_parser("show", help="a study's base, axes, cases and figures")
    show.add_argument("study", metavar="NAME|STUDY.toml", help="shipped study name or a study file")
    show.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                      help="case override applied to every case (as in `sweep`), e.g. track.preset=paper")
    show.add_argument("--toml", action="store_true", help="print the study file itself")
    show.set_defaults(func=run_show)
    p.set_defaults(func=lambda args: (p.print_help(), 0)[1])


def run_list(args: argparse.Namespace) -> int:
    from ..studies import list_studies

    studies = list_studies()
    width = max(len(s.name) for s in studies)
    for s in studies:
        print(f"{s.name:<{width}}  {s.case_count:>3} cases  {', '.join(s.reproduces)}")
        print(f"{'':<{width}}  {s.description}")
    return 0


def run_show(args: argparse.Namespace) -> int:
    from ..case import parse_set_options
    from ..studies import load_study, study_summary_lines

    study = load_study(args.study)
    if args.toml:
        print(study.source.read_text() if study.source else "")
        return 0
    print("\n".join(study_summary_lines(study)))
    cases = study.cases(parse_set_options(args.set))
    print(f"{len(cases)} cases:")
    keys = study.swept_keys
    for sc in cases:
        vals = ", ".join(f"{k} = {sc.values[k]!r}" for k in keys)
        print(f"  {sc.case_id}  {vals}")
    return 0
