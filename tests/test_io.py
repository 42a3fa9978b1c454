"""Exporters: device snapshots, USD stage, VTK series, ABAQUS/CalculiX deck, run-directory files.

The model is a small two-material block (concrete base under a viscoelastic CA-mortar layer) with a
node-to-node and a grounded connector, a multi-point spring, an absorbing viscous-spring bottom and a
symmetry plane, set in motion by an initial velocity field and a load, so that displacements and
stresses are non-zero and differ from node to node.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from warptrack import cli
from warptrack.builder import ModelBuilder
from warptrack.materials import Material
from warptrack.mesh import HEX_FACES
from warptrack.model import Control
from warptrack.solver import ExplicitSolver
from warptrack.io import abaqus, results, usd, vtk
from warptrack.io.snapshots import RigidBodyTracks, SnapshotRecorder, Snapshots, load_snapshots, von_mises

FLOAT32_EPS = float(np.finfo(np.float32).eps)
"""[-] Unit round-off ×2 of float32 (2^-23): USD points, primvars and VTK Float32 arrays are stored in
single precision, so a stored value v carries an error of at most FLOAT32_EPS/2 · |v|."""

STEP_COUNT = 12
EVERY = 3


def _builder() -> ModelBuilder:
    b = ModelBuilder()
    concrete = b.add_material(Material(name="concrete", density=2500.0, youngs_modulus=30e9, poisson=0.2))
    mortar = b.add_material(Material(name="CA mortar", density=1950.0, youngs_modulus=300e6, poisson=0.35,
                                     prony_g=(0.3, 0.2), prony_tau=(0.01, 1.0), relax="deviatoric"))
    b.add_material(Material(name="soil", density=1900.0, youngs_modulus=80e6, poisson=0.3,
                            prony_g=(0.1,), prony_tau=(0.05,), relax="all"))
    b.add_block("base", (0.0, 0.0, 0.0), (1.0, 0.5, 0.2), (4, 2, 2), concrete)
    b.add_block("ca layer", (0.0, 0.0, 0.2), (1.0, 0.5, 0.1), (4, 2, 1), mortar)
    b.add_block("subgrade", (0.0, 0.0, -0.2), (1.0, 0.5, 0.2), (2, 1, 1), 2)
    b.add_symmetry_plane(1, 0.0)
    b.add_absorbing_plane(2, -0.2, spring_normal=1e6, spring_tangential=5e5)
    top = b.find_node((0.5, 0.25, 0.3))
    b.add_connector(top, b.find_node((0.5, 0.25, 0.2)), stiffness=1e7, damping=1e3)
    b.add_connector(b.find_node((1.0, 0.5, 0.3)), -1, stiffness=2e6, axis=2)
    b.add_connector(b.find_node((0.0, 0.5, 0.3)), -1, damping=5e2, axis=0)
    # a multi-point spring: mean z of two top nodes minus a base node's, with a tilt term
    b.add_spring([b.find_node((0.25, 0.0, 0.3)), b.find_node((0.75, 0.0, 0.3)), b.find_node((0.5, 0.0, 0.2))],
                 [(0.0, 0.0, 0.5), (0.1, 0.0, 0.5), (0.0, 0.0, -1.0)], stiffness=3e6, damping=40.0)
    b.fix(b.add_node_set("corner", nodes=[b.find_node((1.0, 0.5, -0.2))]), (0, 2))
    b.add_load(b.add_node_set("top", where=lambda x, y, z: z > 0.29), (0.0, 0.0, -2e4))
    return b


def _model(device):
    return _builder().finalize(device)


def _run(model, record_stress=True, every=EVERY, capacity=None):
    """STEP_COUNT explicit steps from an initial velocity field; returns the recorder's snapshots
    and the directly copied (time, node_u, hex_stress) of the recorded steps."""
    solver = ExplicitSolver(model)
    s0 = model.state(record_stress=record_stress)
    s1 = model.state(record_stress=record_stress)
    x = model.mesh.nodes
    v = np.stack([0.01 * x[:, 2], 0.0 * x[:, 0], -0.05 * np.sin(math.pi * x[:, 0]) * (x[:, 2] + 0.2)], axis=1)
    s0.node_v.assign(v.astype(np.float32))
    rec = SnapshotRecorder(model, every=every, capacity=capacity or STEP_COUNT // every + 1,
                           record_stress=None)
    dt = solver.stable_dt()
    direct = []
    control = Control()
    for n in range(STEP_COUNT + 1):
        if n:
            solver.step(s0, s1, control, dt)
            s0, s1 = s1, s0
        if rec.maybe_record(s0, n):
            # .numpy() of a CPU array is a view of state memory that later steps overwrite: copy
            direct.append((s0.time.numpy()[0].copy(), s0.node_u.numpy().copy(),
                           s0.hex_stress.numpy().copy() if record_stress else None))
    return rec, direct


@pytest.fixture(scope="module")
def cpu_run():
    model = _model("cpu")
    rec, direct = _run(model)
    return model, rec.to_numpy(), direct


# -- snapshots ------------------------------------------------------------------------------------

def test_snapshots_match_direct_copies(device):
    model = _model(device)
    rec, direct = _run(model)
    snaps = rec.to_numpy()
    assert snaps.count == STEP_COUNT // EVERY + 1 == len(direct)
    # the recorder copies bits: exact equality, no tolerance
    np.testing.assert_array_equal(snaps.time, [d[0] for d in direct])
    np.testing.assert_array_equal(snaps.node_u, np.stack([d[1] for d in direct]))
    np.testing.assert_array_equal(snaps.hex_stress, np.stack([d[2] for d in direct]))
    assert np.all(np.diff(snaps.time) > 0)
    assert np.abs(snaps.node_u[-1]).max() > 0 and np.abs(snaps.hex_stress[-1]).max() > 0
    assert rec.dropped_count == 0


def test_recorder_without_stress_and_overflow(device):
    model = _model(device)
    rec, direct = _run(model, record_stress=False, every=1, capacity=5)
    snaps = rec.to_numpy()
    assert snaps.hex_stress is None and rec.hex_stress is None
    assert snaps.count == 5 and rec.recorded_count() == STEP_COUNT + 1 and rec.dropped_count == STEP_COUNT + 1 - 5
    np.testing.assert_array_equal(snaps.node_u, np.stack([d[1] for d in direct[:5]]))
    with pytest.raises(ValueError, match="record_stress"):
        SnapshotRecorder(model, capacity=2, record_stress=True).record(model.state())


def test_snapshots_npz_roundtrip(cpu_run, tmp_path):
    model, snaps, _ = cpu_run
    K = snaps.count
    bodies = RigidBodyTracks(["car body", "wheelset 1"], origin=np.random.default_rng(1).normal(size=(K, 2, 3)),
                             displacement=np.random.default_rng(2).normal(size=(K, 2, 3)) * 1e-3,
                             pitch=np.random.default_rng(3).normal(size=(K, 2)) * 1e-3)
    with_bodies = Snapshots(snaps.time, snaps.node_u, snaps.hex_stress, bodies)
    back = load_snapshots(with_bodies.save(tmp_path / "s.npz"))
    for name in ("time", "node_u", "hex_stress"):
        np.testing.assert_array_equal(getattr(back, name), getattr(snaps, name))  # lossless npz
        assert getattr(back, name).dtype == getattr(snaps, name).dtype
    assert back.bodies.names == bodies.names
    np.testing.assert_array_equal(back.bodies.origin, bodies.origin)
    np.testing.assert_array_equal(back.bodies.pitch, bodies.pitch)
    sub = snaps.every(2)
    np.testing.assert_array_equal(sub.time, snaps.time[::2])


def test_snapshots_after_joins_at_the_first_time_and_refuses_another_mesh(cpu_run):
    """:meth:`Snapshots.after` (a resume's join): the earlier part's snapshots before the later
    part's first time, then the later part's; the earlier part's at or past that time are dropped
    (they were recomputed); snapshots of another mesh are refused."""
    _, snaps, _ = cpu_run
    K = snaps.count
    assert K >= 4
    first, second = snaps.subset(slice(0, K - 1)), snaps.subset(slice(K // 2, K))  # overlap
    joined = second.after(first)
    np.testing.assert_array_equal(joined.time, snaps.time)
    np.testing.assert_array_equal(joined.node_u, snaps.node_u)
    np.testing.assert_array_equal(joined.hex_stress, snaps.hex_stress)
    other = Snapshots(snaps.time, snaps.node_u[:, :-1], snaps.hex_stress)
    with pytest.raises(ValueError, match="nodes"):
        second.after(other)
    model = cpu_run[0]
    snaps.check_mesh(model)
    with pytest.raises(ValueError, match="snapshots of another run"):
        other.check_mesh(model)


def test_run_snapshot_parts_join_and_a_finished_file_supersedes_them(cpu_run, tmp_path):
    """The snapshots of a run directory (:func:`load_run_snapshots`): part files written at
    checkpoints join in number order; the finished snapshots.npz holds them, and parts it holds
    that a kill left behind (between its write and their deletion) are not joined again; a part
    written after it (a resumed run killed outright) is. Exact equality: the files copy bits."""
    from warptrack.io.snapshots import load_run_snapshots, save_run_snapshots, save_snapshot_part, snapshot_parts

    _, snaps, _ = cpu_run
    K = snaps.count
    assert K >= 4 and load_run_snapshots(tmp_path) is None
    save_snapshot_part(tmp_path, snaps.subset(slice(0, 2)))
    save_snapshot_part(tmp_path, snaps.subset(slice(2, K - 1)))
    assert [n for n, _ in snapshot_parts(tmp_path)] == [1, 2]
    np.testing.assert_array_equal(load_run_snapshots(tmp_path).node_u, snaps.node_u[:K - 1])
    stale = {n: f.read_bytes() for n, f in snapshot_parts(tmp_path)}
    save_run_snapshots(tmp_path, snaps)
    assert snapshot_parts(tmp_path) == []
    for n, data in stale.items():  # as if killed before the parts were deleted
        (tmp_path / f"snapshots.part{n:04d}.npz").write_bytes(data)
    np.testing.assert_array_equal(load_run_snapshots(tmp_path).time, snaps.time)
    path = save_snapshot_part(tmp_path, snaps.subset(slice(K - 2, K)))  # a later run's part
    assert path.name == "snapshots.part0003.npz"
    np.testing.assert_array_equal(load_run_snapshots(tmp_path).node_u, snaps.node_u)
    assert not list(tmp_path.glob("*.tmp"))
    (tmp_path / "snapshots.npz").write_bytes(b"not an archive")  # damaged: named, not a zipfile error
    with pytest.raises(ValueError, match="snapshots.npz: not a readable snapshots file"):
        load_run_snapshots(tmp_path)


def test_archives_that_are_not_archives_are_named(tmp_path):
    """A damaged model.npz, snapshots file or checkpoint (truncated, text, a single .npy array) is
    one ValueError naming the file and what it should be, not numpy's or zipfile's error; a missing
    file stays FileNotFoundError."""
    from warptrack.io.results import load_model
    from warptrack.io.snapshots import Snapshots
    from warptrack.runner import load_checkpoint

    text, single = tmp_path / "text.npz", tmp_path / "single.npz"
    text.write_bytes(b"not an archive")
    with open(single, "wb") as f:
        np.save(f, np.zeros(3))
    for load, what in ((load_model, "model file"), (Snapshots.load, "snapshots file"),
                       (load_checkpoint, "checkpoint")):
        with pytest.raises(ValueError, match=f"text.npz: not a readable {what} "):
            load(text)
        with pytest.raises(ValueError, match=rf"single.npz: not a {what} \(a single array"):
            load(single)
    with pytest.raises(ValueError, match="--overwrite"):  # a checkpoint's error says how to go on
        load_checkpoint(text)
    with pytest.raises(FileNotFoundError):
        Snapshots.load(tmp_path / "missing.npz")


def test_von_mises_identities():
    rng = np.random.default_rng(7)
    s = rng.normal(size=(50, 6)) * 1e6
    # sqrt(3/2 s':s') with s' the deviator: an independent form of sqrt(3 J2)
    full = np.zeros((50, 3, 3))
    for i, (a, b) in enumerate([(0, 0), (1, 1), (2, 2), (1, 2), (0, 2), (0, 1)]):
        full[:, a, b] = full[:, b, a] = s[:, i]
    dev = full - np.trace(full, axis1=1, axis2=2)[:, None, None] * np.eye(3) / 3
    ref = np.sqrt(1.5 * np.einsum("nij,nij->n", dev, dev))
    np.testing.assert_allclose(von_mises(s), ref, rtol=1e-12)  # float64 round-off of two sums
    uniaxial = np.zeros(6)
    uniaxial[2] = -3e6
    assert von_mises(uniaxial) == pytest.approx(3e6, rel=1e-15)


# -- USD ------------------------------------------------------------------------------------------

def _reference_nodal_average(hexes, values, node):
    """Mean of ``values`` over the elements of ``hexes`` that contain ``node`` (loop form)."""
    owners = [e for e in range(len(hexes)) if node in hexes[e]]
    return float(np.mean([values[e] for e in owners]))


def test_usd_stage(cpu_run, tmp_path):
    from pxr import Usd, UsdGeom

    model, snaps, _ = cpu_run
    mesh = model.mesh
    scale = 250.0
    K = snaps.count
    bodies = RigidBodyTracks(
        ["car body", "wheelset 1"],
        origin=np.stack([np.stack([20.0 * snaps.time, np.zeros(K), np.full(K, 1.5 + b)], axis=1) for b in range(2)], axis=1),
        displacement=np.stack([np.stack([np.zeros(K), np.zeros(K), -1e-4 * np.arange(K)], axis=1)] * 2, axis=1),
        pitch=np.stack([1e-5 * np.arange(K), -2e-5 * np.arange(K)], axis=1),
    )
    path = usd.write_usd(tmp_path / "run.usd", model, Snapshots(snaps.time, snaps.node_u, snaps.hex_stress, bodies),
                         scale=scale, time_codes_per_second=1000.0, body_half_extents={"car body": (12.0, 1.5, 1.8)})
    stage = Usd.Stage.Open(str(path))
    assert UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.z
    assert UsdGeom.GetStageMetersPerUnit(stage) == 1.0
    assert stage.GetTimeCodesPerSecond() == 1000.0
    meta = stage.GetRootLayer().customLayerData
    assert meta["warptrack:displacementScale"] == scale
    assert meta["warptrack:timeCodesPerSimulatedSecond"] == 1000.0
    assert stage.GetStartTimeCode() == pytest.approx(1000.0 * snaps.time[0])
    assert stage.GetEndTimeCode() == pytest.approx(1000.0 * snaps.time[-1])

    parts = {"base": "base", "ca layer": "ca_layer", "subgrade": "subgrade"}
    for set_name, prim_name in parts.items():
        prim = stage.GetPrimAtPath(f"/warptrack/parts/{prim_name}")
        assert prim.IsValid() and prim.IsA(UsdGeom.Mesh), prim_name
        assert prim.GetCustomDataByKey("warptrack:elementSet") == set_name
        m = UsdGeom.Mesh(prim)
        hex_ids = mesh.hex_sets[set_name]
        vnodes, quads, _ = usd.part_surface(mesh, hex_ids)
        points = m.GetPointsAttr()
        codes = points.GetTimeSamples()
        assert len(codes) == K
        np.testing.assert_allclose(codes, 1000.0 * snaps.time, rtol=1e-15)  # one float64 product
        assert points.GetCustomDataByKey("displacementScale") == scale
        # a closed quad surface of the part: V − E + F = 2 for a box
        assert len(m.GetFaceVertexCountsAttr().Get()) == len(quads)
        assert len(np.unique(np.sort(np.stack([quads, np.roll(quads, -1, axis=1)], -1).reshape(-1, 2), axis=1), axis=0)) \
            == len(vnodes) + len(quads) - 2
        p0 = np.array(points.Get(codes[0]), dtype=np.float64)
        u0 = snaps.node_u[0][vnodes].astype(np.float64)
        tol = FLOAT32_EPS * np.abs(p0).max() + FLOAT32_EPS * scale * np.abs(snaps.node_u).max()
        for k, code in enumerate(codes):
            pk = np.array(points.Get(code), dtype=np.float64)
            du = snaps.node_u[k][vnodes].astype(np.float64) - u0
            # two float32 roundings of x0 + scale·u (FLOAT32_EPS/2 relative each)
            np.testing.assert_allclose(pk - p0, scale * du, rtol=0, atol=tol)
            pv = UsdGeom.PrimvarsAPI(m)
            disp = np.array(pv.GetPrimvar("displacement").Get(code))
            np.testing.assert_array_equal(disp, snaps.node_u[k][vnodes])  # float32 in, float32 out
            szz = np.array(pv.GetPrimvar("stress_zz").Get(code), dtype=np.float64)
            vm = np.array(pv.GetPrimvar("von_mises").Get(code), dtype=np.float64)
            s_e = snaps.hex_stress[k][hex_ids].astype(np.float64)
            # a nodal average is a convex combination of the part's element values
            for field, elem in ((szz, s_e[:, 2]), (vm, von_mises(s_e))):
                spread = FLOAT32_EPS * np.abs(elem).max()
                assert field.min() >= elem.min() - spread and field.max() <= elem.max() + spread
            if k == K - 1:
                assert np.ptp(szz) > 0
                part_hexes = mesh.hexes[hex_ids]
                for j in (0, len(vnodes) // 2, len(vnodes) - 1):
                    ref = _reference_nodal_average(part_hexes, s_e[:, 2], vnodes[j])
                    assert szz[j] == pytest.approx(ref, rel=FLOAT32_EPS, abs=FLOAT32_EPS * np.abs(s_e[:, 2]).max())

    car = UsdGeom.Xform(stage.GetPrimAtPath("/warptrack/vehicle/car_body"))
    assert car.GetPrim().IsValid() and stage.GetPrimAtPath("/warptrack/vehicle/car_body/box").IsValid()
    ops = car.GetOrderedXformOps()
    assert [op.GetOpType() for op in ops] == [UsdGeom.XformOp.TypeTranslate, UsdGeom.XformOp.TypeRotateY]
    assert len(ops[0].GetTimeSamples()) == K
    last = ops[0].GetTimeSamples()[-1]
    expected = bodies.origin[-1, 0] + scale * bodies.displacement[-1, 0]
    np.testing.assert_allclose(np.array(ops[0].Get(last)), expected, rtol=1e-15)  # double precision op
    assert ops[1].Get(last) == pytest.approx(math.degrees(scale * bodies.pitch[-1, 0]), rel=1e-15)


def test_usd_every_and_no_stress(cpu_run, tmp_path):
    from pxr import Usd, UsdGeom

    model, snaps, _ = cpu_run
    no_stress = Snapshots(snaps.time, snaps.node_u)
    path = usd.write_usd(tmp_path / "a.usda", model.mesh, no_stress, every=2, parts=["ca layer"])
    stage = Usd.Stage.Open(str(path))
    m = UsdGeom.Mesh(stage.GetPrimAtPath("/warptrack/parts/ca_layer"))
    assert len(m.GetPointsAttr().GetTimeSamples()) == len(range(0, snaps.count, 2))
    assert not UsdGeom.PrimvarsAPI(m).HasPrimvar("stress_zz")
    assert not stage.GetPrimAtPath("/warptrack/parts/base").IsValid()
    # writing again to a path whose stage is still open in this process replaces its content
    usd.write_usd(path, model.mesh, no_stress, every=1, parts=["base"])
    again = Usd.Stage.Open(str(path))
    assert again.GetPrimAtPath("/warptrack/parts/base").IsValid()
    assert not again.GetPrimAtPath("/warptrack/parts/ca_layer").IsValid()
    assert len(UsdGeom.Mesh(again.GetPrimAtPath("/warptrack/parts/base")).GetPointsAttr().GetTimeSamples()) == snaps.count


# -- VTK ------------------------------------------------------------------------------------------

@pytest.mark.parametrize("encoding", ["binary", "ascii"])
def test_vtk_series(cpu_run, tmp_path, encoding):
    model, snaps, _ = cpu_run
    mesh = model.mesh
    pvd = vtk.write_vtk_series(tmp_path / "vtk", mesh, snaps, encoding=encoding)
    entries = vtk.read_pvd(pvd)
    assert [t for t, _ in entries] == snaps.time.tolist()  # repr of float64: exact
    for k, (_, name) in enumerate(entries):
        f = pvd.parent / name
        piece = ET.parse(f).getroot().find("UnstructuredGrid/Piece")
        assert int(piece.get("NumberOfPoints")) == mesh.node_count
        assert int(piece.get("NumberOfCells")) == mesh.hex_count
        data = vtk.read_vtu(f)
        # binary is bit-exact; ascii uses 17 (float64) and 9 (float32) significant digits, which
        # read back to the same binary value
        np.testing.assert_array_equal(data["Points"], mesh.nodes)
        np.testing.assert_array_equal(data["connectivity"], mesh.hexes.ravel())
        np.testing.assert_array_equal(data["offsets"], 8 * np.arange(1, mesh.hex_count + 1))
        assert np.all(data["types"] == 12)
        np.testing.assert_array_equal(data["PointData/displacement"], snaps.node_u[k])
        s = snaps.hex_stress[k]
        np.testing.assert_array_equal(data["CellData/stress"][:, [0, 1, 2]], s[:, [0, 1, 2]])
        np.testing.assert_array_equal(data["CellData/stress"][:, 3], s[:, 5])  # XY
        np.testing.assert_array_equal(data["CellData/stress"][:, 4], s[:, 3])  # YZ
        np.testing.assert_array_equal(data["CellData/stress"][:, 5], s[:, 4])  # XZ
        np.testing.assert_array_equal(data["CellData/stress_zz"], s[:, 2])
        np.testing.assert_allclose(data["CellData/von_mises"], von_mises(s.astype(np.float64)),
                                   rtol=FLOAT32_EPS)  # stored in float32
        np.testing.assert_array_equal(data["CellData/material"], mesh.hex_material)
        assert data["FieldData/TimeValue"][0] == snaps.time[k]


# -- ABAQUS / CalculiX ----------------------------------------------------------------------------

def _connector_table(rec):
    """(a, b, dof) -> [k, c] with axis −1 split into three DOFs."""
    table = {}
    for (a, b), axis, k, c in zip(rec.connector_nodes.tolist(), rec.connector_axis, rec.connector_stiffness,
                                  rec.connector_damping):
        for d in ((0, 1, 2) if axis < 0 else (int(axis),)):
            entry = table.setdefault((a, b, d), [0.0, 0.0])
            entry[0] += k
            entry[1] += c
    return table


def test_inp_roundtrip(tmp_path):
    model = _model("cpu")
    rec = results.ModelRecord.from_model(model)
    path = abaqus.write_inp(tmp_path / "m.inp", model, step=(1e-4, 0.1))
    deck = abaqus.read_inp(path)
    back = abaqus.model_record_from_deck(deck)
    mesh = model.mesh
    # repr() of float64 reads back to the same value: exact comparisons
    np.testing.assert_array_equal(back.mesh.nodes, mesh.nodes)
    np.testing.assert_array_equal(back.mesh.hexes, mesh.hexes)
    np.testing.assert_array_equal(back.mesh.hex_material, mesh.hex_material)
    assert set(back.mesh.hex_sets) == set(mesh.hex_sets)
    for name, ids in mesh.hex_sets.items():
        np.testing.assert_array_equal(back.mesh.hex_sets[name], np.sort(ids))
    assert set(back.mesh.node_sets) == set(mesh.node_sets)
    for name, ids in mesh.node_sets.items():
        np.testing.assert_array_equal(back.mesh.node_sets[name], np.sort(ids))
    assert back.materials == model.materials  # names, E, ν, ρ, Prony g/τ and relax mode
    # ABAQUS Prony rows (g_i, k_i, τ_i): k_i = 0 for relax="deviatoric", k_i = g_i for relax="all"
    assert deck.materials["CA_MORTAR"].prony == [(0.3, 0.0, 0.01), (0.2, 0.0, 1.0)]
    assert deck.materials["SOIL"].prony == [(0.1, 0.1, 0.05)]
    assert deck.materials["CA_MORTAR"].moduli == "INSTANTANEOUS"
    assert deck.materials["CONCRETE"].prony == []
    assert len(deck.elements["C3D8R"][0]) == mesh.hex_count
    assert {s[0] for s in deck.sections} == {"BASE", "CA_LAYER", "SUBGRADE"}
    np.testing.assert_array_equal(back.node_free, rec.node_free)
    assert any(b[1:] == (2, 2) and str(b[0]).startswith("WT_SYMM_Y") for b in deck.boundaries)
    assert _connector_table(back) == _connector_table(rec)
    # multi-point springs: the *EQUATION rows and the spring node's SPRING1/DASHPOT1, exactly
    assert rec.spring_count == 1 and "*EQUATION" in path.read_text()
    for name in ("spring_start", "spring_node", "spring_coeff", "spring_stiffness", "spring_damping"):
        np.testing.assert_array_equal(getattr(back, name), getattr(rec, name), err_msg=name)
    assert back.mesh.node_count == mesh.node_count  # the spring nodes are not mesh nodes
    # absorbing faces: same faces (as node sets), owners, springs; impedances from the same formula
    key = lambda faces: [tuple(sorted(f)) for f in faces.tolist()]
    assert sorted(key(back.face_nodes)) == sorted(key(rec.face_nodes))
    order_back = np.argsort([str(k) for k in key(back.face_nodes)])
    order_rec = np.argsort([str(k) for k in key(rec.face_nodes)])
    np.testing.assert_array_equal(back.face_owner[order_back], rec.face_owner[order_rec])
    np.testing.assert_array_equal(back.face_spring[order_back], rec.face_spring[order_rec])
    np.testing.assert_allclose(back.face_impedance[order_back], rec.face_impedance[order_rec],
                               rtol=1e-14)  # ρ·sqrt(·) in float64 on both sides, maybe in other order
    # the lumped quiet-boundary dashpots: Σ A/4 ρV per node and DOF
    expected = {}
    area, normal = rec.face_area(), rec.face_normal()
    for f, nodes in enumerate(rec.face_nodes):
        d = int(np.argmax(np.abs(normal[f])))
        for i in nodes:
            for dof in range(3):
                expected[(int(i), dof)] = expected.get((int(i), dof), 0.0) + \
                    0.25 * area[f] * rec.face_impedance[f, 0 if dof == d else 1]
    got = {}
    enodes = deck.element_nodes()
    node_index = {int(n): i for i, n in enumerate(deck.node_ids)}
    for card in deck.springs:
        if card.elset.startswith("WT_ABSORB_") and card.kind == "DASHPOT":
            for e in deck.elsets[card.elset]:
                i = node_index[int(enodes[int(e)][1][0])]
                got[(i, card.dofs[0] - 1)] = got.get((i, card.dofs[0] - 1), 0.0) + card.value
    assert set(got) == set(expected)
    for k in expected:
        assert got[k] == pytest.approx(expected[k], rel=1e-14)  # sums of ≤ 4 terms, same order
    text = path.read_text()
    assert "*VISCOELASTIC, TIME=PRONY" in text and "*SURFACE, TYPE=ELEMENT, NAME=WT_ABSORBING" in text
    assert "CIN3D8" in text and "*DYNAMIC\n0.0001, 0.1" in text
    # every absorbing face is named by element and ABAQUS face label, matching HEX_FACES
    for target, label in deck.surfaces["WT_ABSORBING"]:
        face = back.mesh.hexes[int(target) - 1][HEX_FACES[int(label[1:]) - 1]]
        assert tuple(sorted(face)) in set(key(rec.face_nodes))


def test_inp_calculix_dialect(tmp_path):
    model = _model("cpu")
    text = abaqus.write_inp(tmp_path / "c.inp", model, dialect="calculix").read_text()
    keyword_lines = [line for line in text.splitlines() if line.startswith("*") and not line.startswith("**")]
    assert not any(line.startswith("*VISCOELASTIC") for line in keyword_lines)
    assert not any(line.rstrip().endswith("SYMM") for line in text.splitlines())  # no XSYMM-type BCs
    assert "MODULI" not in text
    back = abaqus.model_record_from_deck(abaqus.read_inp(tmp_path / "c.inp"))
    assert [m.prony_g for m in back.materials] == [(), (), ()]  # CalculiX keeps no Prony series
    np.testing.assert_array_equal(back.node_free, model.host["node_free"])


def test_read_inp_variants(tmp_path):
    deck_text = """*Heading
two elements
*node
1, 0., 0., 0.
2, 1., 0., 0.
3, 1., 1., 0.
4, 0., 1., 0.
5, 0., 0., 1.
6, 1., 0., 1.
7, 1., 1., 1.
8, 0., 1., 1.
9, 0., 0., 2.
10, 1., 0., 2.
11, 1., 1., 2.
12, 0., 1., 2.
*element, type=C3D8, elset=Block
1, 1, 2, 3, 4, 5, 6,
7, 8
2, 5, 6, 7, 8, 9, 10, 11, 12
*Nset, nset=bottom, generate
1, 4, 1
*Elset, elset=upper
2
*Material, name=Steel
*Density
7850.
*Elastic
2.1e11, 0.3
*Solid Section, elset=block, material=steel
*Boundary
bottom, 1, 3
12, 2
"""
    p = tmp_path / "v.inp"
    p.write_text(deck_text)
    deck = abaqus.read_inp(p)
    assert deck.heading == "two elements"
    np.testing.assert_array_equal(deck.elements["C3D8"][1][0], [1, 2, 3, 4, 5, 6, 7, 8])
    np.testing.assert_array_equal(deck.nsets["BOTTOM"], [1, 2, 3, 4])
    rec = abaqus.model_record_from_deck(deck)
    assert rec.mesh.hex_count == 2 and rec.materials[0].youngs_modulus == 2.1e11
    np.testing.assert_array_equal(rec.node_free[:4], 0.0)
    assert rec.node_free[11].tolist() == [1.0, 0.0, 1.0]
    assert set(rec.mesh.hex_sets) == {"BLOCK", "UPPER"}


# -- run directory and CLI --------------------------------------------------------------------------

def test_results_files(cpu_run, tmp_path):
    model, _, _ = cpu_run
    mesh, mats = results.load_mesh(results.save_mesh(tmp_path / "mesh.npz", model.mesh, model.materials))
    np.testing.assert_array_equal(mesh.nodes, model.mesh.nodes)
    np.testing.assert_array_equal(mesh.hexes, model.mesh.hexes)
    assert mats == model.materials
    assert mesh.hex_sets.keys() == model.mesh.hex_sets.keys()
    rec = results.load_model(results.save_model(tmp_path / "run" / results.MODEL_FILE, model))
    ref = results.ModelRecord.from_model(model)
    for name in ("node_free", "connector_nodes", "connector_axis", "connector_stiffness", "connector_damping",
                 "spring_start", "spring_node", "spring_coeff", "spring_stiffness", "spring_damping",
                 "face_nodes", "face_owner", "face_impedance", "face_spring"):
        np.testing.assert_array_equal(getattr(rec, name), getattr(ref, name))
    assert ref.spring_count == 1
    assert np.all(ref.face_owner >= 0)
    # the owners' faces are the absorbing faces
    owner, local = results.find_face_owners(model.mesh, ref.face_nodes)
    for f in range(ref.face_count):
        assert sorted(model.mesh.hexes[owner[f]][HEX_FACES[local[f]]]) == sorted(ref.face_nodes[f])


def test_cli_exports(cpu_run, tmp_path, capsys):
    from pxr import Usd, UsdGeom

    model, snaps, _ = cpu_run
    run = tmp_path / "run"
    results.save_model(run / results.MODEL_FILE, model)
    snaps.save(run / results.SNAPSHOTS_FILE)
    assert cli.main(["export-usd", str(run), "--every", "2", "--scale", "50"]) == 0
    stage = Usd.Stage.Open(str(run / results.USD_FILE))
    m = UsdGeom.Mesh(stage.GetPrimAtPath("/warptrack/parts/base"))
    assert len(m.GetPointsAttr().GetTimeSamples()) == len(range(0, snaps.count, 2))
    assert stage.GetRootLayer().customLayerData["warptrack:displacementScale"] == 50.0
    assert cli.main(["export-vtk", str(run)]) == 0
    assert len(vtk.read_pvd(run / results.VTK_DIR / "snapshots.pvd")) == snaps.count
    out = tmp_path / "deck.inp"
    assert cli.main(["export-inp", str(run), "--out", str(out)]) == 0
    back = abaqus.model_record_from_deck(abaqus.read_inp(out))
    np.testing.assert_array_equal(back.mesh.nodes, model.mesh.nodes)
    assert cli.main(["export-usd", str(tmp_path / "missing")]) == 2
    assert cli.main(["export-vtk", str(run), "--every", "0"]) == 2
    assert "error" in capsys.readouterr().err
    (tmp_path / "not_a_run").mkdir()
    assert cli.main(["export-vtk", str(tmp_path / "not_a_run")]) == 2
    assert "is not a run directory of `warptrack run`" in capsys.readouterr().err


def test_recording_inside_cuda_graph():
    """The recorder's slot counter lives on the device: a captured graph of steps + record writes
    the next slot on every replay, with no host work in between."""
    import warp as wp

    if not wp.is_cuda_available():
        pytest.skip("needs CUDA")
    device = "cuda:0"
    model = _model(device)
    solver = ExplicitSolver(model)
    s0, s1 = model.state(record_stress=True), model.state(record_stress=True)
    x = model.mesh.nodes
    s0.node_v.assign(np.stack([0.01 * x[:, 2], 0 * x[:, 0], -0.05 * (x[:, 2] + 0.2)], axis=1).astype(np.float32))
    control = Control()
    dt = solver.stable_dt()
    replays = 4
    rec = SnapshotRecorder(model, every=2, capacity=replays + 1, record_stress=True)
    rec.record(s0)
    solver.step(s0, s1, control, dt)  # load every module before the capture
    wp.synchronize_device(device)
    s0.assign(model.state(record_stress=True))
    s0.node_v.assign(np.stack([0.01 * x[:, 2], 0 * x[:, 0], -0.05 * (x[:, 2] + 0.2)], axis=1).astype(np.float32))
    with wp.ScopedCapture(device=device) as capture:
        solver.step(s0, s1, control, dt)
        solver.step(s1, s0, control, dt)
        rec.record(s0)
    direct = []
    for _ in range(replays):
        wp.capture_launch(capture.graph)
        direct.append((s0.time.numpy()[0], s0.node_u.numpy(), s0.hex_stress.numpy()))
    snaps = rec.to_numpy()
    assert snaps.count == replays + 1 and rec.launch_count == 2  # host launched twice, device wrote 5
    np.testing.assert_array_equal(snaps.time[1:], [d[0] for d in direct])  # bit copies
    np.testing.assert_array_equal(snaps.node_u[1:], np.stack([d[1] for d in direct]))
    np.testing.assert_array_equal(snaps.hex_stress[1:], np.stack([d[2] for d in direct]))
    # the step kernel takes dt as float32; the float64 clock sums 2k such increments exactly enough
    # for rtol 1e-12 (k ≤ 8 additions of float64 round-off each)
    dt32 = float(np.float32(dt))
    np.testing.assert_allclose(snaps.time[1:], 2 * dt32 * np.arange(1, replays + 1), rtol=1e-12)
