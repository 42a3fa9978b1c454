"""``warptrack creep``: the FE creep test of the CA mortar (Figure 6 of Chen et al. 2025).

Runs the quasi-static viscoelastic history of the φ110 × 110 mm cylinder under 0.1 MPa
(:func:`warptrack.creep.run_creep`) and writes, into ``--out``:

* ``creep_history.csv``: t [s], strain [-], J [1/MPa] (the FE compliance; the file can be read back
  by ``warptrack fit-plot --csv``), J_FM [1/MPa], J_Prony [1/MPa], J/J_FM - 1 [-];
* ``creep_summary.json``: mesh size, temperature, bottom support, max errors against the FM and
  Prony compliances over 1-3000 s, the clamping factor from two elastic solves and what it explains;
* ``creep_compliance.png``: FE vs FM vs Prony creep compliance on a log time axis, and the FE's
  relative difference to FM below.
"""

from __future__ import annotations

import argparse
import csv
import json
from pathlib import Path

from .. import creep
from .. import viscoelastic as ve


def register(subparsers) -> None:
    p = subparsers.add_parser("creep", help="FE creep test of the CA-mortar cylinder (Figure 6)")
    p.add_argument("--temperature-c", type=float, default=20.0, help="CA-mortar temperature [degC] (default 20)")
    p.add_argument("--mesh", choices=sorted(creep.MESH_PRESETS), default="coarse",
                   help="cylinder mesh preset: paper (13,328 hexahedra) or coarse (384; default)")
    p.add_argument("--bottom", choices=creep.BOTTOM_MODES, default="clamped",
                   help="bottom support: clamped (all DOFs, as the paper; default) or frictionless (axial DOF)")
    p.add_argument("--steps-per-decade", type=int, default=creep.CREEP_STEPS_PER_DECADE,
                   help=f"time increments per decade (default {creep.CREEP_STEPS_PER_DECADE})")
    p.add_argument("--device", default="cpu", help="Warp device (default cpu)")
    p.add_argument("--out", type=Path, required=True, help="output directory")
    p.set_defaults(func=run_creep_command)


def write_history_csv(path: Path, result: creep.CreepResult) -> None:
    mpa = ve.MPA
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["t [s]", "strain [-]", "J [1/MPa]", "J_FM [1/MPa]", "J_Prony [1/MPa]", "J/J_FM - 1 [-]"])
        for t, e, j, jf, jp in zip(result.times, result.strain, result.J_FE, result.J_FM, result.J_Prony):
            w.writerow([f"{t:.6e}", f"{e:.8e}", f"{j * mpa:.8e}", f"{jf * mpa:.8e}", f"{jp * mpa:.8e}",
                        f"{j / jf - 1.0:+.6e}"])


def plot_creep(path: Path, result: creep.CreepResult) -> None:
    """Figure-6-style chart: J_FE (markers), J_FM and J_Prony (lines) over log t; error below."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    mpa = ve.MPA
    fm = ve.ca_mortar_fm(result.temperature_C)
    prony = ve.ca_mortar_prony(result.temperature_C)
    dense = np.logspace(np.log10(result.times[0]), np.log10(result.times[-1]), 400)
    fig, (ax, ax2) = plt.subplots(2, 1, figsize=(6.4, 6.0), sharex=True, gridspec_kw={"height_ratios": [3, 1.3]})
    ax.plot(dense, fm.creep_compliance(dense) * mpa, "-", color="C0", label="fractional Maxwell (Table 2)")
    ax.plot(dense, prony.creep_compliance(dense) * mpa, "--", color="C1", label="Prony series (exact)")
    ax.plot(result.times, result.J_FE * mpa, "o", ms=3.5, mfc="none", color="C3",
            label=f"FE, {result.hex_count} hexahedra, bottom {result.bottom}")
    ax.set_xscale("log")
    ax.set_ylabel("creep compliance J [1/MPa]")
    ax.set_title(f"CA mortar creep at {result.temperature_C:g} °C, σ = {result.stress / mpa:g} MPa")
    lo, hi = result.window_s
    for a in (ax, ax2):
        a.axvspan(lo, hi, color="0.93", zorder=0)
    ax.legend(fontsize=8, loc="upper left")
    ax2.plot(result.times, 100 * (result.J_FE / result.J_FM - 1), "o-", ms=3, color="C3", label="FE / FM − 1")
    ax2.plot(dense, 100 * (prony.creep_compliance(dense) / fm.creep_compliance(dense) - 1), "--", color="C1",
             label="Prony / FM − 1")
    ax2.axhline(0.0, color="0.5", lw=0.8)
    ax2.set_xlabel("t [s]")
    ax2.set_ylabel("difference [%]")
    ax2.legend(fontsize=8)
    ax2.set_title(f"max |J_FE/J_FM − 1| over {lo:g}–{hi:g} s: {100 * result.max_error_fm:.2f} %", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=150)
    plt.close(fig)


def run_creep_command(args: argparse.Namespace) -> int:
    if args.steps_per_decade < 1:
        raise ValueError(f"--steps-per-decade must be >= 1, got {args.steps_per_decade}")
    ve.ca_mortar_fm(args.temperature_c)  # a clear error outside the table's range, before any FE work
    from ..cli import check_device_option

    check_device_option(args.device)
    result = creep.run_creep(args.temperature_c, args.mesh, args.bottom, args.device,
                             per_decade=args.steps_per_decade)
    clamp = creep.clamping_factor(args.mesh, args.device)
    summary = result.summary()
    summary["steps_per_decade"] = args.steps_per_decade
    summary["clamping"] = {
        "factor_elastic": clamp["factor"],
        "stiffening_elastic": clamp["stiffening"],
        "note": "J_clamped / J_frictionless from two elastic solves on this mesh (nu = 0.45); by the "
                "correspondence principle the same factor applies at every time of the creep test.",
        "explanation": creep.CLAMPING_EXPLANATION,
    }
    if args.bottom == "clamped":
        c = clamp["factor"]
        sel = result.in_window
        summary["max_error_vs_fm_clamping_removed"] = float(
            abs(result.J_FE[sel] / (c * result.J_FM[sel]) - 1.0).max())
    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    write_history_csv(out / "creep_history.csv", result)
    (out / "creep_summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    plot_creep(out / "creep_compliance.png", result)
    print(f"CA mortar creep test at {args.temperature_c:g} degC: {result.hex_count} hexahedra, bottom {args.bottom}, "
          f"{len(result.times)} increments, {summary['cg_iterations_total']} CG iterations, "
          f"{summary['wall_time_s']:.1f} s")
    print(f"  max |J_FE/J_FM - 1| over {result.window_s[0]:g}-{result.window_s[1]:g} s: "
          f"{100 * result.max_error_fm:.2f} %  (Prony vs FM alone: {100 * result.prony_vs_fm:.2f} %)")
    print(f"  clamping factor (elastic, this mesh): {clamp['factor']:.4f}")
    print(f"wrote {out / 'creep_history.csv'}, {out / 'creep_summary.json'}, {out / 'creep_compliance.png'}")
    return 0
