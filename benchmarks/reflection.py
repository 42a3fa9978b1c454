"""Boundary reflections: the probe histories of a run against the same case on a bigger model.

    python benchmarks/reflection.py BASE_RUN BIG_RUN --label deeper --out docs/reflection_<label>.json
                                    [--plot docs/reflection_<label>.png]

A wave that reflects from the bottom or the ends comes back to the probe; a model twice as deep (or
long) sends it back twice as late and weaker, so the two probe histories differ where reflections
are visible. For each probe history (train-induced change h(t) − h(0): rail, slab, CA mortar top
and base displacement, CA mortar stress, probe fastener force) the record keeps the largest
difference between the two runs relative to the history's peak, and the Table 8 maxima of both.
Both runs must share the time step and the record interval (same rail mesh).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from harness import git_commit  # noqa: E402

HISTORIES = {
    "rail_displacement": ("u:rail", -1e3, "mm"),
    "slab_displacement": ("u:slab", -1e3, "mm"),
    "ca_mortar_displacement": ("u:ca_top", -1e3, "mm"),
    "base_displacement": ("u:base", -1e3, "mm"),
    "ca_mortar_stress": ("s:ca_mortar", -1e-3, "kPa"),
    "fastener_force": ("f:fastener_*", 1e-3, "kN"),
}
MAXIMA = ("rail_displacement_mm", "slab_displacement_mm", "ca_mortar_stress_kPa", "fastener_force_kN",
          "ca_mortar_displacement_mm", "base_displacement_mm", "wheel_rail_force_kN")


def load(run: Path):
    d = np.load(run / "histories.npz", allow_pickle=False)
    cols = [str(c) for c in d["columns"]]
    summary = json.loads((run / "summary.json").read_text())
    return cols, d["data"], summary


def history(cols, rows, spec):
    name, scale, _ = spec
    if name.endswith("*"):
        idx = [i for i, c in enumerate(cols) if c.startswith(name[:-1])]
    else:
        idx = [cols.index(name)]
    h = rows[:, idx].sum(axis=1)
    return scale * (h - h[0])


def compare(base: Path, big: Path) -> dict:
    ca, ra, sa = load(base)
    cb, rb, sb = load(big)
    n = min(len(ra), len(rb))
    ta, tb = ra[:n, ca.index("time")], rb[:n, cb.index("time")]
    if not np.allclose(ta, tb, rtol=1e-9, atol=1e-12):
        raise SystemExit("the two runs do not share their record times (different dt or record interval)")
    out = {"histories": {}, "maxima": {}, "records": int(n), "duration_s": float(ta[-1] - ta[0])}
    for key, spec in HISTORIES.items():
        a, b = history(ca, ra[:n], spec), history(cb, rb[:n], spec)
        peak = float(np.max(np.abs(a)))
        diff = np.abs(a - b)
        i = int(np.argmax(diff))
        out["histories"][key] = {"unit": spec[2], "peak": peak, "max_difference": float(diff[i]),
                                 "max_difference_to_peak": float(diff[i] / peak) if peak > 0 else None,
                                 "at_time_s": float(ta[i])}
    for k in MAXIMA:
        if sa.get(k) is not None and sb.get(k) is not None:
            out["maxima"][k] = {"base": sa[k], "big": sb[k], "relative_change": sb[k] / sa[k] - 1.0}
    out["models"] = {"base": {"elements": sa.get("elements"), "dt_s": sa.get("dt_s")},
                     "big": {"elements": sb.get("elements"), "dt_s": sb.get("dt_s")}}
    return out, (ca, ra[:n], cb, rb[:n], ta)


def plot(path: Path, data, label: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ca, ra, cb, rb, t = data
    fig, axes = plt.subplots(3, 2, figsize=(11, 8), sharex=True)
    for ax, (key, spec) in zip(axes.ravel(), HISTORIES.items()):
        ax.plot(t, history(ca, ra, spec), lw=1.0, label="model")
        ax.plot(t, history(cb, rb, spec), lw=1.0, ls="--", label=f"{label} model")
        ax.set_title(f"{key} [{spec[2]}]", fontsize=9)
        ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=8)
    for ax in axes[-1]:
        ax.set_xlabel("time [s]")
    fig.suptitle(f"Probe histories: model against the {label} model (reflections would show as differences)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("base", type=Path)
    p.add_argument("big", type=Path)
    p.add_argument("--label", required=True, help="what the big model is, e.g. 'twice as deep'")
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--plot", type=Path, default=None)
    args = p.parse_args(argv)
    rec, data = compare(args.base, args.big)
    base_case = (args.base / "case.toml").read_text()
    big_case = (args.big / "case.toml").read_text()
    rec = {"benchmark": "reflection", "label": args.label, "git_commit": git_commit(),
           "base_case": base_case, "big_case": big_case, **rec}
    args.out.write_text(json.dumps(rec, indent=2))
    if args.plot:
        plot(args.plot, data, args.label)
    worst = max(v["max_difference_to_peak"] or 0 for v in rec["histories"].values())
    print(f"{args.label}: largest history difference {100 * worst:.2f} % of its peak")


if __name__ == "__main__":
    main()
