"""VTK XML UnstructuredGrid files (``.vtu``, one per snapshot) and a ParaView ``.pvd`` series.

Each ``snapshot_<k>.vtu`` holds (written with numpy and the standard library only):

- Points: reference coordinates x0 [m] (Float64), or x0 + deform_scale · u when ``deform_scale``
  is not 0 (then ``FieldData/deform_scale`` says so). In ParaView apply "Warp By Vector" on
  ``displacement`` to magnify.
- Cells: VTK_HEXAHEDRON (type 12), whose node order equals ABAQUS C3D8's (0–3 the bottom loop, 4–7
  above), so connectivity is ``mesh.hexes`` unchanged (0-based).
- PointData ``displacement`` [m] (Float32, 3 components).
- CellData ``material`` (Int32 index), and when stress was recorded ``stress`` [Pa] (Float32, 6
  components in ParaView's symmetric-tensor order XX, YY, ZZ, XY, YZ, XZ, named by
  ComponentName attributes), ``stress_zz`` [Pa] and ``von_mises`` [Pa] (Float32).
- FieldData ``TimeValue`` [s] (Float64, 1 tuple).

Encodings: ``"binary"`` (default; inline base64 with a UInt64 byte-count header encoded apart from
the data, VTKFile version 1.0, header_type UInt64, LittleEndian) or ``"ascii"`` (float32 written with
9 significant digits and float64 with 17, enough to read back the same binary value).

``snapshots.pvd`` lists each file with ``timestep`` = simulated time [s].
"""

from __future__ import annotations

import base64
from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np

from ..mesh import Mesh
from .snapshots import Snapshots, vertical_stress, von_mises

VTK_HEXAHEDRON = 12
#: Our stress order (xx, yy, zz, yz, xz, xy) -> ParaView's (XX, YY, ZZ, XY, YZ, XZ).
PARAVIEW_STRESS_ORDER = (0, 1, 2, 5, 3, 4)
PARAVIEW_STRESS_NAMES = ("XX", "YY", "ZZ", "XY", "YZ", "XZ")

_VTK_TYPES = {
    np.dtype(np.float32): "Float32", np.dtype(np.float64): "Float64", np.dtype(np.int32): "Int32",
    np.dtype(np.int64): "Int64", np.dtype(np.uint8): "UInt8",
}
_ASCII_FORMAT = {"Float32": "%.9g", "Float64": "%.17g"}


def _data_array(name: str, values: np.ndarray, encoding: str, components: int = 1, component_names=None) -> str:
    values = np.ascontiguousarray(values)
    vtk_type = _VTK_TYPES[values.dtype]
    tuples = values.size // components if components else 0
    # NumberOfTuples is required by VTK's reader for FieldData arrays (and harmless elsewhere)
    attrs = (f'type="{vtk_type}" Name={quoteattr(name)} NumberOfComponents="{components}" '
             f'NumberOfTuples="{tuples}"')
    if component_names:
        attrs += "".join(f' ComponentName{i}="{c}"' for i, c in enumerate(component_names))
    flat = values.ravel()
    if encoding == "ascii":
        fmt = _ASCII_FORMAT.get(vtk_type, "%d")
        text = " ".join(fmt % v for v in flat.tolist()) if flat.size else ""
        return f'<DataArray {attrs} format="ascii">{text}</DataArray>'
    raw = flat.astype(values.dtype.newbyteorder("<"), copy=False).tobytes()
    header = np.array([len(raw)], dtype="<u8").tobytes()
    text = base64.b64encode(header).decode() + base64.b64encode(raw).decode()
    return f'<DataArray {attrs} format="binary">{text}</DataArray>'


def write_vtu(
    path,
    mesh: Mesh,
    node_u: np.ndarray,
    hex_stress: np.ndarray | None = None,
    *,
    time: float | None = None,
    encoding: str = "binary",
    deform_scale: float = 0.0,
) -> Path:
    """One ``.vtu`` file of the mesh with a displacement field [m] (N, 3) and element stresses [Pa]
    (M, 6) in (xx, yy, zz, yz, xz, xy) order."""
    if encoding not in ("binary", "ascii"):
        raise ValueError(f"encoding = {encoding!r} is not 'binary' or 'ascii'")
    mesh = getattr(mesh, "mesh", mesh)
    N, M = mesh.node_count, mesh.hex_count
    u = np.asarray(node_u, dtype=np.float32).reshape(N, 3)
    pts = np.asarray(mesh.nodes, dtype=np.float64)
    if deform_scale:
        pts = pts + float(deform_scale) * u.astype(np.float64)
    parts = ['<?xml version="1.0"?>',
             '<VTKFile type="UnstructuredGrid" version="1.0" byte_order="LittleEndian" header_type="UInt64">',
             "<UnstructuredGrid>"]
    field = []
    if time is not None:
        field.append(_data_array("TimeValue", np.array([time], dtype=np.float64), encoding))
    if deform_scale:
        field.append(_data_array("deform_scale", np.array([deform_scale], dtype=np.float64), encoding))
    if field:
        parts += ["<FieldData>", *field, "</FieldData>"]
    parts.append(f'<Piece NumberOfPoints="{N}" NumberOfCells="{M}">')
    parts += ["<Points>", _data_array("Points", pts, encoding, 3), "</Points>"]
    parts += [
        "<Cells>",
        _data_array("connectivity", np.asarray(mesh.hexes, dtype=np.int64), encoding),
        _data_array("offsets", 8 * np.arange(1, M + 1, dtype=np.int64), encoding),
        _data_array("types", np.full(M, VTK_HEXAHEDRON, dtype=np.uint8), encoding),
        "</Cells>",
    ]
    parts += ['<PointData Vectors="displacement">', _data_array("displacement", u, encoding, 3), "</PointData>"]
    cell = [_data_array("material", np.asarray(mesh.hex_material, dtype=np.int32), encoding)]
    tensors = ""
    if hex_stress is not None:
        s = np.asarray(hex_stress, dtype=np.float32).reshape(M, 6)
        cell.insert(0, _data_array("stress", s[:, PARAVIEW_STRESS_ORDER], encoding, 6, PARAVIEW_STRESS_NAMES))
        cell.append(_data_array("stress_zz", vertical_stress(s).astype(np.float32), encoding))
        cell.append(_data_array("von_mises", von_mises(s).astype(np.float32), encoding))
        tensors = ' Tensors="stress" Scalars="von_mises"'
    parts += [f"<CellData{tensors}>", *cell, "</CellData>"]
    parts += ["</Piece>", "</UnstructuredGrid>", "</VTKFile>", ""]
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(parts))
    return path


def write_pvd(path, files, times) -> Path:
    """A ParaView collection of ``files`` (paths relative to the .pvd) at ``times`` [s]."""
    lines = ['<?xml version="1.0"?>',
             '<VTKFile type="Collection" version="0.1" byte_order="LittleEndian">', "<Collection>"]
    for f, t in zip(files, times):
        lines.append(f'<DataSet timestep="{float(t)!r}" group="" part="0" file={quoteattr(str(f))}/>')
    lines += ["</Collection>", "</VTKFile>", ""]
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(lines))
    return path


def write_vtk_series(
    directory,
    mesh,
    snapshots: Snapshots,
    *,
    every: int = 1,
    encoding: str = "binary",
    deform_scale: float = 0.0,
    basename: str = "snapshot",
) -> Path:
    """``<basename>_<k>.vtu`` per snapshot and ``<basename>s.pvd`` in ``directory``; returns the .pvd."""
    directory = Path(directory)
    snapshots.check_mesh(mesh)
    snaps = snapshots.every(every)
    width = max(4, len(str(max(snaps.count - 1, 0))))
    files = []
    for k in range(snaps.count):
        name = f"{basename}_{k:0{width}d}.vtu"
        write_vtu(directory / name, mesh, snaps.node_u[k],
                  None if snaps.hex_stress is None else snaps.hex_stress[k],
                  time=float(snaps.time[k]), encoding=encoding, deform_scale=deform_scale)
        files.append(name)
    return write_pvd(directory / f"{basename}s.pvd", files, snaps.time)


def read_vtu(path) -> dict[str, np.ndarray]:
    """Arrays of a ``.vtu`` written by :func:`write_vtu` (ascii or binary), by section and name:
    keys ``"Points"``, ``"connectivity"``, ``"offsets"``, ``"types"``, ``"PointData/<name>"``,
    ``"CellData/<name>"``, ``"FieldData/<name>"``; multi-component arrays come back as [n, c]."""
    import xml.etree.ElementTree as ET

    root = ET.parse(path).getroot()
    header = np.dtype("<u8") if root.get("header_type") == "UInt64" else np.dtype("<u4")
    types = {v: k for k, v in _VTK_TYPES.items()}
    out = {}
    for section in root.iter():
        for da in section.findall("DataArray"):
            dtype = types[da.get("type")]
            text = (da.text or "").strip()
            if da.get("format") == "ascii":
                values = np.array(text.split(), dtype=np.float64 if dtype.kind == "f" else np.int64).astype(dtype)
            else:
                hlen = 4 * ((header.itemsize + 2) // 3)  # base64 characters of the header alone
                nbytes = int(np.frombuffer(base64.b64decode(text[:hlen]), dtype=header)[0])
                raw = base64.b64decode(text[hlen:])
                if len(raw) != nbytes:
                    raise ValueError(f"{path}: array {da.get('Name')} has {len(raw)} bytes, header says {nbytes}")
                values = np.frombuffer(raw, dtype=dtype.newbyteorder("<")).astype(dtype)
            c = int(da.get("NumberOfComponents", "1"))
            if c > 1:
                values = values.reshape(-1, c)
            name = da.get("Name")
            key = name if section.tag in ("Points", "Cells") else f"{section.tag}/{name}"
            out[key] = values
    return out


def read_pvd(path) -> list[tuple[float, str]]:
    """(time [s], file) pairs of a ``.pvd`` collection."""
    import xml.etree.ElementTree as ET

    root = ET.parse(path).getroot()
    return [(float(d.get("timestep")), d.get("file")) for d in root.iter("DataSet")]
