"""``warptrack materials`` and ``warptrack fit-plot``: the CA-mortar viscoelastic parameters.

``materials`` prints the FM, Zener and Prony parameters at a temperature and compares our
FM -> Prony conversion with the paper's Table 3. ``fit-plot`` draws a Figure-4-style chart of FM and
Zener fits over the FM creep curves (optionally over the user's creep data).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from .. import viscoelastic as ve

CREEP_CHECK_WINDOW_S = (1.0, 3000.0)
"""[s] Window of the reported creep-compliance errors (the converted series' design range)."""

FIT_PLOT_TIMES_S = np.linspace(1.0, 3000.0, 300)
"""[s] Sampling of the FM creep curves that are fitted in ``fit-plot``: a creep test logged at a
fixed rate (the paper's curves run to about this length)."""


def register(subparsers) -> None:
    p = subparsers.add_parser("materials", help="CA-mortar FM, Zener and Prony parameters at a temperature")
    p.add_argument("--temperature-c", type=float, default=20.0, help="CA-mortar temperature [degC] (default 20)")
    p.add_argument("--table", type=Path, default=None, help="own parameter table (TOML, layout of data/ca_mortar.toml)")
    p.set_defaults(func=run_materials)

    q = subparsers.add_parser("fit-plot", help="Figure-4-style plot of FM and Zener creep fits")
    q.add_argument("--out", type=Path, required=True, help="output directory")
    q.add_argument("--csv", type=Path, action="append", default=[], help="creep data: t [s] and J [1/MPa] or strain")
    q.add_argument("--stress-mpa", type=float, default=None, help="creep stress [MPa] for CSV files with strain")
    q.add_argument("--table", type=Path, default=None, help="own parameter table (TOML)")
    q.set_defaults(func=run_fit_plot)


def _creep_window_times() -> np.ndarray:
    lo, hi = CREEP_CHECK_WINDOW_S
    return np.logspace(np.log10(lo), np.log10(hi), 400)


def run_materials(args: argparse.Namespace) -> int:
    temperature_C = args.temperature_c
    table = ve.load_ca_mortar_table(None if args.table is None else str(args.table))
    fm = ve.ca_mortar_fm(temperature_C, table=table)
    ours = ve.ca_mortar_prony(temperature_C, table=table)
    t = _creep_window_times()
    mpa = ve.MPA
    print(f"CA mortar at {temperature_C:g} degC"
          + ("" if table.node_index(temperature_C) is not None else " (interpolated between table nodes)"))
    print(f"  fractional Maxwell: E = {fm.youngs_modulus / mpa:.4g} MPa, eta = {fm.viscosity / mpa:.5g} MPa s^alpha, "
          f"alpha = {fm.alpha:.4g}, tau = {fm.relaxation_time:.4g} s")
    if table.zener:
        z = ve.ca_mortar_zener(temperature_C, table=table)
        print(f"  Zener: E1 = {z.youngs_modulus / mpa:.5g} MPa, E2 = {z.delayed_modulus / mpa:.5g} MPa, "
              f"lambda = {z.viscosity / mpa:.5g} MPa s  (max creep difference to FM over "
              f"{CREEP_CHECK_WINDOW_S[0]:g}-{CREEP_CHECK_WINDOW_S[1]:g} s: "
              f"{100 * ve.max_relative_creep_error(z, fm, t):.2f} %)")
    k = table.node_index(float(temperature_C))
    paper = table.prony[k] if (table.prony and k is not None) else None
    print(f"  Prony (converted from FM): E0 = {ours.youngs_modulus / mpa:.5g} MPa, sum g = {sum(ours.g):.4f}")
    if paper is not None:
        print(f"  Prony (paper Table 3):     E0 = {paper.youngs_modulus / mpa:.5g} MPa, sum g = {sum(paper.g):.4f}")
    print(f"    {'tau [s]':>9} {'g ours':>9}" + (f" {'g Table3':>9} {'diff':>9}" if paper else ""))
    for i, (tau, g) in enumerate(zip(ours.tau, ours.g)):
        row = f"    {tau:9.0e} {g:9.4f}"
        if paper is not None and i < len(paper.g):
            row += f" {paper.g[i]:9.4f} {g - paper.g[i]:+9.4f}"
        print(row)
    window = f"{CREEP_CHECK_WINDOW_S[0]:g}-{CREEP_CHECK_WINDOW_S[1]:g} s"
    print(f"  max |J_prony/J_FM - 1| over {window}: converted {100 * ve.max_relative_creep_error(ours, fm, t):.3f} %"
          + (f", Table 3 {100 * ve.max_relative_creep_error(paper, fm, t):.3f} %" if paper else ""))
    print("  (Prony coefficients at fixed tau are not unique: different g reproduce the same creep curve.)")
    return 0


def run_fit_plot(args: argparse.Namespace) -> int:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    stress = None if args.stress_mpa is None else args.stress_mpa * ve.MPA
    table = ve.load_ca_mortar_table(None if args.table is None else str(args.table))
    datasets = [(f"{T:g} degC", "FM curve (Table 2)", FIT_PLOT_TIMES_S, fm.creep_compliance(FIT_PLOT_TIMES_S))
                for T, fm in zip(table.temperatures_C, table.fm)]
    datasets += [(path.name, "data", *ve.read_creep_csv(path, stress=stress)) for path in args.csv]

    cols = 2 if len(datasets) > 1 else 1
    rows = -(-len(datasets) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(5.5 * cols, 4.0 * rows), squeeze=False)
    print(f"{'data':<34} {'R2 FM':>8} {'R2 Zener':>9}")
    for ax, (label, kind, t, j) in zip(axes.flat, datasets):
        fm_fit, z_fit = ve.fit_fractional_maxwell(t, j), ve.fit_zener(t, j)
        dense = np.linspace(0.0, float(np.max(t)), 400)
        to_mpa = ve.MPA  # plot J in 1/MPa as the paper
        ax.plot(t, j * to_mpa, "o", ms=2.5, color="0.4", label=kind)
        for fit, style, name in ((fm_fit, "-", "FM"), (z_fit, "--", "Zener")):
            ax.plot(dense, fit.model.creep_compliance(dense) * to_mpa, style,
                    label=f"{name} fit, R$^2$ = {fit.r_squared:.4f}")
        ax.set_title(label)
        ax.set_xlabel("t [s]")
        ax.set_ylabel("creep compliance J [1/MPa]")
        ax.legend(fontsize=8)
        print(f"{label:<34} {fm_fit.r_squared:8.4f} {z_fit.r_squared:9.4f}")
    for ax in list(axes.flat)[len(datasets):]:
        ax.set_visible(False)
    fig.tight_layout()
    args.out.mkdir(parents=True, exist_ok=True)
    out = args.out / "ca_mortar_creep_fits.png"
    fig.savefig(out, dpi=150)
    plt.close(fig)
    print(f"wrote {out}")
    return 0
