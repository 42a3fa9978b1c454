"""Multi-point springs (kernels/springs.py, warptrack/springs.py) and distributing couplings.

References: the springs' forces are −Gᵀ(k G u + c G v) by definition (float32 kernel against
float64 host matrix); a lone spring on free point masses is a one-DOF oscillator of
ω² = k Σ|g|²/m (which ``stable_dt`` uses), integrated by central differences with the period
error (ωΔt)²/24; consistent loads of a uniform pressure integrate the bilinear shape functions
exactly on rectangles; a distributing coupling recovers a rigid motion exactly.
"""

import math

import numpy as np
import pytest
import warp as wp

from warptrack.builder import ModelBuilder
from warptrack.materials import Material
from warptrack.model import Control
from warptrack.solver import SHORT_SPRING_ENTRIES_MAX, ExplicitSolver, SolverConfig
from warptrack.springs import coupling_rows, rectangle_weights, spring_matrix
from warptrack.static import assemble_stiffness

#: float32 kernel sums of ~10 products against float64: 1e-6 of the largest force
FLOAT32_FORCE_TOL = 1e-6
#: float64 identities on O(1) data
ROUNDING = 1e-12
#: K·u against the float32 kernels over elements and springs (as tests/test_static.py: ~100
#: float32 roundings per force)
FLOAT32_OPERATOR_TOL = 1e-5
#: measured period against the discrete frequency: zero crossings interpolated linearly at 16
#: samples per period (the curve is near-linear there) and the soft elements' residual stiffness
PERIOD_RTOL = 1e-3
#: the scheme's period shortening at ωΔt = 0.4 is 0.67 %: the measurement must resolve it
SHORTENING_MIN = 5e-3
#: the quadtree's resolution on skewed faces: cut cells of 2^-7 of a face decided by midpoint
QUADTREE_TOL = 5e-3


def _block(device, soft=False, long_spring=False):
    """A 3 × 2 × 1 block with three springs across it (random coefficients, seeded); with
    ``long_spring`` a fourth of 20 entries (the others have 5)."""
    b = ModelBuilder()
    E = 1.0 if soft else 2e7  # soft: the elements carry (almost) nothing, the springs everything
    b.add_material(Material(name="m", density=1000.0, youngs_modulus=E, poisson=0.3))
    b.add_block("a", (0, 0, 0), (0.3, 0.2, 0.1), (3, 2, 1), 0)
    rng = np.random.default_rng(7)
    n = b.mesh.node_count
    for k in range(3):
        nodes = rng.choice(n, size=5, replace=False)
        b.add_spring(nodes, rng.normal(size=(5, 3)), stiffness=1e6 * (k + 1), damping=50.0 * k)
    if long_spring:
        b.add_spring(rng.choice(n, size=20, replace=False), rng.normal(size=(20, 3)), stiffness=3e6, damping=20.0)
    return b.finalize(device)


def test_spring_forces_are_the_host_matrix(device):
    """Kernel forces (eval + fixed-order scatter) = −Gᵀ(k ⊙ G u + c ⊙ G v) for random u, v."""
    model = _block(device)
    solver = ExplicitSolver(model)
    rng = np.random.default_rng(1)
    u = rng.normal(size=(model.node_count, 3)) * 1e-4
    v = rng.normal(size=(model.node_count, 3)) * 1e-2
    s = model.state()
    s.node_u.assign(u.astype(np.float32))
    s.node_v.assign(v.astype(np.float32))
    f = wp.zeros(model.node_count, dtype=wp.vec3, device=model.device)
    out = model.state()
    solver.eval_springs(s.node_u, s.node_v, s.spring_energy, s.spring_rate, 1e-5, 1, out.spring_force,
                        out.spring_energy, out.spring_rate, f)
    sp = model.host["springs"]
    G = spring_matrix(sp, model.node_count)
    u32, v32 = u.astype(np.float32).ravel(), v.astype(np.float32).ravel()
    F = sp["stiffness"] * (G @ u32) + sp["damping"] * (G @ v32)
    np.testing.assert_allclose(out.spring_force.numpy(), F, rtol=0, atol=FLOAT32_FORCE_TOL * np.abs(F).max())
    expect = -(G.T @ F).reshape(-1, 3)
    np.testing.assert_allclose(f.numpy(), expect, rtol=0, atol=FLOAT32_FORCE_TOL * np.abs(expect).max())
    # the static operator (springs alone: the element part is the assembled matrix's too)
    K = assemble_stiffness(model, "stiffness")
    f_static = wp.zeros(model.node_count, dtype=wp.vec3, device=model.device)
    solver.static_forces(s.node_u, s.node_u, solver._zero_prony, solver._scratch_prony, f_static)
    Ku = K @ u32
    np.testing.assert_allclose(f_static.numpy().ravel(), -Ku, rtol=0, atol=FLOAT32_OPERATOR_TOL * np.abs(Ku).max())


def test_lone_spring_oscillates_at_its_frequency(device):
    """One multi-point spring on (nearly) free nodes: d = g·u oscillates at ω² = k Σ|g|²/m (the
    mode u ∝ M⁻¹g). Released from d0, central differences at Δt = 0.2·(2/ω) oscillate at the
    discrete frequency Ω = (2/Δt) asin(ωΔt/2) (a period 0.67 % short of 2π/ω); measured to
    0.1 % (zero crossings by linear interpolation, 16 samples per period, near-linear there).
    Energy: kinetic + spring stays within the scheme's O((ωΔt)²) oscillation of the initial
    energy."""
    b = ModelBuilder()
    b.add_material(Material(name="m", density=1000.0, youngs_modulus=1e-3, poisson=0.3))
    b.add_block("a", (0, 0, 0), (0.2, 0.1, 0.1), (2, 1, 1), 0)
    nodes = [b.find_node((0, 0, 0)), b.find_node((0.2, 0.1, 0.1)), b.find_node((0.1, 0, 0.1))]
    g = np.array([[0.0, 0.0, 1.0], [0.5, 0.0, -0.5], [0.0, -1.0, 0.0]])
    k = 4e5
    b.add_spring(nodes, g, stiffness=k)
    model = b.finalize(device)
    m = model.host["node_mass"][nodes]
    omega = math.sqrt(k * np.sum(np.sum(g * g, axis=1) / m))
    solver = ExplicitSolver(model)
    assert solver.stable_dt() == pytest.approx(0.9 * 2 / omega, rel=1e-9)  # the spring is the limit
    dt = 0.2 * 2 / omega
    s0, s1 = model.state(), model.state()
    u0 = np.zeros((model.node_count, 3))
    u0[nodes] = 1e-4 * g / m[:, None]  # the spring's mode
    s0.set_displacement(u0)
    G = spring_matrix(model.host["springs"], model.node_count)
    ds, ts, energies = [], [], []
    for n in range(int(3 * 2 * math.pi / omega / dt)):
        solver.step(s0, s1, Control(), dt)
        s0, s1 = s1, s0
        ds.append(float((G @ s0.displacement().ravel())[0]))
        ts.append((n + 1) * dt)
        e = solver.energies(s0)
        energies.append(e["kinetic"] + e["strain"])
    d = np.array(ds)
    t = np.array(ts)
    i = np.flatnonzero((d[:-1] > 0) & (d[1:] <= 0))  # downward zero crossings
    tc = t[i] + d[i] / (d[i] - d[i + 1]) * dt
    period = float(np.mean(np.diff(tc)))
    expected = 2 * math.pi / (2 / dt * math.asin(omega * dt / 2))
    assert period == pytest.approx(expected, rel=PERIOD_RTOL)
    assert abs(period / (2 * math.pi / omega) - 1) > SHORTENING_MIN
    e0 = 0.5 * k * float((G @ u0.ravel())[0]) ** 2
    assert np.all(np.abs(np.array(energies[1:]) - e0) < (omega * dt) ** 2 * e0)


def test_rectangle_weights_on_a_grid():
    """On a 4 × 3 grid of unit cells: the weights of a rectangle integrate N_i exactly, so
    Σ w = 1 and Σ w x_i = the rectangle's centroid; a rectangle equal to one cell gives its four
    nodes 1/4 each; a rectangle off the surface is reported by its covered fraction."""
    xs, ys = np.arange(5.0), np.arange(4.0)
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    nodes = np.stack([X.ravel(), Y.ravel(), np.zeros(X.size)], axis=1)
    idx = np.arange(X.size).reshape(X.shape)
    faces = np.array([[idx[i, j], idx[i + 1, j], idx[i + 1, j + 1], idx[i, j + 1]]
                      for i in range(4) for j in range(3)])
    ids, w, cover = rectangle_weights(nodes, faces, (0.3, 2.9), (0.6, 1.7))
    assert cover == pytest.approx(1.0, abs=ROUNDING) and w.sum() == pytest.approx(1.0, abs=ROUNDING)
    np.testing.assert_allclose(w @ nodes[ids, :2], (1.6, 1.15), atol=ROUNDING)
    ids, w, _ = rectangle_weights(nodes, faces, (1.0, 2.0), (2.0, 3.0))
    assert sorted(ids.tolist()) == sorted([idx[1, 2], idx[2, 2], idx[2, 3], idx[1, 3]])
    np.testing.assert_allclose(w, 0.25, atol=ROUNDING)
    _, _, cover = rectangle_weights(nodes, faces, (3.5, 4.5), (0.0, 1.0))
    assert cover == pytest.approx(0.5, abs=ROUNDING)


def test_rectangle_weights_on_skewed_quads():
    """The same grid with its inner nodes moved (non-rectangular faces, the quadtree): Σ w = 1 and
    the centroid to the quadtree's resolution (cells of 2^−7 of a face decided by midpoint: a
    few 1e-3 of a unit cell), against the exact values of the rectangle."""
    xs, ys = np.arange(5.0), np.arange(4.0)
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    rng = np.random.default_rng(2)
    inner = (X > 0) & (X < 4) & (Y > 0) & (Y < 3)
    X = X + inner * rng.uniform(-0.2, 0.2, X.shape)
    Y = Y + inner * rng.uniform(-0.2, 0.2, Y.shape)
    nodes = np.stack([X.ravel(), Y.ravel(), np.zeros(X.size)], axis=1)
    idx = np.arange(X.size).reshape(X.shape)
    faces = np.array([[idx[i, j], idx[i + 1, j], idx[i + 1, j + 1], idx[i, j + 1]]
                      for i in range(4) for j in range(3)])
    ids, w, cover = rectangle_weights(nodes, faces, (0.3, 2.9), (0.6, 1.7))
    assert cover == pytest.approx(1.0, abs=QUADTREE_TOL)
    np.testing.assert_allclose(w @ nodes[ids, :2] / w.sum(), (1.6, 1.15), atol=QUADTREE_TOL)


def test_coupling_rows_recover_rigid_motion():
    """For any weights and a non-collinear set, the six rows return a rigid motion's translation
    of the weighted centroid and its rotation exactly (to rounding)."""
    rng = np.random.default_rng(4)
    x = rng.normal(size=(9, 3))
    w = rng.uniform(0.1, 1.0, 9)
    rows = coupling_rows(x, w)
    t, theta = rng.normal(size=3), 1e-3 * rng.normal(size=3)
    c = (w[:, None] * x).sum(axis=0) / w.sum()
    u = t + np.cross(theta, x - c)
    np.testing.assert_allclose(np.einsum("anj,nj->a", rows, u), np.concatenate([t, theta]), atol=ROUNDING)
    with pytest.raises(ValueError, match="rotations"):
        coupling_rows(np.array([[0.0, 0, 0], [1.0, 0, 0], [2.0, 0, 0]]), np.ones(3))


def test_add_spring_rejects_bad_input():
    b = ModelBuilder()
    b.add_material(Material(name="m", density=1000.0, youngs_modulus=1e7, poisson=0.3))
    b.add_block("a", (0, 0, 0), (0.1, 0.1, 0.1), (1, 1, 1), 0)
    with pytest.raises(ValueError, match="must match"):
        b.add_spring([0, 1], [(0, 0, 1)], stiffness=1.0)
    with pytest.raises(ValueError, match="appears twice"):
        b.add_spring([0, 0], [(0, 0, 1), (0, 0, 1)], stiffness=1.0)
    with pytest.raises(ValueError, match=">= 0"):
        b.add_spring([0, 1], [(0, 0, 1), (0, 0, -1)], stiffness=-1.0)
    with pytest.raises(ValueError, match="not all zero"):
        b.add_spring([0, 1], [(0, 0, 0), (0, 0, 0)], stiffness=1.0)


@pytest.mark.parametrize("short", [2, 5, 8, SHORT_SPRING_ENTRIES_MAX])
def test_short_springs_one_thread_each_are_the_tiled_forces(device, short):
    """``SolverConfig.short_spring_entries``: the springs and touched nodes of at most that many
    entries go to the one-thread kernels, the rest to the tiled ones (every one exactly once), and
    the forces, rates and energies are the all-tiled plan's. On the CPU a block has one lane that
    sums in entry order, as the thread does: the same bits. On CUDA the block's tree sum rounds
    differently: FLOAT32_FORCE_TOL (float32 sums of ~20 products)."""
    model = _block(device, long_spring=True)
    counts = np.diff(model.host["springs"]["start"])
    per_node = np.diff(model.spring_touched_start.numpy())
    short_solver = ExplicitSolver(model, SolverConfig(short_spring_entries=short))
    plan = short_solver.spring_plan
    for tiled, thread, n in [(plan.tiled_springs, plan.short_springs, counts),
                             (plan.tiled_touched, plan.short_touched, per_node)]:
        t, h = tiled.numpy(), thread.numpy()
        np.testing.assert_array_equal(np.sort(np.concatenate([t, h])), np.arange(len(n)))
        assert np.all(n[h] <= short) and np.all(n[t] > short)
    assert len(plan.short_springs.numpy()) == (0 if short < 5 else 3 if short < 20 else 4)  # 5, 5, 5, 20 entries
    rng = np.random.default_rng(3)
    s = model.state()
    s.node_u.assign((rng.normal(size=(model.node_count, 3)) * 1e-4).astype(np.float32))
    s.node_v.assign((rng.normal(size=(model.node_count, 3)) * 1e-2).astype(np.float32))
    s.spring_rate.assign(rng.normal(size=model.spring_count).astype(np.float32))
    results = []
    for solver in (ExplicitSolver(model, SolverConfig(short_spring_entries=0)), short_solver):
        out = model.state()
        f = wp.zeros(model.node_count, dtype=wp.vec3, device=model.device)
        solver.eval_springs(s.node_u, s.node_v, s.spring_energy, s.spring_rate, 1e-5, 1, out.spring_force,
                            out.spring_energy, out.spring_rate, f)
        results.append([out.spring_force.numpy(), out.spring_rate.numpy(), out.spring_energy.numpy(), f.numpy()])
    for ref, got in zip(*results):
        if wp.get_device(device).is_cuda:
            np.testing.assert_allclose(got, ref, rtol=0, atol=FLOAT32_FORCE_TOL * np.abs(ref).max())
        else:
            np.testing.assert_array_equal(got, ref)


def test_cpu_threads_is_checked():
    with pytest.raises(ValueError, match=r"cpu_threads = 0 is not an integer in \[1, 256\]"):
        SolverConfig(cpu_threads=0)
    with pytest.raises(ValueError, match="cpu_threads"):
        SolverConfig(cpu_threads=2.0)


def test_short_spring_entries_is_checked():
    with pytest.raises(ValueError, match=r"short_spring_entries = 33 is not an integer in \[0, 32\]"):
        SolverConfig(short_spring_entries=33)
    with pytest.raises(ValueError, match="short_spring_entries"):
        SolverConfig(short_spring_entries=-1)
