"""Static mesh convergence of the track's response to wheel loads, direction by direction.

    python benchmarks/static_convergence.py [--slabs 5] [--variants coarse paper paper+subgrade4 ...]
                                            [--out docs/static_convergence_cpu.json]

Why: the dynamic runs' rail and slab displacements did not converge monotonically from coarse to
paper to fine (docs/mesh_convergence_11slabs_cpu.json) while the CA mortar stress and the fastener
force did. A dynamic run mixes mesh error with the moving load's dynamics; this takes the
dynamics out. The same track (half model, same boundaries) carries static wheel loads
(:func:`warptrack.track.static_response.static_wheel_response`: one wheel over the probe, and a
bogie with one wheel over the probe), on each preset and on presets refined along one group of
directions at a time (:func:`warptrack.track.mesh.refine_preset`), so that a change from one
mesh to the next can be split into the parts that cause it, and a group refined twice or more
shows its order of convergence.

A variant is a preset name or ``PRESET+GROUPk[+GROUPk...]`` (k the factor, default 2), e.g.
``paper+subgrade4`` or ``coarse+rail2+x2``, optionally followed by ``@FIELD=VALUE`` settings of
the preset, e.g. ``paper@subgrade_grading=1.3``. Groups: rail, track_z, track_y, x, subgrade.
Each variant's record: elements, DOFs, solve time and, per load case, the keys of
:data:`warptrack.track.static_response.RESPONSE_KEYS`. The CPU (scipy SuperLU) solves; the
direct solve's memory limits a variant to about 3e5 DOFs on a 24 GB machine.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import re
import sys
import warnings
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from harness import git_commit  # noqa: E402

DEFAULT_VARIANTS = ["coarse", "paper", "paper+rail", "paper+track_z", "paper+track_y", "paper+x",
                    "paper+subgrade", "coarse+rail", "coarse+rail4", "coarse+rail8", "paper+rail4",
                    "paper+subgrade4"]


def _field_value(variant: str, key: str, text: str):
    """``text`` as a value of MeshPreset field ``key`` by its declared type: int, float, or
    ``none`` for an optional field (e.g. ``patch_extent_y=none``: up to the fastener line)."""
    from warptrack.track.mesh import MeshPreset

    kind = str({f.name: f.type for f in dataclasses.fields(MeshPreset)}[key])
    try:
        if text.strip().lower() == "none":
            if "None" not in kind:
                raise ValueError("not optional")
            return None
        return int(text) if kind == "int" else float(text)
    except ValueError as exc:
        raise SystemExit(f"variant {variant!r}: {key} = {text!r} is not a valid {kind} ({exc})") from None


def preset_for(variant: str):
    """The :class:`MeshPreset` of a variant name."""
    from warptrack.track.mesh import PRESETS, REFINEMENT_GROUPS, refine_preset

    variant, *sets = variant.split("@")
    base, *groups = variant.split("+")
    if base not in PRESETS:
        raise SystemExit(f"variant {variant!r}: unknown preset {base!r}; presets are {sorted(PRESETS)}")
    factors = {}
    for g in groups:
        m = re.fullmatch(r"([a-z_]+?)(\d*)", g)
        if m is None or m.group(1) not in REFINEMENT_GROUPS:
            raise SystemExit(f"variant {variant!r}: unknown group {g!r}; groups are {sorted(REFINEMENT_GROUPS)}")
        factors[m.group(1)] = int(m.group(2) or 2)
    preset = refine_preset(base, **factors)
    fields = {}
    for item in sets:
        key, _, value = item.partition("=")
        if not hasattr(preset, key) or key == "name":
            raise SystemExit(f"variant {variant!r}: {key!r} is not a MeshPreset field")
        fields[key] = _field_value(variant, key, value)
    return dataclasses.replace(preset, name="@".join([variant, *sets]), **fields)


def markdown(rec: dict, case: str = "bogie") -> str:
    """A table of one load case over the variants of a record (the values; changes are read off)."""
    keys = ["rail_displacement_mm", "rail_head_displacement_mm", "slab_displacement_mm",
            "base_displacement_mm", "ca_mortar_stress_kPa", "fastener_force_kN"]
    short = ["rail foot [mm]", "rail head [mm]", "slab [mm]", "base [mm]", "CA stress [kPa]", "fastener [kN]"]
    lines = ["| variant | hex | " + " | ".join(short) + " |", "|---|---|" + "---|" * len(keys)]
    for v, r in rec["variants"].items():
        c = r["cases"][case]
        lines.append(f"| {v} | {r['elements']} | " + " | ".join(f"{c[k]:.4g}" for k in keys) + " |")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--slabs", type=int, default=5)
    ap.add_argument("--variants", nargs="+", default=DEFAULT_VARIANTS)
    ap.add_argument("--prony-dt", type=float, default=0.03, help="Prony increment [s]")
    ap.add_argument("--temperature-c", type=float, default=20.0)
    ap.add_argument("--fastener-model", choices=["distributed", "point"], default="distributed",
                    help="TrackOptions.fastener_model")
    ap.add_argument("--tie-penalty", type=float, nargs="+", default=[100.0],
                    help="TrackOptions.tie_penalty; several values run every variant with each")
    ap.add_argument("--out", type=Path)
    ap.add_argument("--report", type=Path, help="print the markdown table of a written record and stop")
    a = ap.parse_args(argv)
    if a.report:
        rec = json.loads(a.report.read_text())
        for case in ("wheel", "bogie"):
            print(f"load case {case}:\n" + markdown(rec, case) + "\n")
        return 0
    import warp as wp

    from warptrack.track.model import TrackOptions
    from warptrack.track.static_response import static_wheel_response

    wp.config.quiet = True
    presets = [preset_for(v) for v in a.variants]  # fail early on a bad name
    rec = {"benchmark": "static_convergence", "git_commit": git_commit(), "slabs": a.slabs,
           "prony_dt_s": a.prony_dt, "temperature_C": a.temperature_c, "fastener_model": a.fastener_model,
           "tie_penalty": a.tie_penalty, "device": "cpu", "variants": {}}
    runs = [(v if len(a.tie_penalty) == 1 else f"{v}#tie_penalty={t:g}", p, t)
            for t in a.tie_penalty for v, p in zip(a.variants, presets)]
    for v, p, tie in runs:
        options = TrackOptions(half_model=True, fastener_model=a.fastener_model, tie_penalty=tie)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # the element-size check: known for these meshes
            r = static_wheel_response(p, slabs=a.slabs, prony_dt=a.prony_dt, temperature_C=a.temperature_c,
                                      options=options)
        rec["variants"][v] = r
        print(f"{v:24s} {r['elements']:7d} hex  solve {r['solve_s']:6.1f} s  " + "  ".join(
            f"{k}: " + " ".join(f"{q.replace('_displacement_mm', '')[:9]} {val:.5g}" for q, val in c.items())
            for k, c in r["cases"].items()), flush=True)
        if a.out:
            a.out.parent.mkdir(parents=True, exist_ok=True)
            a.out.write_text(json.dumps(rec, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
