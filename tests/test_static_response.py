"""Static response of the track to wheel loads, and why the rail is measured at its foot.

References: static equilibrium (the rail's ends are held along x only, so the fasteners carry the
whole wheel load); the theory of a concentrated force on an elastic solid (Boussinesq, Flamant):
the displacement under the point of application is unbounded, so the finite-element value at
the loaded node grows without limit as the mesh is refined, while the displacement away from
the load converges. The runs measure the rail at its foot for that reason (warptrack/scenario.py).
"""

import dataclasses
import math
import warnings

import numpy as np
import pytest

from warptrack.track.materials import track_materials
from warptrack.track.mesh import PRESETS, refine_preset
from warptrack.track.static_response import static_wheel_response

#: the direct (LU, float64) solve leaves equilibrium residuals at rounding level
EQUILIBRIUM_TOL = 1e-8
#: ratio of successive changes under mesh halving: a convergent quantity of order p >= 1 tends
#: to 2^-p <= 0.5; a logarithmically divergent one to 1. The foot's first ratio (coarse rail,
#: 3 -> 6 -> 12 cells per fastener) is pre-asymptotic (0.70) and only its sign is checked.
CONVERGING_RATIO = 0.5
DIVERGING_RATIO = 0.9


#: With the distributed fastener the rail foot carries the pad's pressure, not three point
#: reactions: its changes under rail refinement are below this fraction of its value (measured
#: 0.12–0.19 % per halving, coarse preset; the head node's grow from 0.9 to 1.3 %).
FOOT_CHANGE_RTOL = 0.003
#: ... and below this fraction of the head node's changes (measured 0.09–0.16): the foot is not
#: following the head's indentation. The point fastener's foot fails both bounds at the first
#: halvings (changes 0.65 %, 0.45 % of the value, 0.41 and 0.27 of the head's).
FOOT_TO_HEAD_MAX = 0.2


def _response(preset, fastener_model="distributed"):
    from warptrack.track.model import TrackOptions

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # element-size check of the coarse preset
        return static_wheel_response(preset, slabs=3, options=TrackOptions(fastener_model=fastener_model))


def test_refine_preset_all_groups_by_two_is_fine():
    """The fine preset is the paper preset refined by 2 in every group of directions."""
    fine = refine_preset("paper", rail=2, track_z=2, track_y=2, x=2, subgrade=2)
    assert dataclasses.replace(fine, name="fine") == PRESETS["fine"]
    with pytest.raises(ValueError, match="group 'ballast'"):
        refine_preset("paper", ballast=2)
    with pytest.raises(ValueError, match=r"factor rail = 0 is outside \[1, 16\]"):
        refine_preset("paper", rail=0)
    with pytest.raises(ValueError, match="surface_cells_z a second time"):
        refine_preset("paper", subgrade=2, surface_z=2)
    parts = refine_preset("paper", surface_z=2, deep_z=2, subgrade_y=2)
    assert parts == dataclasses.replace(refine_preset("paper", subgrade=2), name=parts.name)


def test_static_wheel_load_equilibrium():
    """All fasteners together carry the wheel loads (one wheel, a bogie's two)."""
    r = _response("coarse")
    W = r["wheel_load_N"]
    for name, wheels in (("wheel", 1), ("bogie", 2)):
        total = 1e3 * r["cases"][name]["fastener_total_force_kN"]
        assert math.isclose(total, wheels * W, rel_tol=EQUILIBRIUM_TOL)
        c = r["cases"][name]
        # the load path: rail above slab above base, each pushed down
        assert c["rail_head_displacement_mm"] > c["rail_displacement_mm"] > c["slab_displacement_mm"] > \
            c["base_displacement_mm"] > 0


@pytest.mark.parametrize("fastener_model", ["point", "distributed"])
def test_rail_foot_converges_rail_head_node_does_not(fastener_model):
    """Refining the rail alone (coarse preset, rail cells ×1, 2, 4, 8): under one static wheel the
    rail-top node under the load does not converge (its changes do not shrink: the local
    indentation of a concentrated nodal force grows like log(1/h)); the rail-foot displacement
    does. Point fastener: its successive changes shrink below half. Distributed fastener: the
    foot sits on the pad's pressure and its changes are an order below the head's from the
    first halving on (``FOOT_CHANGE_RTOL`` of the value, under a fifth of the head's), the last
    smaller than the first. The rail starts from 3 cells per fastener spacing (the coarse
    preset's before 63e2d96, which has 2): from 2 the first halving is not yet in the
    logarithmic range (head changes 0.0111, 0.0095, 0.0110 mm)."""
    foot, head = [], []
    base = dataclasses.replace(PRESETS["coarse"], rail_cells_per_fastener=3)
    for k in (1, 2, 4, 8):
        c = _response(refine_preset(base, rail=k), fastener_model)["cases"]["wheel"]
        foot.append(c["rail_displacement_mm"])
        head.append(c["rail_head_displacement_mm"])
    d_foot, d_head = np.diff(foot), np.diff(head)
    assert np.all(d_foot > 0) and np.all(d_head > 0)  # both soften as the rail is refined
    assert np.all(d_head[1:] / d_head[:-1] > DIVERGING_RATIO)
    if fastener_model == "point":
        assert d_foot[2] / d_foot[1] < CONVERGING_RATIO
    else:
        assert np.all(d_foot < FOOT_CHANGE_RTOL * np.asarray(foot[1:]))
        assert np.all(d_foot < FOOT_TO_HEAD_MAX * d_head) and d_foot[-1] < d_foot[0]


def test_static_wheel_response_rejects_bad_input():
    with pytest.raises(ValueError, match="slabs = 4 must be an odd integer >= 3"):
        static_wheel_response("coarse", slabs=4)
    with pytest.raises(ValueError, match="prony_dt"):
        static_wheel_response("coarse", slabs=3, prony_dt=0.0)
    with pytest.raises(ValueError, match="wheel_load"):
        static_wheel_response("coarse", slabs=3, wheel_load=-1.0)
    with pytest.raises(ValueError, match="temperature_C or materials, not both"):
        static_wheel_response("coarse", slabs=3, temperature_C=0.0, materials=track_materials())


def test_ca_profile_is_the_slice_through_the_probe_element():
    """``profile=True`` returns the CA mortar elements of the slice across the track through the
    probe element, sorted by (z, y): the probe element's own stress is one of them, and the
    slice spans the half model's CA mortar from the centre line to the slab edge."""
    from warptrack.track.model import TrackOptions

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # element-size check of the coarse preset
        r = static_wheel_response("coarse", slabs=3, load_cases={"wheel": [0.0]}, profile=True,
                                  options=TrackOptions())
    w = r["cases"]["wheel"]
    p = w["ca_mortar_profile"]
    keys = list(zip(p["z_m"], p["y_m"]))
    assert keys == sorted(keys)
    assert len(set(p["y_m"])) > 3 and len(set(p["z_m"])) == 1  # coarse: one cell through the CA mortar
    assert any(s == w["ca_mortar_element_stress_kPa"] for s in p["stress_kPa"])
    assert 0.0 < min(p["y_m"]) and max(p["y_m"]) < 1.2  # centroids inside the 2.4 m slab's half


def test_ca_pressure_overshoot_grows_with_poisson_ratio():
    """The diagnosis behind the presets' graded lateral cells (README, mesh convergence): with two
    cells through the CA mortar, its σ_zz falls steeply at the slab's free edge, and a one-point
    cell wider than that boundary layer next to the edge cell overshoots both neighbours. The
    overshoot is a near-incompressibility effect: it grows with the CA mortar's Poisson's ratio
    (none at 0.30; Table 7's 0.45 gives 24 % of the point value on this mesh). Reference: a
    laterally confined elastic layer carries a lateral stress ν/(1−ν) times its vertical one
    (0.43 at ν = 0.30, 0.82 at 0.45), which the free edge releases over a boundary layer; exact
    LU solves, so the difference is the mesh's and the material's, not a solver tolerance."""
    from warptrack.track.static_response import OVERSHOOT_FRACTION, profile_excess

    excess = {}
    preset = refine_preset("coarse", track_z=2)
    for nu in (0.30, 0.45):
        base = track_materials()
        mats = dataclasses.replace(base, ca_mortar=dataclasses.replace(base.ca_mortar, poisson=nu))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            r = static_wheel_response(preset, slabs=3, load_cases={"wheel": [0.0]}, materials=mats, profile=True)
        w = r["cases"]["wheel"]
        cells = profile_excess(w["ca_mortar_profile"])
        excess[nu] = max(c["excess_kPa"] for c in cells) / w["ca_mortar_stress_kPa"]
    assert excess[0.30] < OVERSHOOT_FRACTION < excess[0.45]
