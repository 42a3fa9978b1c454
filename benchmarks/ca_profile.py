"""The CA mortar's vertical stress across the track under the probe fastener, static, per mesh.

    python benchmarks/ca_profile.py [--slabs 5] [--variants coarse+track_z paper ...]
                                    [--poisson 0.30 0.40 0.45] [--out docs/ca_stress_profile_cpu.json]

Why: the nested presets' CA mortar stress at the paper's point did not converge statically
(README, mesh convergence). This prints and records the one-point σ_zz of every CA mortar element
in the slice across the track through the probe element (one wheel over the probe, exact LU:
:func:`warptrack.track.static_response.static_wheel_response` with ``profile=True``), for each
mesh variant (the names of ``benchmarks/static_convergence.py``: ``PRESET[+GROUPk...][@FIELD=VALUE...]``)
and each CA mortar Poisson's ratio (Table 7: 0.45), so that a cell whose stress jumps above both
neighbours (a one-point element wider than the stress's boundary layer at the slab's free edge)
can be seen and located. Each record's ``spikes`` lists, per layer of elements through the CA
mortar's thickness, the cells whose stress exceeds both lateral neighbours' by more than
``OVERSHOOT_FRACTION`` (2 %) of the probe-point value, with the excess [kPa]
(:func:`warptrack.track.static_response.profile_excess`).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from harness import git_commit  # noqa: E402
from static_convergence import preset_for  # noqa: E402


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--slabs", type=int, default=5)
    ap.add_argument("--variants", nargs="+", default=["coarse+track_z", "paper"])
    ap.add_argument("--poisson", type=float, nargs="+", default=[0.45])
    ap.add_argument("--out", type=Path)
    args = ap.parse_args(argv)

    import warp as wp

    wp.config.quiet = True
    from warptrack.track.materials import track_materials
    from warptrack.track.static_response import OVERSHOOT_FRACTION, profile_excess, static_wheel_response

    records = {}
    for variant in args.variants:
        preset = preset_for(variant)
        for nu in args.poisson:
            if not 0.0 < nu < 0.5:
                raise SystemExit(f"--poisson {nu}: outside (0, 0.5)")
            base = track_materials()
            mats = dataclasses.replace(base, ca_mortar=dataclasses.replace(base.ca_mortar, poisson=nu))
            r = static_wheel_response(preset, slabs=args.slabs, load_cases={"wheel": [0.0]},
                                      materials=mats, profile=True)
            w = r["cases"]["wheel"]
            prof = w.pop("ca_mortar_profile")
            found = [c for c in profile_excess(prof) if c["excess_kPa"] > OVERSHOOT_FRACTION * w["ca_mortar_stress_kPa"]]
            key = f"{variant} nu={nu:g}"
            records[key] = {"elements": r["elements"], "poisson": nu, "wheel": w, "profile": prof, "spikes": found}
            print(f"{key:36s} {r['elements']:7d} hex  CA point {w['ca_mortar_stress_kPa']:.3f} kPa  "
                  f"spikes: " + (", ".join(f"y={s['y_m']:.3f} z={s['z_m']:.4f} +{s['excess_kPa']:.2f}"
                                           for s in found) or "none"), flush=True)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps({"benchmark": "ca_profile", "git_commit": git_commit(), "slabs": args.slabs,
                                        "spike_fraction": OVERSHOOT_FRACTION, "records": records}, indent=1))


if __name__ == "__main__":
    main()
