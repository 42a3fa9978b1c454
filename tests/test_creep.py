"""FE creep test of the CA mortar (issue 4; Chen et al., Lubricants 2025, 13(2), 58, Figure 6).

The φ110 × 110 mm cylinder under 0.1 MPa, solved as a quasi-static viscoelastic history
(:mod:`warptrack.creep`), on the CPU device. What is checked, and against what:

* Mesh: the section is a regular 4·core-gon, so its volume is exactly A_poly·H and falls short of
  π r² H by the chord error 1 − sin(x)/x < x²/6, x = 2π/(4·core) (Taylor remainder). No element
  inverted; the top-face weights ∫N_I dA reproduce area and first moments of each quad (the
  bilinear interpolation is exact for linear fields); the nodal forces sum to σ·A_mesh.
* Frictionless bottom: the stress is uniaxial and uniform, which one-point hexahedra reproduce
  exactly (patch test); J_FE must equal the exact Prony creep compliance up to the time
  discretisation, and J_FM within the issue's 2 %.
* Clamped bottom (the paper's support): the coarse mesh misses 2 % — it is ~9 % too stiff — and
  the clamping is the whole reason. By the correspondence principle (one relaxation function for all
  stress components, constant ν) J_clamped(t) = c · J_frictionless(t) with the elastic factor c of
  two static solves (0.264 < c < 1 rigorously). So we check J_clamped/J_Prony = c at the first
  increment, its drift against the bound set by the non-relaxing hourglass stiffness, and
  J_clamped / (c J_FM) within 2 %.

The CI histories use a coarse time grid (:data:`CI_STEPS_PER_DECADE` in the 1–3000 s window,
:data:`CI_STEPS_BEFORE` before it) because each increment is one static solve (a sparse LU
factorisation per Δt on the CPU, ~0.1 s for the coarse mesh; matrix-free CG ~0.5 s). The
paper-size cylinder is in ``benchmarks/bench_creep.py`` and in the slow-marked test.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from warptrack import creep
from warptrack import viscoelastic as ve
from warptrack.cli import main
from warptrack.mesh import HEX_FACES

TEMPERATURES_C = (-20.0, 0.0, 20.0, 40.0)
DEVICE = "cpu"

CREEP_TARGET = 0.02
"""Issue 4: J_FE/J_FM within 2 % over 1–3000 s at all four temperatures (the paper reports 1.97 %)."""

CI_STEPS_PER_DECADE = 3
CI_STEPS_BEFORE = 1
"""CI time grid: 3 increments per decade in the window, 1 per decade from 1e-3 s to 1 s."""

TIME_STEP_TOL = 0.005
"""Time-discretisation error of J on the CI grid. The Prony recursion is exact for a strain
linear over each increment; the error of that piecewise-linear strain is second order in
Δ ln t, ~ (Δ ln t)²/12 · |d² ln J / d(ln t)²| per unit of memory; with J ~ t^α (α <= 0.32, Table 2)
and Δ ln t = ln 10 / 3 = 0.77 that is (0.59/12)·α·(1 − α) <= 1.1 %, reduced by the fading memory
to a fraction; 0.5 % is the bound the solver's own Prony creep verification uses (issue 3, 0.5 %)
and is a quarter of the 2 % target, so that passing it leaves the target to the mesh."""

MESH_EXACT_RTOL = 1.0e-12
"""Identities in float64 on the host (volume = polygon area × height, Σ∫N dA = area): rounding only."""

FLOAT32_RTOL = 1.0e-6
"""Nodal load sums read back from a device array: float32 (eps 6e-8) summed over ~100 nodes."""

MIN_SCALED_JACOBIAN = 0.5
"""Mesh quality floor: a corner angle of 30° or 150° has a scaled Jacobian of sin 30° = 0.5. A plain
O-grid without the core bulge has 135° corners (0.71); below 0.5 the one-point element's hourglass
modes and the stable time step both degrade."""

CLAMP_T1_TOL = 3.0e-3
"""At the first increment (the load ramped over [0, 1 ms]) J_clamped/J_Prony must equal the elastic
factor c up to the ramp's relaxation, Σ g_i t1/(2 τ_i) <= 0.2 % for the four series (g_1 <= 0.03 at
τ = 10 ms), and the CG tolerance (1e-6); 0.3 % still catches a support or load that differs
between the models (errors of order 1 − c = 8 %)."""

CLAMP_BOUNDS = ((1.0 + 0.45) * (1.0 - 2 * 0.45) / (1.0 - 0.45), 1.0)
"""Rigorous bounds on c for ν = 0.45: a constraint only stiffens (c < 1), and no support makes the
column stiffer than fully restrained lateral strain, modulus (1−ν)E/((1+ν)(1−2ν)), c > 0.264."""


@pytest.fixture(scope="module")
def clamp():
    return creep.clamping_factor("coarse", DEVICE)


_HISTORIES: dict = {}


def history(temperature_C: float, bottom: str) -> creep.CreepResult:
    """Coarse-mesh history on the CI grid, computed once per (temperature, bottom)."""
    key = (temperature_C, bottom)
    if key not in _HISTORIES:
        _HISTORIES[key] = creep.run_creep(temperature_C, "coarse", bottom, DEVICE, per_decade=CI_STEPS_PER_DECADE,
                                          per_decade_before=CI_STEPS_BEFORE)
    return _HISTORIES[key]


# --- mesh and load ------------------------------------------------------------------------------


@pytest.mark.parametrize("preset", ["coarse", "paper"])
def test_cylinder_mesh_volume_and_quality(preset):
    """Volume = regular-polygon area × H exactly; short of π r² H by less than the chord error
    bound x²/6; element count as the preset states; no inverted or badly shaped element."""
    cyl = creep.cylinder_mesh(preset)
    spec = cyl.spec
    from warptrack.mesh import hex_geometry

    vol = hex_geometry(cyl.nodes, cyl.hexes).volume
    assert np.all(vol > 0.0)
    assert len(cyl.hexes) == spec.hex_count == {"coarse": 384, "paper": 13328}[preset]
    n_sides = 4 * spec.core
    poly = 0.5 * n_sides * spec.radius**2 * math.sin(2 * math.pi / n_sides)
    np.testing.assert_allclose(vol.sum(), poly * spec.height, rtol=MESH_EXACT_RTOL)
    deficit = 1.0 - vol.sum() / (math.pi * spec.radius**2 * spec.height)
    assert 0.0 < deficit < (2 * math.pi / n_sides) ** 2 / 6.0
    assert creep.min_scaled_jacobian(cyl.nodes, cyl.hexes) > MIN_SCALED_JACOBIAN
    # the rim nodes lie on the circle, the top and bottom faces on z = H and z = 0
    r = np.hypot(cyl.nodes[:, 0], cyl.nodes[:, 1])
    assert np.isclose(r.max(), spec.radius, rtol=MESH_EXACT_RTOL)
    assert np.allclose(cyl.nodes[cyl.top_faces, 2], spec.height)
    assert np.allclose(cyl.nodes[cyl.bottom_nodes, 2], 0.0)
    assert cyl.nodes[cyl.centre_node, :2].tolist() == [0.0, 0.0]
    # every hexahedron face is shared by two elements or lies on the boundary (a closed, conforming mesh)
    faces = np.sort(cyl.hexes[:, HEX_FACES].reshape(-1, 4), axis=1)
    _, counts = np.unique(faces, axis=0, return_counts=True)
    assert counts.max() == 2
    boundary = int(np.sum(counts == 1))
    assert boundary == 2 * (spec.core**2 + 4 * spec.core * spec.ring) + 4 * spec.core * spec.layers


def test_face_weights_integrate_linear_fields():
    """∫N_I dA of a bilinear quad: Σ_I w_I f(x_I) = ∫ f dA for f = 1, x, y (exact for linear f), on
    seeded random convex plane quads; compared with the polygon's area and centroid formulas."""
    rng = np.random.default_rng(11)
    tested = 0
    for _ in range(200):
        ang = np.sort(rng.uniform(0, 2 * np.pi, 4))
        rad = rng.uniform(0.5, 1.5, 4)
        pts = np.stack([rad * np.cos(ang), rad * np.sin(ang), np.zeros(4)], -1) + [rng.normal(), rng.normal(), 0.3]
        x, y = pts[:, 0], pts[:, 1]
        ex, ey = np.roll(x, -1) - x, np.roll(y, -1) - y
        if np.any(ex * np.roll(ey, -1) - ey * np.roll(ex, -1) <= 0):  # keep convex quads only
            continue
        cross = x * np.roll(y, -1) - np.roll(x, -1) * y
        area = 0.5 * cross.sum()
        cx = (x + np.roll(x, -1)) @ cross / (6 * area)
        cy = (y + np.roll(y, -1)) @ cross / (6 * area)
        w = creep.face_weights(pts, np.arange(4)[None])
        np.testing.assert_allclose(w.sum(), area, rtol=MESH_EXACT_RTOL)
        np.testing.assert_allclose([w @ x, w @ y], [cx * area, cy * area], rtol=1e-10, atol=1e-12)
        tested += 1
    assert tested >= 20


def test_top_forces_consistent(clamp):
    """The top-face nodal forces sum to σ·A_mesh (the traction on the meshed face), are not equal
    shares (corner nodes of the rim carry less than interior ones), and the mean top displacement of
    a uniform field is that field."""
    cm = creep.build_creep_model(20.0, "coarse", "clamped", DEVICE)
    f = cm.model.load_force.numpy().astype(np.float64)
    node = cm.model.load_node.numpy()
    np.testing.assert_allclose(-f[:, 2].sum(), creep.CREEP_STRESS * cm.mesh.section_area, rtol=FLOAT32_RTOL)
    assert np.all(f[:, :2] == 0.0)
    assert np.ptp(f[:, 2]) > 0.1 * np.abs(f[:, 2]).mean()  # not an equal split
    assert sorted(node.tolist()) == sorted(cm.top_nodes.tolist())
    u = np.zeros((cm.model.node_count, 3))
    u[:, 2] = -1.0e-4
    assert math.isclose(creep.mean_top_displacement(cm, u), 1.0e-4, rel_tol=MESH_EXACT_RTOL)


def test_creep_times_grid():
    t = creep.creep_times(per_decade=3, per_decade_before=1)
    assert t[0] == creep.CREEP_T_FIRST and math.isclose(t[-1], creep.CREEP_WINDOW_S[1])
    assert np.any(np.isclose(t, 1.0)) and np.all(np.diff(t) > 0)
    with pytest.raises(ValueError, match="t_first"):
        creep.creep_times(t_first=2.0)


# --- clamping factor ------------------------------------------------------------------------------


def test_clamping_factor_bounds(clamp):
    """0.264 < c < 1 (rigorous); the frictionless elastic solve is the uniaxial σH/E (mesh-exact,
    float32 and CG tolerance only) and has no hourglass energy."""
    lo, hi = CLAMP_BOUNDS
    assert lo < clamp["factor"] < hi
    np.testing.assert_allclose(clamp["u_frictionless_m"], clamp["u_uniaxial_reference_m"], rtol=1e-5)
    assert clamp["hourglass_energy_share_frictionless"] < 1e-8
    assert 0.0 < clamp["hourglass_energy_share_clamped"] < 0.05  # ANSYS AENE/SENE guideline, NOTES.md


# --- creep histories ------------------------------------------------------------------------------


@pytest.mark.parametrize("temperature_C", TEMPERATURES_C)
def test_creep_frictionless_matches_fm_and_prony(temperature_C):
    """Frictionless bottom: uniaxial stress, exact on the mesh. J_FE vs the exact Prony compliance
    within the time-step tolerance; vs the FM compliance within the 2 % target."""
    r = history(temperature_C, "frictionless")
    assert r.max_error_prony < TIME_STEP_TOL, r.summary()
    assert r.max_error_fm < CREEP_TARGET, r.summary()


@pytest.mark.parametrize("temperature_C", TEMPERATURES_C)
def test_creep_clamped_gap_is_the_clamping(clamp, temperature_C):
    """Clamped bottom (the paper's): the whole gap to J_FM beyond 2 % is the clamping.

    J_cl < J_fr at every time. The frictionless cylinder gives J_Prony (previous test), so the
    clamped curve is compared with J_Prony: (1) J_cl/J_Prony = c (the elastic factor) at the first increment; (2) over the window
    J_cl/J_Prony drifts below c only by what the non-relaxing hourglass stiffness explains: to first
    order, an extra stiffness of share s_hg (elastic hourglass energy share) that does not soften
    while the material softens by J(t)/J(0) lowers the compliance by s_hg (J(t)/J(0) − 1), and never
    rises above c beyond the step error; (3) with the clamping factor divided out the clamped curve
    meets the 2 % target. The raw clamped error is in the failure message."""
    cl = history(temperature_C, "clamped")
    c = clamp["factor"]
    assert np.all(cl.J_FE < history(temperature_C, "frictionless").J_FE)  # a constraint only stiffens
    ratio = cl.J_FE / cl.J_Prony
    assert abs(ratio[0] / c - 1.0) < CLAMP_T1_TOL
    prony = ve.ca_mortar_prony(temperature_C)
    softening = cl.J_Prony / prony.creep_compliance(0.0) - 1.0
    drift = ratio / c - 1.0
    sel = cl.in_window
    lower = -clamp["hourglass_energy_share_clamped"] * softening - TIME_STEP_TOL
    assert np.all(drift[sel] > lower[sel]), (drift[sel], lower[sel])
    assert np.all(drift[sel] < TIME_STEP_TOL)
    removed = np.abs(cl.J_FE[sel] / (c * cl.J_FM[sel]) - 1.0).max()
    assert removed < CREEP_TARGET, (
        f"clamping removed: {removed:.4f}; raw clamped error {cl.max_error_fm:.4f}, c = {c:.4f}")


# --- CLI ---------------------------------------------------------------------------------------


def test_cli_writes_files(tmp_path):
    out = tmp_path / "creep"
    rc = main(["creep", "--temperature-c", "40", "--mesh", "coarse", "--bottom", "frictionless",
               "--steps-per-decade", "1", "--out", str(out)])
    assert rc == 0
    for name in ("creep_history.csv", "creep_summary.json", "creep_compliance.png"):
        assert (out / name).stat().st_size > 0
    summary = json.loads((out / "creep_summary.json").read_text())
    assert summary["temperature_C"] == 40.0 and summary["hex_count"] == 384 and summary["bottom"] == "frictionless"
    assert {"max_error_vs_fm", "max_error_vs_prony", "clamping", "node_count"} <= summary.keys()
    assert "correspondence" in summary["clamping"]["explanation"]
    t, j = ve.read_creep_csv(out / "creep_history.csv")  # readable by the fit tools
    assert t[0] == creep.CREEP_T_FIRST and np.all(j > 0)
    assert (out / "creep_compliance.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_cli_rejects_temperature_outside_table(tmp_path, capsys):
    rc = main(["creep", "--temperature-c", "60", "--out", str(tmp_path)])
    assert rc == 2
    assert "temperature_C = 60" in capsys.readouterr().err
    assert not (tmp_path / "creep_summary.json").exists()


# --- slow: time-step convergence and the paper-size mesh -----------------------------------------


@pytest.mark.slow
def test_time_step_converges_second_order():
    """Frictionless coarse cylinder at −20 °C (largest creep): max |J_FE/J_Prony − 1| over the
    window for 5, 10, 20 increments per decade; the observed order log2(e_k/e_2k) must lie in
    [1.5, 2.5] around the scheme's 2 (fading memory and float32 blur it; below 1.5 the recursion
    would be first order)."""
    errors = [creep.run_creep(-20.0, "coarse", "frictionless", DEVICE, per_decade=n).max_error_prony
              for n in (5, 10, 20)]
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert np.all((orders > 1.5) & (orders < 2.5)), (errors, orders)


@pytest.mark.slow
@pytest.mark.parametrize("temperature_C", TEMPERATURES_C)
def test_creep_paper_mesh(temperature_C):
    """Paper-size cylinder (13,328 hexahedra), 20 increments per decade (the default), on CUDA when
    present (on CPU each increment is a sparse LU of ~44k DOFs, > 30 s here: hours in all). Frictionless: J_FE = J_Prony within the default
    grid's step error (1e-4 at 20 per decade, second order from the CI grid's 0.5 %: 0.5 % ·
    (3/20)² ~ 1e-4, bounded here by 1e-3) and J_FM within 2 %. Clamped: as the coarse test, with
    the paper mesh's own elastic clamping factor."""
    import warp as wp

    device = "cuda:0" if wp.is_cuda_available() else DEVICE
    clamp = creep.clamping_factor("paper", device)
    cl = creep.run_creep(temperature_C, "paper", "clamped", device)
    fr = creep.run_creep(temperature_C, "paper", "frictionless", device)
    assert fr.max_error_prony < 1e-3 and fr.max_error_fm < CREEP_TARGET
    c = clamp["factor"]
    assert CLAMP_BOUNDS[0] < c < 1.0
    sel = cl.in_window
    assert np.abs(cl.J_FE[sel] / (c * cl.J_FM[sel]) - 1.0).max() < CREEP_TARGET
