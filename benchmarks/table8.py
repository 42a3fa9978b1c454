"""Our maxima side by side with Table 8 of the paper, from a run directory's summary.json.

    python benchmarks/table8.py RUN_DIR --out docs/table8_<label>.json [--explain key=text ...]

For each of the four Table 8 quantities the verdict is "inside measured range" (either field
measurement), "within 25 % of the paper" or "departure" — a departure must carry an explanation
(``--explain``), which the JSON keeps next to the numbers; tests/test_table8.py checks that.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

from warptrack.plots import paper_table8

PAPER_TOLERANCE = 0.25


def verdicts(summary: dict, explanations: dict) -> dict:
    ref = paper_table8()
    rows = {}
    for i, q in enumerate(ref["quantities"]):
        ours = float(summary[q])
        ranges = [(ref["measured_a_low"][i], ref["measured_a_high"][i]),
                  (ref["measured_b_low"][i], ref["measured_b_high"][i])]
        inside = any((0.0 if math.isnan(lo) else lo) <= ours <= hi for lo, hi in ranges)
        rel = ours / ref["paper"][i] - 1.0
        verdict = ("inside measured range" if inside else
                   "within 25 % of the paper" if abs(rel) <= PAPER_TOLERANCE else "departure")
        rows[q] = {"ours": ours, "paper": ref["paper"][i], "literature_model": ref["literature_model"][i],
                   "measured_a": ranges[0], "measured_b": ranges[1], "relative_to_paper": rel,
                   "verdict": verdict, "explanation": explanations.get(q, "")}
    return rows


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("run_dir")
    p.add_argument("--out", required=True)
    p.add_argument("--explain", action="append", default=[], metavar="QUANTITY=TEXT")
    args = p.parse_args(argv)
    summary = json.loads((Path(args.run_dir) / "summary.json").read_text())
    explanations = dict(e.split("=", 1) for e in args.explain)
    keep = ("elements", "nodes", "dt_s", "steps", "device", "dynamic_run_s", "dynamic_run_s_all_parts", "ms_per_step",
            "hourglass_to_internal")
    out = {"case": summary["case"], "run": {k: summary.get(k) for k in keep},
           "energy": summary.get("energy", {}), "table8": verdicts(summary, explanations),
           "all_maxima": {k: summary.get(k) for k in summary if k.endswith(("_mm", "_kPa", "_kN", "_g", "_m_s2"))}}
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(out, indent=2, default=float))
    for q, r in out["table8"].items():
        print(f"{q:24} ours {r['ours']:8.3f}  paper {r['paper']:8.3f}  ({100 * r['relative_to_paper']:+.0f} %)  {r['verdict']}")


if __name__ == "__main__":
    main()
