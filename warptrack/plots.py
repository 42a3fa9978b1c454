"""Plots of a run directory in the paper's figure styles (matplotlib imported inside)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np


def paper_table8() -> dict:
    """Table 8 of the paper (shipped copy): quantities, paper, literature model, measured ranges."""
    try:
        import tomllib
    except ModuleNotFoundError:  # pragma: no cover
        import tomli as tomllib
    path = Path(__file__).parent / "data" / "paper_table8.toml"
    with open(path, "rb") as f:
        return tomllib.load(f)


def plot_run(out, columns, rows, summary, u_ref, sc) -> None:
    """Figure-10-style time histories at the probe and a Figure-11/Table-8-style comparison."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out)
    col = {c: i for i, c in enumerate(columns)}
    if len(rows) < 2:
        return
    t = rows[:, col["time"]]
    p = sc.probe
    panels = [
        ("rail displacement (foot) [mm]", -1e3 * (rows[:, col["u:rail_foot"]] - u_ref[p.rail_foot_node, 2])),
        ("slab displacement [mm]", -1e3 * (rows[:, col["u:slab"]] - u_ref[p.slab_top_node, 2])),
        ("CA mortar displacement [mm]", -1e3 * (rows[:, col["u:ca_top"]] - u_ref[p.ca_top_node, 2])),
        ("CA mortar stress [kPa]", -1e-3 * (rows[:, col["s:ca_mortar"]] - rows[0, col["s:ca_mortar"]])),
        ("fastener force [kN]", 1e-3 * (sum(rows[:, col[c]] for c in columns if c.startswith("f:fastener_"))
                                        - sum(rows[0, col[c]] for c in columns if c.startswith("f:fastener_")))),
        ("wheel-rail force [kN]", 1e-3 * rows[:, [col[c] for c in columns if c.startswith("wheel_force_")]]),
    ]
    fig, axes = plt.subplots(3, 2, figsize=(11, 8), sharex=True)
    for ax, (label, y) in zip(axes.ravel(), panels):
        ax.plot(t, y, lw=0.8)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    for ax in axes[-1]:
        ax.set_xlabel("time [s]")
    fig.suptitle(f"Probe: fastener {p.fastener} of slab {p.slab} (downward / compressive positive)")
    fig.tight_layout()
    fig.savefig(out / "figure10_histories.png", dpi=120)
    plt.close(fig)

    ref = paper_table8()
    q = ref["quantities"]
    ours = [summary.get(k) or math.nan for k in q]
    fig, axes = plt.subplots(1, len(q), figsize=(13, 3.6))
    for i, (ax, name) in enumerate(zip(axes, q)):
        bars = [ours[i], ref["paper"][i], ref["literature_model"][i]]
        ax.bar([0, 1, 2], bars, color=["tab:blue", "tab:orange", "tab:gray"])
        for j, (lo, hi) in enumerate([(ref["measured_a_low"][i], ref["measured_a_high"][i]),
                                      (ref["measured_b_low"][i], ref["measured_b_high"][i])]):
            lo = 0.0 if (lo is None or (isinstance(lo, float) and math.isnan(lo))) else lo
            ax.fill_between([-0.5, 2.5], [lo, lo], [hi, hi], alpha=0.15, color=["green", "purple"][j],
                            label=["measured a", "measured b"][j])
        ax.set_xticks([0, 1, 2], ["warptrack", "paper", "ref. [36]"], rotation=20)
        ax.set_title(name, fontsize=9)
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out / "figure11_table8.png", dpi=120)
    plt.close(fig)


def plot_energy(out, samples: list[dict]) -> None:
    """energy.png: the energy accounts of a run (``energy.csv``'s samples, totals of track and
    vehicle) as changes since the baseline (the preloaded state) against time, as ABAQUS's ALLKE,
    ALLSE, ALLAE, ALLVD+ALLCD and ALLWK, and the balance (ETOTAL), whose smallness against the
    work is the integration's check."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if len(samples) < 2:
        return
    t = np.array([e.get("time_s", math.nan) for e in samples])

    def change(names):
        return np.array([sum(e.get(k, 0.0) - samples[0].get(k, 0.0) for k in names) for e in samples])

    dissipated = [k for k in samples[0] if k.startswith("dissipated_")]
    curves = [("kinetic", ["kinetic"]), ("strain", ["strain"]), ("hourglass", ["hourglass"]),
              ("dissipated", dissipated), ("external work", ["external_work"]), ("balance", ["balance"])]
    fig, ax = plt.subplots(figsize=(8, 4.5))
    for label, names in curves:
        ax.plot(t, change(names), lw=1.0, ls="--" if label == "balance" else "-", label=label)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("change since the preloaded state [J]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(Path(out) / "energy.png", dpi=120)
    plt.close(fig)
