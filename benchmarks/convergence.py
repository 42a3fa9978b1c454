"""Mesh convergence of the Table 8 maxima: the same case on successively finer presets.

    python benchmarks/convergence.py coarse=RUN paper=RUN [fine=RUN]
                                     --out docs/mesh_convergence_<device>.json

Each RUN is a run directory (its summary.json and case.toml), a ``bench_paper.py`` record
(``benchmarks/results/paper_*.json``: its ``case`` and ``result``) or a ``table8.py`` record
(``docs/table8_*.json``: its ``case``, ``run`` and ``all_maxima``), so a level whose run
directory is gone is taken from its committed record.

For each Table 8 quantity the record lists the value per preset (in the order given, coarsest
first), the change from one preset to the next (absolute and relative) and whether the changes
shrink. The runs must be the same case apart from the mesh (``track.preset`` and the ``mesh``
overrides; checked from case.toml).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from harness import git_commit  # noqa: E402

QUANTITIES = ("rail_displacement_mm", "slab_displacement_mm", "ca_mortar_stress_kPa", "fastener_force_kN")
#: reported beside them when every run has them: the CA mortar probe element's own (centroid)
#: value, the definition of ca_mortar_stress_kPa before it became the value at a fixed point
EXTRA_QUANTITIES = ("ca_mortar_element_stress_kPa",)


def _load(path: Path) -> tuple:
    """(case, summary) of a run directory, a bench_paper record or a table8 record."""
    from warptrack.case import case_from_dict, load_case
    from warptrack.studies import read_summary

    if path.is_dir():
        summary = read_summary(path)
        if summary is None:
            raise SystemExit(f"{path}: no readable summary.json (the run has not finished)")
        return load_case(path / "case.toml"), summary
    rec = json.loads(path.read_text())
    if rec.get("benchmark") == "bench_paper":
        return case_from_dict(rec["case"]), dict(rec["result"], device=rec.get("device"))
    if {"case", "run", "all_maxima"} <= set(rec):
        return case_from_dict(rec["case"]), {**rec["run"], **rec["all_maxima"]}
    raise SystemExit(f"{path}: neither a run directory nor a bench_paper or table8 record")


def _differences(first, run) -> list[str]:
    """Case keys in which ``run`` differs from ``first`` other than the mesh (``track.preset`` and
    the ``mesh`` section, what is compared) and the result-neutral ones (case.RESULT_NEUTRAL_KEYS:
    speed settings, whose results differ by rounding only). Resolved through the case loader, so
    that keys added since a run (at their defaults) compare equal."""
    from warptrack.case import case_differences

    diffs = case_differences(first, run)
    return [k for k in diffs if k != "track.preset" and not k.startswith("mesh.")]


def convergence(runs: list[tuple[str, Path]]) -> dict:
    loaded = [_load(p) for _, p in runs]
    for (label, _), (case, _) in zip(runs[1:], loaded[1:]):
        diffs = _differences(loaded[0][0], case)
        if diffs:
            raise SystemExit(f"run '{label}' is not the same case as '{runs[0][0]}' (apart from the preset): "
                             f"{', '.join(diffs)}")
    summaries = [s for _, s in loaded]
    table = {}
    extra = [q for q in EXTRA_QUANTITIES if all(s.get(q) is not None for s in summaries)]
    for q in (*QUANTITIES, *extra):
        values = [float(s[q]) for s in summaries]
        changes = [b - a for a, b in zip(values, values[1:])]
        table[q] = {
            "values": dict(zip([label for label, _ in runs], values)),
            "changes": changes,
            "relative_changes": [c / a for c, a in zip(changes, values)],
            "shrinking": all(abs(b) < abs(a) for a, b in zip(changes, changes[1:])) if len(changes) > 1 else None,
        }
    models = {label: {k: s.get(k) for k in ("elements", "nodes", "dt_s", "steps", "device", "dynamic_run_s")}
              for (label, _), s in zip(runs, summaries)}
    return {"benchmark": "mesh_convergence", "git_commit": git_commit(), "presets": [label for label, _ in runs],
            "models": models, "quantities": table}


def markdown(rec: dict) -> str:
    presets = rec["presets"]
    head = "| quantity | " + " | ".join(f"{p} ({rec['models'][p]['elements']} hex)" for p in presets)
    head += " | " + " | ".join(f"{a}→{b}" for a, b in zip(presets, presets[1:])) + " |"
    lines = [head, "|" + "---|" * (1 + 2 * len(presets) - 1)]
    for q, row in rec["quantities"].items():
        vals = " | ".join(f"{row['values'][p]:.4g}" for p in presets)
        ch = " | ".join(f"{100 * r:+.1f} %" for r in row["relative_changes"])
        lines.append(f"| {q} | {vals} | {ch} |")
    return "\n".join(lines)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("runs", nargs="+", help="LABEL=RUN (run directory, bench_paper or table8 record), coarsest first")
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--note", default="", help="where and with which code the runs were made")
    args = p.parse_args(argv)
    runs = []
    for item in args.runs:
        label, _, path = item.partition("=")
        if not path:
            raise SystemExit(f"{item!r}: expected LABEL=RUN (a run directory, a bench_paper or a table8 record)")
        runs.append((label, Path(path)))
    rec = convergence(runs)
    if args.note:
        rec["note"] = args.note
    args.out.write_text(json.dumps(rec, indent=2))
    print(markdown(rec))


if __name__ == "__main__":
    main()
