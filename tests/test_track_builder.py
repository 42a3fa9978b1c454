"""The CRTS I track-model builder: geometry, parts, ties, fasteners, supports and probes.

Host checks on the ``coarse`` preset (and the ``paper`` preset's element count); one short explicit
run on the coarse model. Closed forms are stated next to each check.
"""

import math
import warnings

import numpy as np
import pytest

from warptrack.mesh import face_area_vectors, hex_geometry, hex_shape_functions
from warptrack.track.geometry import TrackGeometry
from warptrack.track.materials import TABLE7, ca_mortar_material, track_materials
from warptrack.track.mesh import (PRESETS, MeshCheck, MeshPreset, build_track_mesh, polygon_area_deficit,
                                  probe_zone, quad_areas, track_x_lines, track_y_lines)
from warptrack.track.model import PART_NAMES, TrackOptions, build_track_builder, build_track_model, track_hex_count
from warptrack.track.probes import (ca_mortar_profile, natural_coordinates, nodal_fit_weights, paper_probe,
                                    point_stress_weights, probe_point)

#: Volumes are sums of exact hexahedron volumes of flat-faced elements: only rounding remains.
ROUNDING_RTOL = 1e-9
#: Coordinates computed by sums of lines and mirroring agree to rounding [m].
COORD_TOL = 1e-9
#: Relative rounding of a float64 sum of ~100 terms (a coupling row applied to a field).
ROW_ROUNDING = 1e-14
#: Relative rounding of a point value from least-squares patch fits (float64 pseudo-inverses of
#: small centroid matrices whose coordinates are ~50 m against cell offsets of ~0.1 m) [-].
FIT_ROUNDING = 1e-12
#: Quadtree resolution of a footprint on mapped (non-rectangular) faces: its last cells are
#: 2^−7 of a face (~0.3 m) and decided by their midpoint, so the load's centroid is within ~1 mm.
FOOTPRINT_QUADRATURE_TOL = 1e-3
#: Paper's element count 100,440 (C3D8R, section 2.3); the issue asks for ±15 %.
PAPER_ELEMENTS = 100440
PAPER_COUNT_RTOL = 0.15

#: Table 3 (20 °C) Prony series, so that these tests do not depend on the CA mortar fit.
TABLE3_20C = dict(youngs_modulus=23.156e6, g=(6.395e-2, 3.912e-2, 5.758e-2, 8.264e-2, 1.078e-1, 1.314e-1, 1.223e-1),
                  tau=(1e-2, 1e-1, 1e0, 1e1, 1e2, 1e3, 1e4))


def _materials():
    return track_materials(ca_mortar=ca_mortar_material(**TABLE3_20C))


def _build(half=True, preset="coarse", **opts):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # the coarse mesh is too coarse by design
        return build_track_builder(materials=_materials(), preset=preset,
                                   options=TrackOptions(half_model=half, **opts))


@pytest.fixture(scope="module")
def half():
    return _build(half=True)


@pytest.fixture(scope="module")
def full():
    return _build(half=False)


def _part_volume(mesh, name):
    return float(hex_geometry(mesh.nodes, mesh.hexes[mesh.hex_set(name)]).volume.sum())


# -- geometry ---------------------------------------------------------------------------------
def test_geometry_defaults():
    g = TrackGeometry()
    # 21 slabs of 4.962 m with 20 gaps of 0.07 m
    assert math.isclose(g.length, 21 * 4.962 + 20 * 0.07, rel_tol=1e-12)
    # 8 fasteners at 0.629 m centred on the slab: edge distance (4.962 - 7 * 0.629) / 2 = 0.2795 m
    assert math.isclose(g.fastener_edge, 0.2795, rel_tol=1e-12)
    fx = g.fastener_x.ravel()
    np.testing.assert_allclose(np.diff(fx), 0.629, atol=COORD_TOL)  # uniform pitch across joints too
    assert math.isclose(g.rail_y, 1.505 / 2)


@pytest.mark.parametrize("field,value", [("slab_gap", -0.07), ("boss_radius", 0.35), ("slab_count", 2),
                                         ("fastener_height", 0.0), ("subgrade_width", 2.0)])
def test_geometry_validation_names_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        TrackGeometry(**{field: value})


def test_options_and_preset_validation():
    with pytest.raises(ValueError, match="fastener_vertical_stiffness"):
        TrackOptions(fastener_vertical_stiffness=0.0)
    with pytest.raises(ValueError, match="lateral_boundary"):
        TrackOptions(lateral_boundary="sponge")
    with pytest.raises(ValueError, match="slab_cells_z"):
        MeshPreset(slab_cells_z=0)
    with pytest.raises(ValueError, match="preset"):
        build_track_mesh(TrackGeometry(), "huge")
    with pytest.raises(ValueError, match=r"subgrade_grading = 0.9 is outside \[1, 3\]"):
        MeshPreset(subgrade_grading=0.9)


def test_graded_subgrade_lines():
    """``subgrade_grading`` > 1: the lateral cells beyond the base start at the base strip's cell
    (``base_dy`` / ``lateral_division``) at the base edge and grow by the ratio until they reach
    ``subgrade_dy``, then stay at most that; the lines still end at the subgrade's edge. Ratio 1
    keeps the uniform cells (the presets)."""
    import dataclasses

    from warptrack.track.mesh import track_y_lines

    g = TrackGeometry()
    paper = PRESETS["paper"]
    uniform, _ = track_y_lines(g, paper, 0.0)
    graded, _ = track_y_lines(g, dataclasses.replace(paper, subgrade_grading=1.3), 0.0)
    edge = g.base_width / 2
    assert graded[-1] == pytest.approx(g.subgrade_width / 2) and uniform[-1] == pytest.approx(g.subgrade_width / 2)
    np.testing.assert_array_equal(graded[graded <= edge + 1e-12], uniform[uniform <= edge + 1e-12])
    cells = np.diff(graded[graded >= edge - 1e-12])
    assert cells[0] == pytest.approx(paper.base_dy / paper.lateral_division)
    growth = cells[1:-1] / cells[:-2]
    assert np.all(growth <= 1.3 + 1e-9) and np.all(cells <= paper.subgrade_dy + 1e-9)
    assert len(cells) > len(np.diff(uniform[uniform >= edge - 1e-12]))


def test_materials_table7():
    m = _materials()
    for name, (rho, E, nu) in TABLE7.items():
        mat = getattr(m, name)
        assert (mat.density, mat.youngs_modulus, mat.poisson) == (rho, E, nu)
    assert m.ca_mortar.prony_g == TABLE3_20C["g"] and m.ca_mortar.poisson == 0.45
    with pytest.raises(ValueError, match="youngs_modulus, g and tau"):
        ca_mortar_material(youngs_modulus=1e7)


# -- plan mesh --------------------------------------------------------------------------------
@pytest.mark.parametrize("preset", sorted(PRESETS))
@pytest.mark.parametrize("half_model", [True, False])
def test_plan_quads_convex(preset, half_model):
    """Every plan quad is strictly convex and counter-clockwise, so every extruded hexahedron has a
    positive Jacobian (covers all layers without computing the 3-D geometry)."""
    tm = build_track_mesh(TrackGeometry(), preset, half=half_model)
    p = tm.plan_nodes[tm.plan_quads]
    e = np.roll(p, -1, axis=1) - p
    cross = e[:, :, 0] * np.roll(e, -1, axis=1)[:, :, 1] - e[:, :, 1] * np.roll(e, -1, axis=1)[:, :, 0]
    assert np.all(cross > 0)
    # the plan covers the modelled rectangle exactly once
    width = TrackGeometry().subgrade_width * (0.5 if half_model else 1.0)
    assert math.isclose(quad_areas(tm.plan_nodes, tm.plan_quads).sum(), width * TrackGeometry().length,
                        rel_tol=ROUNDING_RTOL)


# -- parts ------------------------------------------------------------------------------------
@pytest.mark.parametrize("which", ["half", "full"])
def test_layer_volumes(which, request):
    """Volumes of each layer against closed forms.

    slab, CA mortar: (n L W − 2(n−1) A_notch) t, A_notch = R² acos(d/R) − d sqrt(R² − d²), d = g/2,
    plus the notch polygons' known shortfall (TrackMesh.notch_deficit); base: W_b t_b L; subgrade
    layers: W_s t L; lug bosses: (n−1) A_polygon h with A_polygon = π r² (1 − deficit); rail:
    A L per rail. Half model: half of each (one rail)."""
    b, info = request.getfixturevalue(which)
    g, mesh, tm = info.geometry, b.mesh, info.track_mesh
    f = 0.5 if which == "half" else 1.0
    L = g.length
    plan_slab = f * g.slab_plan_area + tm.notch_deficit
    expected = {
        "slab": plan_slab * g.slab_thickness,
        "ca_mortar": plan_slab * g.ca_thickness,
        "base": f * g.base_width * g.base_thickness * L,
        "subgrade_surface": f * g.subgrade_width * g.surface_thickness * L,
        "subgrade_bottom": f * g.subgrade_width * g.bottom_thickness * L,
        "subgrade_body": f * g.subgrade_width * g.body_thickness * L,
        "lug_boss": f * (g.slab_count - 1) * math.pi * g.boss_radius**2 * (1 - tm.boss_area_deficit) * g.boss_height,
        "rail": len(info.rails) * g.rail_area * L,
    }
    for name, v in expected.items():
        assert math.isclose(_part_volume(mesh, name), v, rel_tol=ROUNDING_RTOL), name
    # the notch polygons' shortfall is small against the slab: below 1e-3 of its volume
    assert tm.notch_deficit / plan_slab < 1e-3


@pytest.mark.parametrize("preset,stated", [("coarse", 0.034), ("paper", 0.021), ("fine", 0.010)])
def test_lug_boss_area(preset, stated):
    """Plan area of one lug boss against π r²: an inscribed polygon with equal steps Δθ falls
    short by 1 − sin Δθ/Δθ (the stated tolerance per preset, mesh.py's docstring)."""
    g = TrackGeometry()
    tm = build_track_mesh(g, preset, half=False)
    boss = tm.plan_tags == 4
    area = quad_areas(tm.plan_nodes, tm.plan_quads[boss]).sum() / (g.slab_count - 1)
    exact = math.pi * g.boss_radius**2
    dtheta = np.diff(tm.boss_angles)
    np.testing.assert_allclose(dtheta, dtheta[0], rtol=1e-12)
    deficit = 1 - math.sin(dtheta[0]) / dtheta[0]
    assert math.isclose(area, exact * (1 - deficit), rel_tol=ROUNDING_RTOL)
    assert math.isclose(deficit, polygon_area_deficit(tm.boss_angles), rel_tol=1e-9)
    assert abs(area - exact) / exact <= stated


def test_layers_tied(half):
    """No two distinct nodes coincide, and touching layers share their interface nodes."""
    b, info = half
    mesh, g = b.mesh, info.geometry
    key = np.round(mesh.nodes / 1e-6).astype(np.int64)
    assert len(np.unique(key, axis=0)) == mesh.node_count
    s = {n: set(mesh.node_set(n).tolist()) for n in PART_NAMES}
    z = mesh.nodes[:, 2]

    def at(zv):
        return set(np.flatnonzero(np.abs(z - zv) < COORD_TOL).tolist())

    assert s["slab"] & s["ca_mortar"] == s["slab"] & at(g.z_ca_top) != set()
    assert s["ca_mortar"] & s["base"] == s["ca_mortar"] & at(g.z_base_top) != set()
    # the base's bottom nodes: shared with the subgrade, or tied to its top faces (next test)
    shared = s["base"] & s["subgrade_surface"]
    assert shared and shared | set(info.tie_nodes.tolist()) == s["base"] & at(0.0)
    assert not shared & set(info.tie_nodes.tolist())
    assert s["subgrade_surface"] & s["subgrade_bottom"] != set()
    assert s["subgrade_bottom"] & s["subgrade_body"] != set()
    assert s["lug_boss"] & s["base"] == s["lug_boss"] & at(g.z_base_top) != set()
    # the boss stands free in its notch (the resin ring is a gap); the rail touches nothing
    assert not s["lug_boss"] & (s["slab"] | s["ca_mortar"])
    others = set().union(*(s[n] for n in PART_NAMES if n != "rail"))
    assert not s["rail"] & others


@pytest.mark.parametrize("which", ["half", "full"])
def test_base_tied_to_subgrade(which, request):
    """The presets give the subgrade its own grid (``subgrade_lateral_step``), and every base bottom
    node that is not a subgrade node is tied to a subgrade top face by three penalty springs.

    Identities of the bilinear tie (Σ N_i = 1 and Σ N_i x_i = x on a face): each spring's face
    weights sum to 1 and place the tied node on its face, so a rigid translation and any linear
    displacement field leave every tie unstretched (to rounding), and a node moved alone by δ
    along an axis stretches that axis's spring by δ. The stiffness is ``tie_penalty`` E A / h
    of the base cell above (A a quarter of each base bottom face at the node, found here from the
    mesh's elements; the quarters add up to the base's plan area). Axes fixed at the node (the
    ends, the symmetry plane) have no spring. Tolerances: ``ROUNDING_RTOL`` (float64 sums of a
    few hundred terms)."""
    from warptrack.springs import spring_arrays, spring_matrix

    b, info = request.getfixturevalue(which)
    mesh, g = b.mesh, info.geometry
    T = len(info.tie_nodes)
    assert T > 0 and info.tie_springs.shape == (T, 3)
    springs = spring_arrays(b._springs)
    G = spring_matrix(springs, mesh.node_count)
    ids = info.tie_springs[info.tie_springs >= 0]
    x = mesh.nodes
    for axis in range(3):
        col = info.tie_springs[:, axis]
        rows = col[col >= 0]
        # unit coefficient at the tied node on this axis, face weights summing to 1
        for r in rows[:: max(1, len(rows) // 50)]:
            a, e = springs["start"][r], springs["start"][r + 1]
            c = springs["coeff"][a:e, axis]
            assert c[0] == 1.0 and np.isclose(c[1:].sum(), -1.0, rtol=0, atol=ROUNDING_RTOL)
            assert np.all(springs["coeff"][a:e, [k for k in range(3) if k != axis]] == 0)
    # a linear field (a rigid translation plus a general linear map) stretches no tie
    rng = np.random.default_rng(1)
    u = (x @ rng.normal(size=(3, 3)) * 1e-3 + rng.normal(size=3) * 1e-3).ravel()
    d = G[ids] @ u
    assert np.abs(d).max() <= ROUNDING_RTOL * np.abs(u).max()
    # the node alone moved along z: its z spring stretches by δ
    t = T // 2
    one = np.zeros(3 * mesh.node_count)
    one[3 * info.tie_nodes[t] + 2] = 1e-4
    assert (G[info.tie_springs[t, 2]] @ one) == pytest.approx(1e-4, rel=ROUNDING_RTOL)
    # the fixed axes: x at the two ends, y on the symmetry plane (half model)
    p = x[info.tie_nodes]
    at_end = (np.abs(p[:, 0]) < COORD_TOL) | (np.abs(p[:, 0] - g.length) < COORD_TOL)
    assert np.all((info.tie_springs[:, 0] < 0) == at_end)
    on_plane = (np.abs(p[:, 1]) < COORD_TOL) & info.options.half_model
    assert np.all((info.tie_springs[:, 1] < 0) == on_plane) and np.all(info.tie_springs[:, 2] >= 0)
    # the stiffness: tie_penalty E A / h, A a quarter of each base bottom face at the node
    hexes = mesh.hexes[mesh.hex_set("base")]
    bottom = hexes[np.all(np.abs(x[hexes[:, :4], 2]) < COORD_TOL, axis=1), :4]
    face = np.abs(quad_areas(x[:, :2], bottom))
    trib = np.zeros(mesh.node_count)
    np.add.at(trib, bottom.ravel(), np.repeat(face / 4, 4))
    width = g.base_width * (0.5 if info.options.half_model else 1.0)
    assert trib.sum() == pytest.approx(width * g.length, rel=ROUNDING_RTOL)
    E = _materials().base.youngs_modulus
    h = g.base_thickness / info.preset.base_cells_z
    np.testing.assert_allclose(springs["stiffness"][info.tie_springs[:, 2]],
                               info.options.tie_penalty * E * trib[info.tie_nodes] / h, rtol=ROUNDING_RTOL)


def test_soft_ring_ties_boss_and_slab():
    b, info = _build(half=True, ring="soft")
    s = {n: set(b.mesh.node_set(n).tolist()) for n in ("lug_boss", "resin_ring", "slab")}
    assert s["resin_ring"] & s["lug_boss"] and s["resin_ring"] & s["slab"]


# -- fasteners, supports, boundaries ------------------------------------------------------------
def test_point_fasteners():
    """``fastener_model="point"``: 8 pairs per slab × 21 slabs = 168 fasteners per rail, each on
    the rail foot right above a slab-top node, with stiffnesses summing to the fastener's."""
    b, info = _build(half=True, fastener_model="point")
    g, mesh = info.geometry, b.mesh
    assert info.fastener_count == 168
    assert b.connector_count == info.fastener_count * 3 * 3  # 3 node pairs × 3 axes
    assert b.spring_count == np.count_nonzero(info.tie_springs >= 0) and info.fastener_springs.shape == (168, 0)
    np.testing.assert_allclose(np.sort(info.fastener_x), g.fastener_x.ravel(), atol=COORD_TOL)
    rn, sn = mesh.nodes[info.fastener_rail_nodes], mesh.nodes[info.fastener_slab_nodes]
    np.testing.assert_allclose(rn[..., :2], sn[..., :2], atol=COORD_TOL)
    np.testing.assert_allclose(rn[..., 2], g.z_rail_bottom, atol=COORD_TOL)
    np.testing.assert_allclose(sn[..., 2], g.z_slab_top, atol=COORD_TOL)
    assert np.isin(info.fastener_rail_nodes, mesh.node_set("rail")).all()
    assert np.isin(info.fastener_slab_nodes, mesh.node_set("slab")).all()
    k = np.array([c[3] for c in b._connectors])  # host list of (a, b, axis, k, c)
    c = np.array([c[4] for c in b._connectors])
    kz = k[info.fastener_connectors[:, :, 2]].sum(axis=1)
    cz = c[info.fastener_connectors[:, :, 2]].sum(axis=1)
    np.testing.assert_allclose(kz, 5.0e7, rtol=1e-12)
    np.testing.assert_allclose(cz, 7.5e4, rtol=1e-12)


@pytest.mark.parametrize("which,rails", [("half", 1), ("full", 2)])
def test_distributed_fasteners(which, rails, request):
    """The default fastener: 168 per rail, each six multi-point springs between a rail-pad
    footprint on the foot bottom (0.169 m × foot width) and a base-plate footprint on the slab top
    (0.204 × 0.486 m), both centred at the fastener (x_f, y_rail).

    Identities of consistent loads of a uniform pressure (Σ N_i = 1, Σ N_i x_i = x on every face,
    exact integration on these rectangular faces): Σ w = 1 and Σ w x_i = (x_f, y_rail), to
    rounding where the footprint covers only rectangular faces (the slab's 4th and 5th
    fasteners, far from the notches), to the quadtree's resolution elsewhere
    (``FOOTPRINT_QUADRATURE_TOL``: base plates near a slab end cover the notch's mapped faces).
    Rigid translations and a rigid rotation about the vertical line through the fastener leave every spring unstretched; a vertical relative displacement δ stretches only
    the vertical spring, by δ, and its stiffness and damping are the fastener's."""
    b, info = request.getfixturevalue(which)
    g, mesh = info.geometry, b.mesh
    assert info.fastener_count == 168 * rails
    assert b.connector_count == 0 and b.spring_count == info.fastener_count * 6 + np.count_nonzero(info.tie_springs >= 0)
    assert info.fastener_springs.shape == (info.fastener_count, 6)
    springs = b._springs  # host list of (nodes, coeffs, k, c)
    for f in list(range(0, info.fastener_count, 37)) + [7, 8, 3]:  # slab ends and middle
        x_f, y_f = info.fastener_x[f], info.rails[info.fastener_rail[f]].y
        for (ids, w), part, z in (
                (info.fastener_rail_footprint[f], "rail", g.z_rail_bottom),
                (info.fastener_slab_footprint[f], "slab", g.z_slab_top)):
            p = mesh.nodes[ids]
            assert np.isin(ids, mesh.node_set(part)).all()
            np.testing.assert_allclose(p[:, 2], z, atol=COORD_TOL)
            assert math.isclose(w.sum(), 1.0, rel_tol=ROUNDING_RTOL) and np.all(w > 0)
            mid_slab = info.fastener_position[f] in (3, 4)  # far from the notches' mapped faces
            np.testing.assert_allclose(w @ p[:, :2], (x_f, y_f),
                                       atol=COORD_TOL if mid_slab else FOOTPRINT_QUADRATURE_TOL)
        ids6 = info.fastener_springs[f]
        nodes, coeff = springs[ids6[0]][0], np.stack([springs[s][1] for s in ids6])  # (6, n, 3)
        assert all(np.array_equal(springs[s][0], nodes) for s in ids6)
        x = mesh.nodes[nodes]
        # each row is a sum of ~100 float64 terms: rounding ~1e-14 of the sum of their magnitudes
        atol = ROW_ROUNDING * np.abs(coeff).sum(axis=(1, 2)) * (1.0 + np.abs(x).max())
        for t in np.eye(3):
            assert np.all(np.abs(np.einsum("anj,j->a", coeff, t)) <= atol)
        yaw = np.cross([0.0, 0.0, 1.0], x - [x_f, y_f, 0.0])  # rotation about the vertical line
        off = 0.0 if info.fastener_position[f] in (3, 4) else FOOTPRINT_QUADRATURE_TOL
        assert np.all(np.abs(np.einsum("anj,nj->a", coeff, yaw)) <= atol + off)  # off: centroid [m] × 1 rad
        lift = np.zeros_like(x)
        lift[np.isin(nodes, mesh.node_set("slab")), 2] = 1.0  # slab up by δ = 1 relative to the rail
        assert np.all(np.abs(np.einsum("anj,nj->a", coeff, lift) - [0, 0, 1, 0, 0, 0]) <= atol)
        assert springs[ids6[2]][2] == 5.0e7 and springs[ids6[2]][3] == 7.5e4
        assert springs[ids6[3]][2] == pytest.approx(5.0e7 * g.rail_foot_width ** 2 / 12, rel=1e-12)


def test_rail_contact_line(half):
    b, info = half
    g = info.geometry
    (rl,) = info.rails
    p = b.mesh.nodes[rl.nodes]
    assert np.all(np.diff(rl.x) > 0) and rl.x[0] == 0.0 and math.isclose(rl.x[-1], g.length)
    np.testing.assert_allclose(p[:, 1], g.rail_y, atol=COORD_TOL)
    np.testing.assert_allclose(p[:, 2], g.z_rail_top, atol=COORD_TOL)
    assert np.isin(np.round(g.fastener_x.ravel(), 9), np.round(rl.x, 9)).all()


def test_supports_and_boundaries(half, full):
    b, info = half
    model = b.finalize("cpu")
    free = model.host["node_free"]
    mesh, g = b.mesh, info.geometry
    y0 = np.flatnonzero(np.abs(mesh.nodes[:, 1]) < COORD_TOL)
    assert set(info.symmetry_nodes.tolist()) == set(y0.tolist()) and np.all(free[y0, 1] == 0)
    assert np.all(free[info.end_nodes, 0] == 0) and np.all(free[info.rail_end_nodes, 0] == 0)
    ends = np.abs(mesh.nodes[:, 0] - g.length) < COORD_TOL
    assert np.isin(np.flatnonzero(ends), np.concatenate([info.end_nodes, info.rail_end_nodes,
                                                         mesh.node_set("slab"), mesh.node_set("ca_mortar")])).all()
    assert len(info.rail_end_nodes) == 2 * 20  # 20 nodes per rail section (foot 10, web 4, head 6)
    # bottom and one lateral side absorbing: their areas are W/2 × L and depth × L
    area = model.host["face_area"]  # float64 host copy
    normal = face_area_vectors(mesh.nodes, model.host["face_nodes"]) / area[:, None]
    assert math.isclose(area[np.abs(normal[:, 2]) > 0.5].sum(), 0.5 * g.subgrade_width * g.length, rel_tol=ROUNDING_RTOL)
    assert math.isclose(area[np.abs(normal[:, 1]) > 0.5].sum(), -g.z_bottom * g.length, rel_tol=ROUNDING_RTOL)
    # full model: no symmetry plane, two rails, two absorbing sides
    bf, infof = full
    assert infof.symmetry_nodes.size == 0 and len(infof.rails) == 2
    assert infof.absorbing_face_count > info.absorbing_face_count


# -- probes -----------------------------------------------------------------------------------
def test_paper_probe(half):
    """The 4th fastener of the 11th slab: x = x0(11) + 0.2795 + 3 × 0.629 on the rail centre."""
    b, info = half
    g, mesh = info.geometry, b.mesh
    pp = paper_probe(mesh, info)
    x = 10 * (4.962 + 0.07) + 0.2795 + 3 * 0.629
    assert math.isclose(pp.x, x, abs_tol=COORD_TOL) and pp.y == g.rail_y
    expect = {"rail_top_node": g.z_rail_top, "rail_foot_node": g.z_rail_bottom, "slab_top_node": g.z_slab_top,
              "ca_top_node": g.z_ca_top, "ca_bottom_node": g.z_base_top, "base_top_node": g.z_base_top}
    for k, z in expect.items():
        np.testing.assert_allclose(mesh.nodes[getattr(pp, k)], (x, g.rail_y, z), atol=COORD_TOL, err_msg=k)
    assert pp.ca_element in pp.ca_elements and np.isin(pp.ca_elements, mesh.hex_set("ca_mortar")).all()
    assert len(pp.ca_elements) == 4  # the node line under the fastener is interior to the CA layer
    assert pp.ca_top_node in mesh.hexes[pp.ca_element] and pp.ca_bottom_node in mesh.hexes[pp.ca_element]
    assert pp.slab_top_node in info.fastener_slab_footprint[pp.fastener_index][0]
    assert pp.rail_foot_node in info.fastener_rail_footprint[pp.fastener_index][0]
    assert pp.vertical_springs.tolist() == [info.fastener_springs[pp.fastener_index, 2]]
    assert (info.fastener_slab[pp.fastener_index], info.fastener_position[pp.fastener_index]) == (10, 3)


def test_ca_mortar_profile(half):
    b, info = half
    g, mesh = info.geometry, b.mesh
    prof = ca_mortar_profile(mesh, info)
    xc = 10 * g.slab_pitch + g.slab_length / 2
    # coarse: two cells per fastener interval on the probe slab (its probe zone), so a node line
    # at the slab centre; then fasteners 5-8 and the end
    assert prof.labels == ["centre", "fastener 5", "fastener 6", "fastener 7", "fastener 8", "end"]
    np.testing.assert_allclose(prof.distance_from_centre, [0.0, 0.3145, 0.9435, 1.5725, 2.2015, 2.481],
                               atol=COORD_TOL)
    np.testing.assert_allclose(mesh.nodes[prof.top_nodes][:, 0] - xc, prof.distance_from_centre, atol=COORD_TOL)
    np.testing.assert_allclose(mesh.nodes[prof.bottom_nodes][:, 2], g.z_base_top, atol=COORD_TOL)
    assert np.isin(prof.elements, mesh.hex_set("ca_mortar")).all()
    # the element at the slab end lies inside the slab (not in the gap)
    cx = mesh.nodes[mesh.hexes[prof.elements[-1]]][:, 0]
    assert cx.max() <= g.slab_x1[10] + COORD_TOL
    # each position's point value is a weighted mean of CA mortar elements (weights sum to 1)
    for pe, pw in zip(prof.point_elements, prof.point_weights):
        assert np.isin(pe, mesh.hex_set("ca_mortar")).all()
        assert math.isclose(pw.sum(), 1.0, rel_tol=ROW_ROUNDING * len(pw)) and (pw > 0).all()


def test_point_stress_weights(half):
    """The recovered point value (linear patch fits at the nodes, trilinear interpolation) at the
    paper's probe point, the CA mortar's mid-depth under the 4th fastener.

    Closed forms: the weights sum to 1, so a constant field is exact. A field linear in x and z is
    reproduced exactly there: along x the nodal fits are exact, and through the layer's thickness
    (one cell on coarse) the fits at the top and the bottom node are constant along z and take
    the cells' mid-depth value, which is the point's. Rounding only (float64).
    """
    b, info = half
    mesh = b.mesh
    pp = paper_probe(mesh, info)
    ca = mesh.hex_set("ca_mortar")
    assert np.isin(pp.ca_point_elements, ca).all() and (pp.ca_point_weights > 0).all()
    assert math.isclose(pp.ca_point_weights.sum(), 1.0, rel_tol=ROW_ROUNDING * len(pp.ca_point_weights))
    np.testing.assert_allclose(pp.ca_point, (pp.x, pp.y, 0.5 * (info.geometry.z_ca_top + info.geometry.z_base_top)))
    c = mesh.nodes[mesh.hexes[pp.ca_point_elements]].mean(axis=1)
    field = 3.0 + 2.0 * c[:, 0] - 5.0 * c[:, 2]
    exact = 3.0 + 2.0 * pp.ca_point[0] - 5.0 * pp.ca_point[2]
    assert math.isclose(pp.ca_point_weights @ field, exact, rel_tol=FIT_ROUNDING)
    # the element value is not the point value: its centroid lies half a cell from the fastener
    assert abs(mesh.nodes[mesh.hexes[pp.ca_element]].mean(axis=0)[0] - pp.x) > 0.1
    with pytest.raises(ValueError, match="lies in no ca_mortar element"):
        point_stress_weights(mesh, (pp.x, pp.y, 5.0), "ca_mortar")
    # the 7th fastener ends the probe zone: half-length cells on one side, full on the other;
    # the patch fit still reproduces the linear field there (a volume-weighted mean would lean
    # to the long cell: its centroids' mean lies (0.629 − 0.3145) / 2 m off the node, so
    # 3 + 2 x − 5 z would be off by 0.3145)
    prof = ca_mortar_profile(mesh, info)
    k = prof.labels.index("fastener 7")
    pe, pw = prof.point_elements[k], prof.point_weights[k]
    c = mesh.nodes[mesh.hexes[pe]].mean(axis=1)
    point = (prof.x[k], prof.y, pp.ca_point[2])
    assert math.isclose(pw @ (3.0 + 2.0 * c[:, 0] - 5.0 * c[:, 2]), 3.0 + 2.0 * point[0] - 5.0 * point[2], rel_tol=FIT_ROUNDING)


def test_nodal_fit_weights():
    """The linear patch fit at a node: between cells of 1 and 3 units the centroids sit 0.5 and
    1.5 from the node, so a linear field's node value needs weights 3/4 and 1/4 (a
    volume-weighted mean would give 1/4 and 3/4); a direction the centroids do not spread along
    is left out (no extrapolation). Rounding only."""
    w = nodal_fit_weights(np.array([[-0.5, 0.0, 0.0], [1.5, 0.0, 0.0]]), (0.0, 0.0, 0.0))
    np.testing.assert_allclose(w, [0.75, 0.25], rtol=FIT_ROUNDING)
    c = np.array([[-0.5, -1, 0.2], [1.5, -1, 0.2], [-0.5, 2, 0.2], [1.5, 2, 0.2]], dtype=float)
    w = nodal_fit_weights(c, (0.0, 0.0, 0.0))  # one layer in z: constant along z
    field = 1.0 + 4.0 * c[:, 0] - 2.0 * c[:, 1]
    assert math.isclose(w @ field, 1.0, abs_tol=FIT_ROUNDING) and math.isclose(w.sum(), 1.0, rel_tol=FIT_ROUNDING)


def test_natural_coordinates_of_a_small_cell_far_from_the_origin():
    """Newton's inverse of the trilinear map on the fine preset's CA mortar cell at the probe
    (78.6 × 18.8 × 12.5 mm at x = 52.5 m, the probe point on its corner), and on the same cell
    with one corner pulled out (not affine, so Newton iterates). The float64 rounding of x
    (52.5 m · 1.1e-16) over a 79 mm cell resolves ξ to only ~1e-13: a convergence bound under
    that is never met (1e-13 was, and the fine preset failed to build). The point must come back to
    within a few ulp of 52.5 m (float64 rounding of the map)."""
    lo = np.array([52.407875, 0.73375, 0.3125])
    size = np.array([0.078625, 0.01875, 0.0125])
    unit = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0],
                     [0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]], dtype=float)
    box = lo + unit * size
    skewed = box.copy()
    skewed[6] += 0.2 * size
    atol = 8 * np.spacing(52.5)
    for corners, xi_true in ((box, np.ones(3)), (box, np.array([0.3, -0.45, 0.6])),
                             (skewed, np.array([0.3, -0.45, 0.6]))):
        point = hex_shape_functions(*xi_true)[0] @ corners
        xi = natural_coordinates(corners, point)
        np.testing.assert_allclose(hex_shape_functions(*xi)[0] @ corners, point, rtol=0, atol=atol)
        np.testing.assert_allclose(xi, xi_true, rtol=0, atol=2 * atol / size.min())


def test_probe_zone_lines():
    """The probe zone: cells ``probe_refinement`` times shorter from the 2nd to the 7th fastener of
    the middle slab, the preset's cells elsewhere (fastener spacing / cells, rounding only)."""
    g = TrackGeometry()
    p = PRESETS["coarse"]
    zone = probe_zone(g, p)
    assert zone == (g.fastener_x[10][1], g.fastener_x[10][-2])
    xs = track_x_lines(g, p)
    dx = np.diff(xs)
    mid = 0.5 * (xs[1:] + xs[:-1])
    inside = (mid > zone[0]) & (mid < zone[1])
    np.testing.assert_allclose(dx[inside], g.fastener_spacing / 2, rtol=ROUNDING_RTOL)
    between_fasteners = ~inside & np.isclose(dx, g.fastener_spacing, rtol=ROUNDING_RTOL)
    assert inside.sum() == 2 * 5 and between_fasteners.sum() == 20 * 7 + 2  # 5 bays refined; the rest one cell
    assert probe_zone(g, MeshPreset(probe_slabs=0)) is None
    assert probe_zone(g, MeshPreset(probe_slabs=3, probe_refinement=1)) is None
    with pytest.raises(ValueError, match=r"probe_slabs = 2 is outside \{0, 1, 3, 5"):
        MeshPreset(probe_slabs=2)
    with pytest.raises(ValueError, match=r"probe_slabs = 23 is outside \[0, 21\]"):
        probe_zone(g, MeshPreset(probe_slabs=23, probe_refinement=2))
    with pytest.raises(ValueError, match=r"probe_refinement = 0 is outside \[1, 64\]"):
        MeshPreset(probe_refinement=0)


def test_probe_point(half):
    b, info = half
    mesh, g = b.mesh, info.geometry
    p = (50.1, 0.9, 0.5 * (g.z_base_top + g.z_ca_top))
    pr = probe_point(mesh, p, "ca_mortar")
    X = mesh.nodes[mesh.hexes[pr.element]]
    assert np.all(X.min(axis=0) <= p) and np.all(p <= X.max(axis=0))
    assert pr.element in mesh.hex_set("ca_mortar") and pr.node in mesh.node_set("ca_mortar")
    d = np.linalg.norm(mesh.nodes[mesh.node_set("ca_mortar")] - p, axis=1).min()
    assert math.isclose(pr.node_distance, d)
    assert probe_point(mesh, (50.1, 0.9, 5.0), "ca_mortar").element == -1  # above the model


# -- mesh size and presets ----------------------------------------------------------------------
def test_paper_preset_count():
    n = track_hex_count(preset="paper", options=TrackOptions(half_model=False))
    assert abs(n - PAPER_ELEMENTS) / PAPER_ELEMENTS <= PAPER_COUNT_RTOL
    assert track_hex_count(preset="coarse") < track_hex_count(preset="paper") < track_hex_count(preset="fine")


def test_size_check_warns_when_too_coarse():
    coarse_rail = MeshPreset(rail_cells_per_fastener=1, track_cells_per_fastener=1, subgrade_dy=2.5,
                             slab_dy=0.6, bottom_cells_z=1, body_cells_z=1)
    geom = TrackGeometry(slab_count=3)
    with pytest.warns(UserWarning, match="rail: element length"):
        build_track_builder(geom, _materials(), coarse_rail)
    # with a low enough frequency and long enough wavelength the same mesh passes silently
    relaxed = TrackOptions(mesh_check=MeshCheck(frequency_max=5.0, rail_wavelength=6.0))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        _, info = build_track_builder(geom, _materials(), coarse_rail, relaxed)
    assert info.mesh_findings == []


# -- a short explicit run ---------------------------------------------------------------------
def test_short_explicit_run(device):
    """Two central-difference steps under gravity on a 3-slab coarse model stay finite and move
    the rail down (from rest every free node first accelerates with g)."""
    from warptrack.model import Control
    from warptrack.solver import ExplicitSolver

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        model, info = build_track_model(TrackGeometry(slab_count=3), _materials(), "coarse", device)
    solver = ExplicitSolver(model)
    dt = solver.stable_dt()
    assert 0 < dt < 1e-4
    s0, s1 = model.state(), model.state()
    ctl = Control(gravity=(0.0, 0.0, -9.81))
    for _ in range(2):
        solver.step(s0, s1, ctl, dt)
        s0, s1 = s1, s0
    u = s0.node_u.numpy()
    assert np.all(np.isfinite(u))
    assert u[info.rails[0].nodes, 2].mean() < 0


def test_default_ca_mortar_from_viscoelastic():
    """Without explicit Prony terms the CA mortar comes from warptrack.viscoelastic at 20 °C."""
    visco = pytest.importorskip("warptrack.viscoelastic")
    series = visco.ca_mortar_prony(20.0)
    m = track_materials(20.0).ca_mortar
    assert m.youngs_modulus == series.youngs_modulus and m.prony_tau == tuple(series.tau)


def test_slab_footprint_cells_are_graded():
    """The lateral cells from the joint patch's edge to the slab edge (the CA mortar's footprint
    away from the lug bosses) change by at most ``LATERAL_GRADING`` from one to the next, on
    every preset and width (README "Mesh convergence": a cell several times wider than its
    neighbour made the CA mortar's pressure overshoot there), and the graded cells fill their
    intervals exactly. Rounding only."""
    from warptrack.track.mesh import LATERAL_GRADING, _grown_cells

    g = TrackGeometry()
    for name in ("coarse", "paper", "fine"):
        p = PRESETS[name]
        assert p.lateral_grading == LATERAL_GRADING
        ys, a_y = track_y_lines(g, p, g.rail_foot_width / 2)
        zone = ys[(ys >= a_y - COORD_TOL) & (ys <= g.slab_width / 2 + COORD_TOL)]
        d = np.diff(zone)
        ratio = np.maximum(d[1:] / d[:-1], d[:-1] / d[1:])
        assert ratio.max() <= LATERAL_GRADING * (1 + 1e-9), (name, ratio.max())
    cells = _grown_cells(0.3725, 0.075, 2.0, 0.5)
    assert math.isclose(sum(cells), 0.3725, rel_tol=1e-12) and len(cells) == 2
    assert cells[0] / 0.075 <= 2.0 * (1 + 1e-9) and math.isclose(cells[1] / cells[0], cells[0] / 0.075, rel_tol=1e-6)
    with pytest.raises(ValueError, match="lateral_grading"):
        MeshPreset(lateral_grading=0.5)


def test_presets_are_a_nested_family():
    """coarse -> paper -> fine is a mesh-convergence family (issue 6): each preset is the one
    before with every count doubled and every size halved (``refine_preset`` by 2 in every
    group), and each preset's grid lines hold the previous one's: the track bed's x and y lines,
    the subgrade's own x and y lines, and every layer's z levels, so that every cell of the
    coarser mesh is split into cells of the finer one. The rail's cross-section boxes are the
    one thing not refined (its x lines and web levels are)."""
    import dataclasses

    from warptrack.track.mesh import refine_preset

    def contains(fine, coarse):
        fine = np.asarray(fine)
        return all(np.min(np.abs(fine - c)) < COORD_TOL for c in np.asarray(coarse))

    groups = dict(rail=2, track_z=2, track_y=2, x=2, subgrade=2)
    for a, b in (("coarse", "paper"), ("paper", "fine")):
        assert dataclasses.replace(refine_preset(a, **groups), name=b) == PRESETS[b]
        for half in (True, False):
            ma, mb = build_track_mesh(TrackGeometry(), a, half=half), build_track_mesh(TrackGeometry(), b, half=half)
            for attr in ("x_lines", "y_lines", "subgrade_x_lines", "subgrade_y_lines"):
                la, lb = getattr(ma, attr), getattr(mb, attr)
                assert contains(lb, la) and len(lb) > len(la), (a, b, attr)
            for part, za in ma.z_levels.items():
                assert contains(mb.z_levels[part], za), (a, b, part)
