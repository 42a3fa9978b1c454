"""Result files of a run directory, so that a finished run can be exported later.

Run-directory layout (file names are the constants below)::

    RUN_DIR/
      model.npz        MODEL_FILE: mesh, materials, supports, connectors, springs, absorbing faces
                       (save_model)
      snapshots.npz    SNAPSHOTS_FILE: times, node displacements, element stresses
                       (warptrack.io.snapshots.Snapshots.save)
      snapshots.usd    USD_FILE: written by ``warptrack export-usd``
      vtk/             VTK_DIR: snapshot_0000.vtu ... and snapshots.pvd (``warptrack export-vtk``)

``model.npz`` keys (SI units; the mesh part alone is what :func:`save_mesh` writes):

=========================  ==================  ======================================================
key                        shape, dtype        meaning
=========================  ==================  ======================================================
``format``                 [] str              ``"warptrack.model/1"``
``nodes``                  [N, 3] float64      reference coordinates [m]
``hexes``                  [M, 8] int64        node indices, ABAQUS C3D8 order (0-based)
``hex_material``           [M] int64           material index
``node_set_names``         [S] str             node-set names; set i is ``node_set_<i>`` (int64)
``hex_set_names``          [T] str             element-set names; set i is ``hex_set_<i>`` (int64)
``materials_json``         [] str              JSON list of Material keyword arguments
``node_free``              [N, 3] float64      1 free / 0 fixed per DOF (model only)
``connector_nodes``        [C, 2] int64        nodes a, b (b = −1: ground)
``connector_axis``         [C] int64           0/1/2, or −1 for all three
``connector_stiffness``    [C] float64         [N/m]
``connector_damping``      [C] float64         [N·s/m]
``spring_start``           [S+1] int64         multi-point spring s: entries start[s] … start[s+1]−1
``spring_node``            [E] int64           node of each entry
``spring_coeff``           [E, 3] float64      coefficient g of each entry (d_s = Σ g · u)
``spring_stiffness``       [S] float64         [N/m] or [N·m/rad]
``spring_damping``         [S] float64         [N·s/m] or [N·m·s/rad]
``face_nodes``             [F, 4] int64        absorbing faces (outward loops)
``face_owner``             [F] int64           owning hexahedron (−1 if not found)
``face_impedance``         [F, 2] float64      ρV_p, ρV_s [Pa·s/m]
``face_spring``            [F, 2] float64      normal, tangential spring [Pa/m]
=========================  ==================  ======================================================
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..materials import Material
from ..mesh import HEX_FACES, Mesh, face_area_vectors
from .npz import open_npz

MODEL_FILE = "model.npz"
SNAPSHOTS_FILE = "snapshots.npz"
USD_FILE = "snapshots.usd"
VTK_DIR = "vtk"
MODEL_FORMAT = "warptrack.model/1"


@dataclass
class ModelRecord:
    """A host-side description of a :class:`~warptrack.model.Model` (what the exporters need).

    Attributes:
        mesh: the merged mesh.
        materials: materials in index order.
        node_free: 1 free / 0 fixed per DOF, shape [N, 3].
        connector_nodes: (a, b) per connector, b = −1 for ground, shape [C, 2].
        connector_axis: 0/1/2 or −1 (all three), shape [C].
        connector_stiffness: [N/m], shape [C].
        connector_damping: [N·s/m], shape [C].
        spring_start, spring_node, spring_coeff, spring_stiffness, spring_damping: the multi-point
            springs (warptrack/springs.py), shapes [S+1], [E], [E, 3], [S], [S].
        face_nodes: absorbing faces as outward node loops, shape [F, 4].
        face_owner: owning hexahedron of each face (−1 if unknown), shape [F].
        face_impedance: (ρV_p, ρV_s) [Pa·s/m], shape [F, 2].
        face_spring: (k_n, k_t) [Pa/m], shape [F, 2].
    """

    mesh: Mesh
    materials: list[Material]
    node_free: np.ndarray
    connector_nodes: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), dtype=np.int64))
    connector_axis: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    connector_stiffness: np.ndarray = field(default_factory=lambda: np.zeros(0))
    connector_damping: np.ndarray = field(default_factory=lambda: np.zeros(0))
    spring_start: np.ndarray = field(default_factory=lambda: np.zeros(1, dtype=np.int64))
    spring_node: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    spring_coeff: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    spring_stiffness: np.ndarray = field(default_factory=lambda: np.zeros(0))
    spring_damping: np.ndarray = field(default_factory=lambda: np.zeros(0))
    face_nodes: np.ndarray = field(default_factory=lambda: np.zeros((0, 4), dtype=np.int64))
    face_owner: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    face_impedance: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    face_spring: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))

    @property
    def connector_count(self) -> int:
        return int(self.connector_nodes.shape[0])

    @property
    def spring_count(self) -> int:
        return int(self.spring_stiffness.shape[0])

    @property
    def face_count(self) -> int:
        return int(self.face_nodes.shape[0])

    def face_area(self) -> np.ndarray:
        """Areas of the absorbing faces [m²], shape [F]."""
        return np.linalg.norm(face_area_vectors(self.mesh.nodes, self.face_nodes), axis=1)

    def face_normal(self) -> np.ndarray:
        """Outward unit normals of the absorbing faces, shape [F, 3]."""
        av = face_area_vectors(self.mesh.nodes, self.face_nodes)
        return av / np.maximum(np.linalg.norm(av, axis=1), 1e-300)[:, None]

    @classmethod
    def from_model(cls, model) -> "ModelRecord":
        """Host copies of a finalized :class:`~warptrack.model.Model` (no device reads but one per
        connector/face array)."""
        if isinstance(model, ModelRecord):
            return model
        mesh = model.mesh
        host = model.host
        con = host["connectors"]
        fn = np.asarray(host["face_nodes"], dtype=np.int64).reshape(-1, 4)
        springs = host["springs"]
        return cls(
            mesh=mesh,
            materials=list(model.materials),
            node_free=np.asarray(host["node_free"], dtype=np.float64),
            connector_nodes=con[:, :2].astype(np.int64).reshape(-1, 2),
            connector_axis=np.asarray(host["connector_axis"], dtype=np.int64).reshape(-1),
            connector_stiffness=con[:, 2].astype(np.float64),
            connector_damping=con[:, 3].astype(np.float64),
            spring_start=np.asarray(springs["start"], dtype=np.int64),
            spring_node=np.asarray(springs["node"], dtype=np.int64),
            spring_coeff=np.asarray(springs["coeff"], dtype=np.float64).reshape(-1, 3),
            spring_stiffness=np.asarray(springs["stiffness"], dtype=np.float64),
            spring_damping=np.asarray(springs["damping"], dtype=np.float64),
            face_nodes=fn,
            face_owner=find_face_owners(mesh, fn)[0],
            face_impedance=np.asarray(host["face_impedance"], dtype=np.float64).reshape(-1, 2),
            face_spring=np.asarray(host["face_spring"], dtype=np.float64).reshape(-1, 2),
        )


def find_face_owners(mesh: Mesh, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The hexahedron and its local face (0..5 = ABAQUS S1..S6) of each quadrilateral face.

    Args:
        faces: node loops, shape [F, 4].

    Returns:
        (owner [F], local face [F]); −1 where no element has a face with these four nodes.
    """
    faces = np.asarray(faces, dtype=np.int64).reshape(-1, 4)
    F = faces.shape[0]
    owner = np.full(F, -1, dtype=np.int64)
    local = np.full(F, -1, dtype=np.int64)
    if F == 0 or mesh.hex_count == 0:
        return owner, local
    all_faces = np.sort(mesh.hexes[:, HEX_FACES].reshape(-1, 4), axis=1)  # [6M, 4]
    want = np.sort(faces, axis=1)
    keys = np.concatenate([all_faces, want])
    _, inverse = np.unique(keys, axis=0, return_inverse=True)
    inverse = inverse.ravel()
    n_all = all_faces.shape[0]
    order = np.argsort(inverse[:n_all], kind="stable")
    sorted_keys = inverse[:n_all][order]
    wanted = inverse[n_all:]
    pos = np.minimum(np.searchsorted(sorted_keys, wanted), n_all - 1)
    found = sorted_keys[pos] == wanted
    j = order[pos[found]]
    owner[found], local[found] = j // 6, j % 6
    return owner, local


# -- files ------------------------------------------------------------------------------------------

def _mesh_arrays(mesh: Mesh, materials) -> dict:
    data = {
        "format": np.array(MODEL_FORMAT),
        "nodes": np.asarray(mesh.nodes, dtype=np.float64),
        "hexes": np.asarray(mesh.hexes, dtype=np.int64),
        "hex_material": np.asarray(mesh.hex_material, dtype=np.int64),
        "node_set_names": np.array(list(mesh.node_sets), dtype=str),
        "hex_set_names": np.array(list(mesh.hex_sets), dtype=str),
        "materials_json": np.array(json.dumps([dataclasses.asdict(m) for m in materials])),
    }
    for i, ids in enumerate(mesh.node_sets.values()):
        data[f"node_set_{i}"] = np.asarray(ids, dtype=np.int64)
    for i, ids in enumerate(mesh.hex_sets.values()):
        data[f"hex_set_{i}"] = np.asarray(ids, dtype=np.int64)
    return data


def _write_npz(path, data) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "wb") as f:
        np.savez_compressed(f, **data)
    return path


def save_mesh(path, mesh: Mesh, materials=()) -> Path:
    """Write the mesh (and its materials) to ``path`` (``.npz``, layout in the module docstring)."""
    return _write_npz(path, _mesh_arrays(mesh, materials))


def save_model(path, model) -> Path:
    """Write a :class:`~warptrack.model.Model` or :class:`ModelRecord` to ``path`` (``model.npz``)."""
    rec = ModelRecord.from_model(model)
    data = _mesh_arrays(rec.mesh, rec.materials)
    data.update(
        node_free=rec.node_free,
        connector_nodes=rec.connector_nodes,
        connector_axis=rec.connector_axis,
        connector_stiffness=rec.connector_stiffness,
        connector_damping=rec.connector_damping,
        spring_start=rec.spring_start,
        spring_node=rec.spring_node,
        spring_coeff=rec.spring_coeff,
        spring_stiffness=rec.spring_stiffness,
        spring_damping=rec.spring_damping,
        face_nodes=rec.face_nodes,
        face_owner=rec.face_owner,
        face_impedance=rec.face_impedance,
        face_spring=rec.face_spring,
    )
    return _write_npz(path, data)


def _materials_from_json(text: str) -> list[Material]:
    known = {f.name for f in dataclasses.fields(Material)}
    return [Material(**{k: v for k, v in m.items() if k in known}) for m in json.loads(text)]


def _open(path):
    path = Path(path)
    if path.is_dir():
        path = path / MODEL_FILE
    if not path.exists():
        raise FileNotFoundError(f"no model file {path}")
    z = open_npz(path, "model file")
    fmt = str(z["format"]) if "format" in z else "?"
    if fmt != MODEL_FORMAT:
        z.close()
        raise ValueError(f"{path}: not a warptrack model file (format {fmt!r}, expected {MODEL_FORMAT!r})")
    return z


def _mesh_from(z) -> tuple[Mesh, list[Material]]:
    mesh = Mesh(
        nodes=z["nodes"],
        hexes=z["hexes"],
        hex_material=z["hex_material"],
        node_sets={str(n): z[f"node_set_{i}"] for i, n in enumerate(z["node_set_names"])},
        hex_sets={str(n): z[f"hex_set_{i}"] for i, n in enumerate(z["hex_set_names"])},
    )
    return mesh, _materials_from_json(str(z["materials_json"]))


def load_mesh(path) -> tuple[Mesh, list[Material]]:
    """Read the mesh and materials from a file of :func:`save_mesh` or :func:`save_model` (or a run
    directory holding ``model.npz``)."""
    with _open(path) as z:
        return _mesh_from(z)


def load_model(path) -> ModelRecord:
    """Read a :class:`ModelRecord` from ``model.npz`` (or a run directory). A file of
    :func:`save_mesh` gives a record with every DOF free, no connectors and no absorbing faces."""
    with _open(path) as z:
        mesh, materials = _mesh_from(z)
        rec = ModelRecord(mesh=mesh, materials=materials, node_free=np.ones((mesh.node_count, 3)))
        for name in ("node_free", "connector_nodes", "connector_axis", "connector_stiffness",
                     "connector_damping", "spring_start", "spring_node", "spring_coeff", "spring_stiffness",
                     "spring_damping", "face_nodes", "face_owner", "face_impedance", "face_spring"):
            if name in z:
                setattr(rec, name, z[name])
        return rec
