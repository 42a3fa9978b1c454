"""USD stage of a run's snapshots: the outer surface of each part, magnified, over simulated time.

Stage layout (``write_usd``)::

    /warptrack                       Xform, the default prim; customData holds the metadata below
      /parts/<part>                  UsdGeom.Mesh per part (element set): the part's boundary quads
        points                       point3f[], time-sampled: x0 + scale · u [m]
        primvars:displacement        vector3f[], vertex, time-sampled: u [m] (not magnified)
        primvars:stress_zz           float[], vertex, time-sampled: vertical stress σ_zz [Pa]
        primvars:von_mises           float[], vertex, time-sampled: von Mises stress [Pa]
        primvars:displayColor        color3f[], constant: a colour per part
      /vehicle/<body>                UsdGeom.Xform per rigid body: xformOp:translate (double3) =
                                     origin + scale · displacement [m], xformOp:rotateY = degrees of
                                     scale · pitch (right-handed about +y); optional Cube child

Stresses are nodal averages of the element values over the elements *of that part* that share a
node, so a jump between materials stays visible. Stress primvars are written only when the snapshots
hold stress.

Time: a time code is ``t · time_codes_per_second`` with t in simulated seconds; the stage's
timeCodesPerSecond is set to the same number, so with the default 1.0 a time code *is* a simulated
second and real-time playback plays the simulation in real time (use e.g. 1000 to step in ms).

Metadata (root layer customLayerData and the /warptrack prim's customData): ``warptrack:
displacementScale`` (the magnification), ``warptrack:timeCodesPerSimulatedSecond``,
``warptrack:snapshotCount``, ``warptrack:units`` = "SI (m, s, Pa)"; each points attribute's
customData repeats ``displacementScale``. The stage is Z-up with metersPerUnit = 1.

Points are single precision (the schema's point3f): a coordinate of magnitude X [m] is rounded to
about 6e-8 · X, e.g. 6 µm at 100 m from the origin; choose the magnification so that scale · u is
well above that.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..mesh import Mesh
from .snapshots import RigidBodyTracks, Snapshots, nodal_average

_PALETTE = np.array([
    [0.55, 0.57, 0.60], [0.80, 0.72, 0.55], [0.60, 0.70, 0.80], [0.75, 0.55, 0.50],
    [0.55, 0.75, 0.55], [0.70, 0.60, 0.80], [0.85, 0.80, 0.45], [0.50, 0.65, 0.65],
])


def surface_parts(mesh: Mesh, parts=None) -> dict[str, np.ndarray]:
    """Element sets to draw as separate surfaces: ``parts`` (names) or every element set but
    ``"all"`` (or ``"all"`` itself when it is the only one)."""
    if parts is not None:
        return {name: mesh.hex_set(name) for name in parts}
    sets = {k: v for k, v in mesh.hex_sets.items() if k != "all"}
    return sets or {"all": mesh.hex_sets.get("all", np.arange(mesh.hex_count))}


def part_surface(mesh: Mesh, hex_ids) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The boundary quads of a set of hexahedra, indexed into their own vertex list.

    Returns:
        (vertex_nodes [V] mesh node of each vertex, quads [F, 4] vertex indices (outward,
        counter-clockwise), owner [F] owning hexahedron).
    """
    faces, owner = mesh.boundary_faces(np.asarray(hex_ids, dtype=np.int64))
    vertex_nodes, quads = np.unique(faces, return_inverse=True)
    return vertex_nodes, quads.reshape(-1, 4), owner


def _identifier(name: str, taken: set) -> str:
    from pxr import Tf

    ident = Tf.MakeValidIdentifier(str(name)) or "part"
    base, i = ident, 1
    while ident in taken:
        ident = f"{base}_{i}"
        i += 1
    taken.add(ident)
    return ident


def write_usd(
    path,
    mesh,
    snapshots: Snapshots,
    *,
    scale: float = 1.0,
    every: int = 1,
    parts=None,
    time_codes_per_second: float = 1.0,
    bodies: RigidBodyTracks | None = None,
    body_half_extents: dict | None = None,
) -> Path:
    """Write a USD stage (``.usd``/``.usdc`` binary, ``.usda`` text) of the snapshots.

    Args:
        path: output file.
        mesh: the :class:`~warptrack.mesh.Mesh` (or anything with a ``.mesh``, e.g. a Model) the
            snapshots belong to.
        snapshots: displacements [m] (and stresses [Pa]) at the snapshot times [s].
        scale: displacement magnification of the points and body motions [-].
        every: use every n-th snapshot.
        parts: names of the element sets to draw (default: all but ``"all"``).
        time_codes_per_second: time codes per simulated second (see the module docstring).
        bodies: rigid bodies (default: ``snapshots.bodies``), sampled at the snapshot times.
        body_half_extents: body name -> half sizes (3,) [m] of a box drawn with the body.

    Returns:
        the path written.
    """
    from pxr import Gf, Sdf, Usd, UsdGeom, Vt

    mesh = getattr(mesh, "mesh", mesh)
    snapshots.check_mesh(mesh)
    if not (time_codes_per_second > 0):
        raise ValueError(f"time_codes_per_second = {time_codes_per_second} must be > 0")
    snaps = snapshots.every(every)
    if bodies is None:
        bodies = snaps.bodies
    elif bodies.pitch.shape[0] != snapshots.count:
        raise ValueError("bodies must be sampled at the snapshot times")
    else:
        bodies = bodies.subset(slice(None, None, every))
    codes = snaps.time * time_codes_per_second
    scale = float(scale)

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    layer = Sdf.Layer.Find(str(path))  # still open in this process (a stage of an earlier export)
    if layer is not None:
        layer.Clear()
        stage = Usd.Stage.Open(layer)
    else:
        if path.exists():
            path.unlink()
        stage = Usd.Stage.CreateNew(str(path))
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z)
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    stage.SetTimeCodesPerSecond(float(time_codes_per_second))
    if snaps.count:
        stage.SetStartTimeCode(float(codes.min()))
        stage.SetEndTimeCode(float(codes.max()))
    meta = {
        "warptrack:displacementScale": scale,
        "warptrack:timeCodesPerSimulatedSecond": float(time_codes_per_second),
        "warptrack:snapshotCount": int(snaps.count),
        "warptrack:units": "SI (m, s, Pa)",
    }
    layer = stage.GetRootLayer()
    layer.customLayerData = meta
    layer.documentation = (
        f"warptrack snapshots: points = x0 + {scale:g} * u; time code = simulated time [s] * "
        f"{time_codes_per_second:g}; primvars displacement [m], stress_zz and von_mises [Pa]"
    )
    root = UsdGeom.Xform.Define(stage, "/warptrack")
    stage.SetDefaultPrim(root.GetPrim())
    for k, v in meta.items():
        root.GetPrim().SetCustomDataByKey(k, v)
    UsdGeom.Scope.Define(stage, "/warptrack/parts")

    x0 = np.asarray(mesh.nodes, dtype=np.float64)
    szz_e = snaps.vertical_stress()
    vm_e = snaps.von_mises()
    taken: set = set()
    for p, (name, hex_ids) in enumerate(surface_parts(mesh, parts).items()):
        hex_ids = np.asarray(hex_ids, dtype=np.int64)
        if hex_ids.size == 0:
            continue
        vnodes, quads, _ = part_surface(mesh, hex_ids)
        prim_path = f"/warptrack/parts/{_identifier(name, taken)}"
        usd_mesh = UsdGeom.Mesh.Define(stage, prim_path)
        prim = usd_mesh.GetPrim()
        prim.SetCustomDataByKey("warptrack:elementSet", str(name))
        prim.SetCustomDataByKey("warptrack:elementCount", int(hex_ids.size))
        usd_mesh.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
        usd_mesh.CreateOrientationAttr(UsdGeom.Tokens.rightHanded)
        usd_mesh.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(np.full(len(quads), 4, dtype=np.int32)))
        usd_mesh.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(quads.astype(np.int32).ravel()))
        usd_mesh.CreateDisplayColorAttr(Vt.Vec3fArray([Gf.Vec3f(*_PALETTE[p % len(_PALETTE)])]))
        points = usd_mesh.CreatePointsAttr()
        points.SetCustomDataByKey("displacementScale", scale)
        extent = usd_mesh.CreateExtentAttr()
        pv_api = UsdGeom.PrimvarsAPI(usd_mesh)
        pv_u = pv_api.CreatePrimvar("displacement", Sdf.ValueTypeNames.Vector3fArray, UsdGeom.Tokens.vertex)
        pv_u.GetAttr().SetCustomDataByKey("unit", "m")
        pv_szz = pv_vm = None
        if szz_e is not None:
            part_hexes = mesh.hexes[hex_ids]
            szz_n = nodal_average(part_hexes, szz_e[:, hex_ids], mesh.node_count)[:, vnodes]
            vm_n = nodal_average(part_hexes, vm_e[:, hex_ids], mesh.node_count)[:, vnodes]
            pv_szz = pv_api.CreatePrimvar("stress_zz", Sdf.ValueTypeNames.FloatArray, UsdGeom.Tokens.vertex)
            pv_vm = pv_api.CreatePrimvar("von_mises", Sdf.ValueTypeNames.FloatArray, UsdGeom.Tokens.vertex)
            for pv in (pv_szz, pv_vm):
                pv.GetAttr().SetCustomDataByKey("unit", "Pa")
                pv.GetAttr().SetCustomDataByKey("averaging", "nodal mean over the part's elements")
        for k in range(snaps.count):
            tc = Usd.TimeCode(float(codes[k]))
            u = snaps.node_u[k][vnodes].astype(np.float64)
            pts = (x0[vnodes] + scale * u).astype(np.float32)
            points.Set(Vt.Vec3fArray.FromNumpy(pts), tc)
            extent.Set(Vt.Vec3fArray([Gf.Vec3f(*pts.min(axis=0).tolist()), Gf.Vec3f(*pts.max(axis=0).tolist())]), tc)
            pv_u.Set(Vt.Vec3fArray.FromNumpy(u.astype(np.float32)), tc)
            if pv_szz is not None:
                pv_szz.Set(Vt.FloatArray.FromNumpy(szz_n[k].astype(np.float32)), tc)
                pv_vm.Set(Vt.FloatArray.FromNumpy(vm_n[k].astype(np.float32)), tc)

    if bodies is not None and len(bodies.names):
        UsdGeom.Scope.Define(stage, "/warptrack/vehicle")
        body_taken: set = set()
        half = body_half_extents or {}
        for b, name in enumerate(bodies.names):
            xf = UsdGeom.Xform.Define(stage, f"/warptrack/vehicle/{_identifier(name, body_taken)}")
            xf.GetPrim().SetCustomDataByKey("warptrack:body", name)
            translate = xf.AddTranslateOp(UsdGeom.XformOp.PrecisionDouble)
            rotate = xf.AddRotateYOp(UsdGeom.XformOp.PrecisionDouble)
            position = bodies.origin[:, b] + scale * bodies.displacement[:, b]
            pitch_deg = np.degrees(scale * bodies.pitch[:, b])
            for k in range(snaps.count):
                tc = Usd.TimeCode(float(codes[k]))
                translate.Set(Gf.Vec3d(*position[k].tolist()), tc)
                rotate.Set(float(pitch_deg[k]), tc)
            if name in half:
                cube = UsdGeom.Cube.Define(stage, xf.GetPath().AppendChild("box"))
                cube.CreateSizeAttr(2.0)
                cube.AddScaleOp().Set(Gf.Vec3f(*np.asarray(half[name], dtype=float).tolist()))
    stage.GetRootLayer().Save()
    return path
