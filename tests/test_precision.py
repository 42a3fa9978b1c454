"""Float32 precision of the explicit step: a position that moves by less than one ulp per step,
and a preloaded track that must stay at rest.

Both are exact statements (a rigid body in uniform motion, a structure in static equilibrium), so
the tolerances are set by float32 rounding alone, each explained at its constant.
"""

import warnings

import numpy as np
import pytest

from warptrack.builder import ModelBuilder
from warptrack.materials import Material
from warptrack.model import Control
from warptrack.solver import ExplicitSolver, SolverConfig

#: the remainder (< ½ ulp(5 mm) = 2.3e-10 m) is itself float32, so each step may lose up to
#: 2.3e-10 · 2⁻²⁴ ≈ 1.4e-17 m; with a constant velocity that rounding can repeat, so 2000 steps
#: allow 2.8e-14 m (plain float32 would be off by the whole motion, 3e-7 m)
STEPS = 2000
POSITION_TOL_M = STEPS * 2.3e-10 * 2.0**-24
#: a structure at rest in float32 keeps a kinetic energy of the order of (rounding ε ≈ 6e-8)²
#: times its strain energy, ~4e-15 U; 1e-12 U leaves a factor 250. Without the compensated
#: update and the corner differences the 3-slab track reached 3.8e-9 U in 1000 steps (2.9e-15 now).
REST_KINETIC_TO_STRAIN = 1e-12


def test_rigid_motion_below_one_ulp_per_step(device):
    """A free element translating at 1e-4 m/s from u = 5 mm, Δt = 1.5 µs: each step adds
    1.5e-10 m, below half an ulp of 5 mm (2.3e-10 m), so plain float32 positions would never
    move. With the integrator's remainder the position is u0 + n Δt v (exact kinematics)."""
    b = ModelBuilder()
    b.add_material(Material(name="steel", density=7850.0, youngs_modulus=2.1e11, poisson=0.3))
    b.add_block("cube", (0, 0, 0), (0.011, 0.011, 0.011), (1, 1, 1), 0)
    model = b.finalize(device)
    solver = ExplicitSolver(model, SolverConfig(hourglass="enhanced"))
    a, c = model.state(), model.state()
    u0, v0, dt, steps = 5e-3, 1e-4, 1.5e-6, STEPS
    a.set_displacement(np.full((model.node_count, 3), u0))
    a.node_v.assign(np.full((model.node_count, 3), v0, dtype=np.float32))
    ctl = Control()
    for _ in range(steps):
        solver.step(a, c, ctl, dt)
        a, c = c, a
    v32 = float(np.float32(v0))  # the velocity is float32: the exact motion uses its value
    expected = u0 + steps * np.float64(np.float32(dt)) * v32
    u = a.displacement()
    assert np.max(np.abs(u - expected)) < POSITION_TOL_M
    assert np.all(a.node_u.numpy() != np.float32(u0))  # the float32 part moved too


@pytest.fixture(scope="module")
def three_slab_track():
    from warptrack.track.geometry import TrackGeometry
    from warptrack.track.materials import track_materials
    from warptrack.track.model import TrackOptions, build_track_model

    def build(device):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # the coarse preset's wavelength warning
            return build_track_model(TrackGeometry(slab_count=3), track_materials(20.0), "coarse", device,
                                     TrackOptions(half_model=True))[0]
    return build


def _released_at_rest(model, method: str, restart: bool = False) -> dict:
    """Solve the track's self-weight statically with ``method``, release it for 1000 steps and
    check that it stays at rest (kinetic energy below REST_KINETIC_TO_STRAIN of the strain
    energy); returns the static solve's report. ``restart``: solve a second time, starting from
    the first solution, whose displacement has a float32 remainder (as the preload's wheel-load
    solves start from the self-weight state)."""
    solver = ExplicitSolver(model, SolverConfig(hourglass="enhanced"))
    ctl = Control(gravity=(0.0, 0.0, -9.81))
    a, b = model.state(), model.state()
    info = solver.solve_static(a, b, ctl, method=method)
    if restart:
        assert np.any(b.node_u_lo.numpy() != 0.0)
        a.assign(b)
        info = solver.solve_static(a, b, ctl, method=method)
    a.assign(b)
    dt = solver.stable_dt()
    for _ in range(1000):
        solver.step(a, b, ctl, dt)
        a, b = b, a
    e = solver.energies(a)
    assert e["kinetic"] < REST_KINETIC_TO_STRAIN * e["strain"]
    return info


def test_preloaded_track_stays_at_rest(device, three_slab_track):
    """The coarse 3-slab track under self-weight, solved statically and released: nothing may
    move (static equilibrium). The rail's 11 mm steel cells ride on a ~1 mm settlement; summing
    their strains from absolute float32 displacements rounds that translation into stress noise
    that pumps energy into the rail (the failure this guards against). The direct solve is exact
    on every device."""
    _released_at_rest(three_slab_track(device), "direct")


def test_static_solve_from_a_displaced_state_is_at_rest(device, three_slab_track):
    """A static solve that starts from a displaced state (here: from its own solution) must take
    that state's float32 remainder into its residual. The direct solve once formed the
    right-hand side from the float32 part only and then added its increment to the full
    displacement, so it returned the solution plus the remainder (~5e-10 m): released, that
    track kept 7.5e-12 U of kinetic energy, above the bound (found in review, NOTES.md §11)."""
    _released_at_rest(three_slab_track(device), "direct", restart=True)


def test_cg_preload_is_at_rest(device, three_slab_track):
    """The same release after the CG static solve that a GPU run's preload uses (float32 CG,
    then mixed-precision refinement, ``ExplicitSolver._refine_cg``): the track must stay at rest
    as after the exact solve. Without the refinement the same CG solve left 8.8e-8 U of kinetic
    energy on the CPU (9e-8 U on an H200, benchmarks/RESULTS.md), and the full-width coarse case
    rang at 1.1 g of CA mortar acceleration against 0.39 g (benchmarks/NOTES.md §11). Same bound
    as above."""
    if not device.startswith("cuda"):
        pytest.skip("Warp's CG costs ~30 ms per dot product on the CPU (this solve: 4.6 min), and "
                    "CPU runs preload with the direct or host solve; run once here on the CPU: "
                    "4.5e-15 U with the refinement (NOTES.md §11)")
    info = _released_at_rest(three_slab_track(device), "cg")
    assert info["method"] == "cg" and info["refinements"] >= 1
