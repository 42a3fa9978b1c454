"""The penalty tie of a non-matching interface (``ModelBuilder.add_tie``, ``springs.bilinear_weights``).

Reference: a two-layer column in uniaxial compression (ν = 0, rollers on three sides, the bottom
held vertically), whose exact solution is a uniform stress σ_zz = −p in both layers and a top
displacement −p (h1/E1 + h2/E2). The stiff upper layer (concrete, the track's base) is meshed
finer than the soft lower one (soil, the subgrade), so the upper layer's bottom nodes between
the lower grid's lines are held on the lower layer's top faces by the tie.

When every lower grid line is also an upper one (the track's case: the subgrade's lines are
every second base line), each upper bottom face lies on one lower face, the tie transfers a
uniform traction as the consistent nodal loads of the lower face, and the only error left is the
penalty's compliance: first order in 1/α. Bounds on the top's mean displacement (the load's
work over p): it is no smaller than the exact one, because a rigid tie (α = ∞) reproduces the
uniform solution exactly (the bilinear face reproduces the linear field) and a finite penalty
only adds compliance; and it exceeds the exact one by at most p h / (α E1) (h the upper cell's
height), because the uniform stress with each tied node's face share F = p A carried by its
spring of α E1 A / h is a statically admissible force field, whose complementary energy bounds
the compliance from above and adds Σ F²/k = Σ p² A h / (α E1) ≤ p² A_total h / (α E1). When
the grids do not nest, the transfer itself is off and the error does not go away with α
(``test_non_nested_tie_keeps_an_error``).
"""

import numpy as np
import pytest
from scipy.spatial import cKDTree

from warptrack import static as S
from warptrack.builder import ModelBuilder
from warptrack.materials import Material
from warptrack.springs import bilinear_weights

E1, E2 = 3.0e10, 1.0e8  # [Pa] concrete over soil
H1, H2 = 0.2, 0.6  # [m]
P = 1.0e5  # [Pa]
#: float64 direct solve of a ~1e3-DOF system with stiffness ratios ~1e4 (E1/E2 and the
#: penalty): its relative rounding stays far below 1e-9.
SOLVE_RTOL = 1e-9


def _column(upper: int, lower: int, alpha: float, device="cpu"):
    """The top's mean displacement relative to the exact one minus 1, the number of tied nodes
    and the upper cell's height [m], for an upper layer of ``upper`` × ``upper`` cells tied onto
    a lower one of ``lower`` × ``lower`` on the unit square."""
    b = ModelBuilder()
    m1 = b.add_material(Material(name="concrete", density=2500.0, youngs_modulus=E1, poisson=0.0))
    m2 = b.add_material(Material(name="soil", density=1900.0, youngs_modulus=E2, poisson=0.0))
    b.add_block("soil", (0, 0, 0), (1, 1, H2), (lower, lower, 2), m2)
    b.add_block("slab", (0, 0, H2), (1, 1, H1), (upper, upper, 2), m1)
    mesh = b.mesh
    x = mesh.nodes
    soil = np.zeros(mesh.node_count, dtype=bool)
    soil[mesh.node_set("soil")] = True
    slab = mesh.node_set("slab")
    tied = slab[(np.abs(x[slab, 2] - H2) < 1e-9) & ~soil[slab]]
    grid = np.linspace(0.0, 1.0, lower + 1)
    ci, cj, w = bilinear_weights(grid, grid, x[tied, :2])
    tree = cKDTree(x)

    def share(p):  # a node's plan tributary area on a uniform grid of ``upper`` cells
        edge = (np.isclose(p, 0.0) | np.isclose(p, 1.0)).astype(float)
        return np.prod(1.0 - 0.5 * edge) / upper**2

    h = H1 / 2
    for t, n in enumerate(tied):
        face = [tree.query([grid[a], grid[c], H2])[1] for a, c in zip(ci[t], cj[t])]
        b.add_tie(n, face, w[t], alpha * E1 * share(x[n, :2]) / h)
    b.fix(np.flatnonzero(np.abs(x[:, 2]) < 1e-9), dofs=(2,))
    b.fix(np.flatnonzero(np.abs(x[:, 0]) < 1e-9), dofs=(0,))
    b.fix(np.flatnonzero(np.abs(x[:, 1]) < 1e-9), dofs=(1,))
    model = b.finalize(device)
    rhs = np.zeros(3 * mesh.node_count)
    top = np.flatnonzero(np.abs(x[:, 2] - (H1 + H2)) < 1e-9)
    area = np.array([share(x[n, :2]) for n in top])  # the consistent loads' weights, Σ = 1
    rhs[3 * top + 2] = -P * area
    u = S.solve_direct(S.assemble_stiffness(model), rhs, model.host["node_free"].ravel() > 0).reshape(-1, 3)
    exact = -P * (H1 / E1 + H2 / E2)
    return (area @ u[top, 2]) / exact - 1.0, len(tied), h  # the load's work over p


@pytest.mark.parametrize("upper,lower", [(4, 2), (6, 3)])
def test_nested_tie_converges_with_the_penalty(upper, lower):
    """Nested grids: the top's mean displacement lies between the exact one and the exact one
    plus p h / (α E1) (module docstring), and the excess falls tenfold when α grows tenfold:
    first order in 1/α, the ratio within 2 % of 10 (the response's next term is O(1/α²): ~1 %
    at α = 10)."""
    exact = P * (H1 / E1 + H2 / E2)
    errors = []
    for alpha in (10.0, 100.0, 1000.0):
        err, n_tied, h = _column(upper, lower, alpha)
        assert n_tied > 0
        bound = P * h / (alpha * E1) / exact
        assert -SOLVE_RTOL <= err <= bound + SOLVE_RTOL, (alpha, err, bound)
        errors.append(err)
    for a, b in zip(errors[:-1], errors[1:]):
        assert a / b == pytest.approx(10.0, rel=0.02)


def test_non_nested_tie_keeps_an_error():
    """Grids that do not nest (4 upper cells over 3 lower ones: only the square's edges are common
    lines) transfer the load inconsistently: the error stays above the penalty bound as α grows.
    This is why the track's subgrade lines are a subset of the base's (mesh.subgrade_lines)."""
    exact = P * (H1 / E1 + H2 / E2)
    err, _, h = _column(4, 3, 1000.0)
    assert err > 10 * P * h / (1000.0 * E1) / exact


def test_bilinear_weights():
    """Partition of unity and linear precision (Σ N_i = 1, Σ N_i x_i = x) at points inside, on
    lines and on corners of a non-uniform grid; a point outside is refused by name."""
    xs, ys = np.array([0.0, 0.3, 1.0, 1.7]), np.array([-1.0, 0.0, 0.4])
    rng = np.random.default_rng(0)
    pts = np.column_stack([rng.uniform(0, 1.7, 50), rng.uniform(-1, 0.4, 50)])
    pts = np.vstack([pts, [[0.3, 0.0], [1.7, 0.4], [0.0, -1.0], [1.0, 0.2]]])
    ci, cj, w = bilinear_weights(xs, ys, pts)
    cx, cy = xs[ci], ys[cj]
    # the corners are those of one grid cell, counter-clockwise from the lower left
    assert np.all((ci[:, 1] == ci[:, 0] + 1) & (ci[:, 2] == ci[:, 1]) & (ci[:, 3] == ci[:, 0]))
    assert np.all((cj[:, 1] == cj[:, 0]) & (cj[:, 2] == cj[:, 0] + 1) & (cj[:, 3] == cj[:, 2]))
    np.testing.assert_allclose(w.sum(axis=1), 1.0, rtol=0, atol=1e-14)
    np.testing.assert_allclose((w * cx).sum(axis=1), pts[:, 0], rtol=0, atol=1e-14)
    np.testing.assert_allclose((w * cy).sum(axis=1), pts[:, 1], rtol=0, atol=1e-14)
    assert np.all(w >= 0)
    with pytest.raises(ValueError, match="outside the grid"):
        bilinear_weights(xs, ys, [[1.8, 0.0]])


def test_add_tie_checks_its_weights():
    """Weights that do not sum to 1 or are negative are refused; a weight of zero drops its node."""
    b = ModelBuilder()
    m = b.add_material(Material(name="a", density=1000.0, youngs_modulus=1e7, poisson=0.3))
    b.add_block("a", (0, 0, 0), (1, 1, 1), (1, 1, 1), m)
    with pytest.raises(ValueError, match="summing to 1"):
        b.add_tie(0, [1, 2, 3, 4], [0.5, 0.5, 0.5, 0.0], 1e6)
    with pytest.raises(ValueError, match="summing to 1"):
        b.add_tie(0, [1, 2, 3, 4], [1.5, -0.5, 0.0, 0.0], 1e6)
    ids = b.add_tie(0, [1, 2, 3, 4], [0.5, 0.5, 0.0, 0.0], 1e6, axes=(2,))
    nodes, coeff, k, c = b._springs[ids[0]]
    assert list(nodes) == [0, 1, 2] and k == 1e6 and c == 0.0
    np.testing.assert_array_equal(coeff[:, 2], [1.0, -0.5, -0.5])
