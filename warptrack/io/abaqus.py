"""ABAQUS / CalculiX input decks (``.inp``): export a model, and read one back.

What :func:`write_inp` writes (1-based numbers; element k+1 is hexahedron k, node i+1 is node i):

- ``*NODE, NSET=NALL``: coordinates [m] with ``repr`` precision (they read back bit for bit).
- ``*ELEMENT, TYPE=C3D8R, ELSET=<part>``: one block per element set that partitions the mesh
  (the builder's parts), split by material if a part mixes materials; node order is C3D8's, which is
  warptrack's. Other element and node sets follow as ``*ELSET``/``*NSET`` lists. Names are made
  valid (letters, digits, ``_``; case-insensitively unique per namespace); comment lines
  ``** warptrack:name <elset|nset|material> <INP name> <original>`` keep the original names, and
  :func:`read_inp` uses them. Names starting ``WT_`` are the exporter's own.
- ``*MATERIAL`` with ``*DENSITY`` [kg/m³], ``*ELASTIC`` E [Pa], ν (``MODULI=INSTANTANEOUS`` for
  ABAQUS, whose Standard solver otherwise reads long-term moduli; Explicit always uses
  instantaneous ones) and, for a Prony material, ``*VISCOELASTIC, TIME=PRONY`` with the ABAQUS
  data g_i, k_i, τ_i [s]: g_i (shear) = warptrack's g_i; k_i (bulk) = g_i for ``relax="all"`` (the
  whole stress relaxes with one function) and k_i = 0 for ``relax="deviatoric"`` (bulk modulus stays
  instantaneous). CalculiX has no Prony viscoelasticity: with ``dialect="calculix"`` the block is a
  comment and the moduli are the instantaneous ones.
- ``*SOLID SECTION, ELSET=<part>, MATERIAL=<material>``.
- Connectors: warptrack's isotropic connector (axis −1) is three uncoupled per-DOF springs, not an
  axial SPRINGA, so each connector becomes ``SPRING2``/``DASHPOT2`` elements (DOF i to DOF i) per
  active DOF, or ``SPRING1``/``DASHPOT1`` when grounded. Elements with equal type, DOF and
  coefficient share an element set ``WT_CONN_<n>`` and one ``*SPRING``/``*DASHPOT`` card.
- Multi-point springs (d = Σ g·u, warptrack/springs.py): one massless node per spring (node set
  ``WT_SPRING_NODES``, numbered after the mesh's nodes, at the centroid of its nodes) whose DOF 1
  is tied to d by an ``*EQUATION`` (−1 · u_1 + Σ g · u = 0), carrying a ``SPRING1``/``DASHPOT1``
  on DOF 1 (element sets ``WT_SPRING_<n>``). The equation is exact, so the deck has the same
  stiffness and damping as the model.
- Absorbing faces: ``*SURFACE, TYPE=ELEMENT, NAME=WT_ABSORBING`` (element, S1..S6). The quiet
  boundary itself is written as its exact lumped equivalent where a face is normal to a global axis:
  ``DASHPOT1`` (and ``SPRING1`` for the viscous-spring boundary) per node and DOF with coefficient
  Σ A/4 · ρV_p (normal DOF) or ρV_s (tangential DOFs), element sets ``WT_ABSORB_<n>``. Faces not
  normal to an axis are listed in a comment. In ABAQUS (not CalculiX) the surface can instead carry
  CIN3D8 infinite elements, which give the same Lysmer–Kuhlemeyer dashpots in a dynamic step.
- Supports: nodes whose only fixed DOF is d and that lie on a plane x_d = const (≥ 3 nodes) become
  symmetry sets ``WT_SYMM_<X|Y|Z>_<n>`` with ``*BOUNDARY`` ``XSYMM``/``YSYMM``/``ZSYMM``; the other
  fixed DOFs become sets ``WT_FIXED_<dofs>`` with ``*BOUNDARY`` first, last DOF.
- Optional ``*STEP`` with a direct-integration ``*DYNAMIC`` (increment, duration [s]).

Solver compatibility: SPRING1/2 and DASHPOT1/2 are ABAQUS/Standard elements (ABAQUS/Explicit would
need CONN3D2 connectors with CARTESIAN behaviour, not written); CalculiX reads SPRING1/SPRING2, but
check that your version has DASHPOT1/2 (older ones have DASHPOTA only). ``XSYMM`` boundaries are
written as plain DOF ranges for CalculiX.

Not written: loads, amplitudes, point masses, gravity, hourglass settings (ABAQUS's C3D8R uses its
own hourglass control), the preload state.

:func:`read_inp` parses the keywords above (and the usual variants: GENERATE sets, continuation
lines, any case) into an :class:`InpDeck`; :func:`model_record_from_deck` turns a deck back into a
:class:`~warptrack.io.results.ModelRecord`.
"""

from __future__ import annotations

import re
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..materials import Material
from ..mesh import Mesh
from .results import ModelRecord, find_face_owners

#: Nodes per element of the element types that :func:`read_inp` understands.
ELEMENT_NODE_COUNT = {
    "C3D8": 8, "C3D8R": 8, "C3D8I": 8, "SPRING1": 1, "DASHPOT1": 1, "SPRING2": 2, "DASHPOT2": 2,
    "SPRINGA": 2, "DASHPOTA": 2,
}
SOLID_TYPES = ("C3D8", "C3D8R", "C3D8I")
SYMMETRY_TYPES = {"XSYMM": 0, "YSYMM": 1, "ZSYMM": 2}
SPRING_NODES = "WT_SPRING_NODES"
ABSORBING_SURFACE = "WT_ABSORBING"
AXIS_NORMAL_TOL = 1e-9
"""[-] A face counts as normal to axis d when |n_d| ≥ 1 − this (its lumped dashpots are then exact
up to the rounding of n; warptrack's faces on a coordinate plane have |n_d| = 1 exactly)."""
SYMMETRY_PLANE_TOL = 1e-9
"""[m] Nodes whose coordinate x_d agrees to this are on one symmetry plane."""
_PER_LINE = 16  # ABAQUS reads at most 16 entries per data line of a set


def _num(x: float) -> str:
    return repr(float(x))


# -- names ------------------------------------------------------------------------------------------

class _Names:
    """Valid, case-insensitively unique ABAQUS names, remembering the originals."""

    def __init__(self):
        self.taken: set[str] = set()
        self.original: dict[str, str] = {}

    def __call__(self, name: str, reserved: bool = False) -> str:
        base = re.sub(r"[^A-Za-z0-9_]", "_", str(name)) or "SET"
        if not base[0].isalpha():
            base = "S_" + base
        base = base[:70]
        inp, i = base, 1
        while inp.upper() in self.taken:
            inp = f"{base}_{i}"
            i += 1
        self.taken.add(inp.upper())
        if not reserved:
            self.original[inp.upper()] = str(name)
        return inp


def _list_lines(ids) -> list[str]:
    ids = [str(int(i)) for i in ids]
    return [", ".join(ids[j:j + _PER_LINE]) for j in range(0, len(ids), _PER_LINE)]


# -- writer -------------------------------------------------------------------------------------------

def _solid_blocks(mesh: Mesh) -> list[tuple[str, np.ndarray, int]]:
    """(set name, element indices, material) blocks that cover every element exactly once."""
    sets = {k: np.asarray(v, dtype=np.int64) for k, v in mesh.hex_sets.items() if k != "all"}
    cover = np.zeros(mesh.hex_count, dtype=np.int64)
    for ids in sets.values():
        np.add.at(cover, ids, 1)
    if not sets or np.any(cover != 1):
        sets = {"WT_MAT": np.arange(mesh.hex_count)}  # by material only; skipped when read back
    blocks = []
    for name, ids in sets.items():
        mats = np.unique(mesh.hex_material[ids])
        for m in mats:
            sub = np.sort(ids[mesh.hex_material[ids] == m])
            blocks.append((name if len(mats) == 1 else f"WT_MAT_{name}_{m}", sub, int(m)))
    return blocks


def _symmetry_and_fixed(rec: ModelRecord):
    """Split the fixed DOFs into symmetry planes and other fixed sets."""
    fixed = rec.node_free < 0.5
    nodes = rec.mesh.nodes
    symm = []  # (axis, node indices)
    rest = fixed.copy()
    for d in range(3):
        only = fixed[:, d] & (fixed.sum(axis=1) == 1)
        ids = np.flatnonzero(only)
        if ids.size == 0:
            continue
        coord = nodes[ids, d]
        order = np.argsort(coord, kind="stable")
        breaks = np.flatnonzero(np.diff(coord[order]) > SYMMETRY_PLANE_TOL) + 1
        for group in np.split(order, breaks):
            if group.size >= 3:
                members = np.sort(ids[group])
                symm.append((d, members))
                rest[members, d] = False
    fixed_sets = defaultdict(list)  # dof pattern -> nodes
    for i in np.flatnonzero(rest.any(axis=1)):
        fixed_sets[tuple(np.flatnonzero(rest[i]).tolist())].append(i)
    return symm, dict(fixed_sets)


def _absorbing_lumped(rec: ModelRecord):
    """Per (node, dof) lumped dashpot and spring coefficients of axis-normal absorbing faces."""
    damp = defaultdict(float)
    spring = defaultdict(float)
    skipped = []
    if rec.face_count == 0:
        return damp, spring, skipped
    area = rec.face_area()
    normal = rec.face_normal()
    for f in range(rec.face_count):
        d = int(np.argmax(np.abs(normal[f])))
        if abs(normal[f, d]) < 1.0 - AXIS_NORMAL_TOL:
            skipped.append(f)
            continue
        q = 0.25 * area[f]
        for i in rec.face_nodes[f]:
            for dof in range(3):
                j = 0 if dof == d else 1
                damp[(int(i), dof)] += q * rec.face_impedance[f, j]
                spring[(int(i), dof)] += q * rec.face_spring[f, j]
    return damp, spring, skipped


def write_inp(path, model, *, dialect: str = "abaqus", heading: str | None = None,
              step: tuple[float, float] | None = None) -> Path:
    """Write an ABAQUS (``dialect="abaqus"``) or CalculiX (``"calculix"``) input deck.

    Args:
        path: the ``.inp`` file.
        model: a :class:`~warptrack.model.Model` or :class:`~warptrack.io.results.ModelRecord`.
        dialect: ``"abaqus"`` or ``"calculix"`` (see the module docstring for the differences).
        heading: the ``*HEADING`` text.
        step: (time increment [s], duration [s]): append a direct-integration ``*DYNAMIC`` step
            (ABAQUS/Standard, CalculiX); no step otherwise.
    """
    if dialect not in ("abaqus", "calculix"):
        raise ValueError(f"dialect = {dialect!r} is not 'abaqus' or 'calculix'")
    rec = ModelRecord.from_model(model)
    mesh = rec.mesh
    # ABAQUS keeps element sets, node sets and materials in separate, case-insensitive namespaces
    elset_names, nset_names, mat_names_ns = _Names(), _Names(), _Names()
    nset_names("NALL", reserved=True)
    out = ["*HEADING", heading or f"warptrack model: {mesh.node_count} nodes, {mesh.hex_count} C3D8R elements",
           "** written by warptrack.io.abaqus; units SI (m, kg, s, N, Pa)",
           f"** dialect: {dialect}"]
    body = []

    # nodes
    body.append("*NODE, NSET=NALL")
    body += [f"{i + 1}, {_num(x)}, {_num(y)}, {_num(z)}" for i, (x, y, z) in enumerate(mesh.nodes)]
    spring_node0 = mesh.node_count  # 0-based id of spring 0's node
    if rec.spring_count:
        body.append(f"*NODE, NSET={nset_names(SPRING_NODES, reserved=True)}")
        for k in range(rec.spring_count):
            ids = rec.spring_node[rec.spring_start[k]:rec.spring_start[k + 1]]
            x, y, z = mesh.nodes[ids].mean(axis=0)
            body.append(f"{spring_node0 + k + 1}, {_num(x)}, {_num(y)}, {_num(z)}")

    # solid elements
    blocks = _solid_blocks(mesh)
    block_names = []
    for name, ids, _ in blocks:
        inp = elset_names(name, reserved=name.startswith("WT_"))
        block_names.append(inp)
        body.append(f"*ELEMENT, TYPE=C3D8R, ELSET={inp}")
        body += [f"{e + 1}, " + ", ".join(str(int(n) + 1) for n in mesh.hexes[e]) for e in ids]
    block_sources = {name for name, _, _ in blocks}
    for name, ids in mesh.hex_sets.items():
        if name in block_sources:
            continue
        body.append(f"*ELSET, ELSET={elset_names(name)}")
        body += _list_lines(np.asarray(ids) + 1)
    for name, ids in mesh.node_sets.items():
        body.append(f"*NSET, NSET={nset_names(name)}")
        body += _list_lines(np.asarray(ids) + 1)

    # materials and sections
    mat_names = [mat_names_ns(m.name) for m in rec.materials]
    for m, inp in zip(rec.materials, mat_names):
        body += [f"*MATERIAL, NAME={inp}", "*DENSITY", _num(m.density)]
        if dialect == "abaqus" and m.prony_g:
            body.append("*ELASTIC, MODULI=INSTANTANEOUS")
        else:
            body.append("*ELASTIC")
        body.append(f"{_num(m.youngs_modulus)}, {_num(m.poisson)}")
        if m.prony_g:
            prefix = "" if dialect == "abaqus" else "** "
            if dialect == "calculix":
                body.append("** CalculiX has no *VISCOELASTIC: the Prony series is kept as a comment; "
                            "the moduli above are the instantaneous ones")
            body.append(f"{prefix}*VISCOELASTIC, TIME=PRONY")
            body.append(f"** relax={m.relax}: k_i = {'g_i' if m.relax == 'all' else '0'}")
            for g, tau in zip(m.prony_g, m.prony_tau):
                k = g if m.relax == "all" else 0.0
                body.append(f"{prefix}{_num(g)}, {_num(k)}, {_num(tau)}")
    for (name, ids, mat), inp in zip(blocks, block_names):
        body.append(f"*SOLID SECTION, ELSET={inp}, MATERIAL={mat_names[mat]}")

    # connectors: (etype, dof, value) groups
    next_id = mesh.hex_count + 1
    groups: dict[tuple, list] = defaultdict(list)
    for c in range(rec.connector_count):
        a, b = (int(v) for v in rec.connector_nodes[c])
        axis = int(rec.connector_axis[c])
        dofs = (0, 1, 2) if axis < 0 else (axis,)
        for kind, value in (("SPRING", rec.connector_stiffness[c]), ("DASHPOT", rec.connector_damping[c])):
            if value == 0:
                continue
            for d in dofs:
                etype = f"{kind}1" if b < 0 else f"{kind}2"
                groups[("WT_CONN", etype, d, float(value))].append((a,) if b < 0 else (a, b))
    for k in range(rec.spring_count):
        for kind, value in (("SPRING", rec.spring_stiffness[k]), ("DASHPOT", rec.spring_damping[k])):
            if value != 0:
                groups[("WT_SPRING", f"{kind}1", 0, float(value))].append((spring_node0 + k,))
    damp, spring, skipped = _absorbing_lumped(rec)
    for table, kind in ((damp, "DASHPOT"), (spring, "SPRING")):
        for (i, d), value in sorted(table.items()):
            if value != 0:
                groups[("WT_ABSORB", f"{kind}1", d, float(value))].append((i,))
    counters = defaultdict(int)
    for (prefix, etype, d, value), members in groups.items():
        counters[prefix] += 1
        inp = elset_names(f"{prefix}_{counters[prefix]}", reserved=True)
        body.append(f"*ELEMENT, TYPE={etype}, ELSET={inp}")
        for nodes in members:
            body.append(f"{next_id}, " + ", ".join(str(n + 1) for n in nodes))
            next_id += 1
        kind = "SPRING" if etype.startswith("SPRING") else "DASHPOT"
        body.append(f"*{kind}, ELSET={inp}")
        body.append(f"{d + 1}" if etype.endswith("1") else f"{d + 1}, {d + 1}")
        body.append(_num(value))

    # multi-point springs: u_1 of the spring's node = Σ g · u
    if rec.spring_count:
        body.append("*EQUATION")
        for k in range(rec.spring_count):
            terms = [(spring_node0 + k + 1, 1, -1.0)]
            for e in range(rec.spring_start[k], rec.spring_start[k + 1]):
                terms += [(int(rec.spring_node[e]) + 1, d + 1, float(rec.spring_coeff[e, d]))
                          for d in range(3) if rec.spring_coeff[e, d] != 0]
            body.append(str(len(terms)))
            for i in range(0, len(terms), 4):  # at most four terms per line
                body.append(", ".join(f"{n}, {d}, {_num(c)}" for n, d, c in terms[i:i + 4]))

    # absorbing surface
    if rec.face_count:
        owner, local = find_face_owners(mesh, rec.face_nodes)
        body.append("** absorbing (Lysmer-Kuhlemeyer) faces; their dashpots are the WT_ABSORB_* elements "
                    "above. In ABAQUS, CIN3D8 infinite elements on this surface are the alternative.")
        if skipped:
            body.append(f"** {len(skipped)} absorbing faces are not normal to a global axis; no lumped "
                        f"dashpots were written for them (faces {skipped[:20]}{' ...' if len(skipped) > 20 else ''})")
        body.append(f"*SURFACE, TYPE=ELEMENT, NAME={ABSORBING_SURFACE}")
        for f in range(rec.face_count):
            if owner[f] < 0:
                body.append(f"** face {f} (nodes {(rec.face_nodes[f] + 1).tolist()}) belongs to no element")
                continue
            body.append(f"{owner[f] + 1}, S{local[f] + 1}")
        for f in np.flatnonzero(np.any(rec.face_spring != 0, axis=1)):
            if owner[f] >= 0:
                body.append(f"** warptrack:face-spring {owner[f] + 1} S{local[f] + 1} "
                            f"{_num(rec.face_spring[f, 0])} {_num(rec.face_spring[f, 1])}")

    # supports
    symm, fixed_sets = _symmetry_and_fixed(rec)
    bc = []
    axis_letter = "XYZ"
    for n, (d, ids) in enumerate(symm, start=1):
        inp = nset_names(f"WT_SYMM_{axis_letter[d]}_{n}", reserved=True)
        body.append(f"*NSET, NSET={inp}")
        body += _list_lines(ids + 1)
        # CalculiX has no XSYMM-type boundaries; for solids the two are the same constraint
        bc.append(f"{inp}, {axis_letter[d]}SYMM" if dialect == "abaqus" else f"{inp}, {d + 1}, {d + 1}")
    for dofs, ids in fixed_sets.items():
        inp = nset_names("WT_FIXED_" + "".join(axis_letter[d] for d in dofs), reserved=True)
        body.append(f"*NSET, NSET={inp}")
        body += _list_lines(np.asarray(ids) + 1)
        # contiguous DOF runs, e.g. (0, 2) -> 1,1 and 3,3
        runs = []  # contiguous DOF runs (first, last)
        for d in dofs:
            if runs and runs[-1][1] == d - 1:
                runs[-1] = (runs[-1][0], d)
            else:
                runs.append((d, d))
        bc += [f"{inp}, {lo + 1}, {hi + 1}" for lo, hi in runs]
    if bc:
        body.append("*BOUNDARY")
        body += bc

    if step is not None:
        increment, duration = step
        body += ["*STEP", "*DYNAMIC", f"{_num(increment)}, {_num(duration)}", "*END STEP"]

    for ns, table in (("elset", elset_names), ("nset", nset_names), ("material", mat_names_ns)):
        out += [f"** warptrack:name {ns} {inp} {orig}" for inp, orig in table.original.items()]
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(out + body) + "\n")
    return path


# -- reader -------------------------------------------------------------------------------------------

@dataclass
class InpMaterial:
    """A material card: density [kg/m³], elastic (E [Pa], ν), Prony rows (g_i, k_i, τ_i [s])."""

    name: str
    density: float | None = None
    elastic: tuple[float, float] | None = None
    moduli: str = "LONG TERM"
    prony: list[tuple[float, float, float]] = field(default_factory=list)


@dataclass
class InpSpring:
    """A ``*SPRING``/``*DASHPOT`` card and its elements.

    Attributes:
        kind: ``"SPRING"`` or ``"DASHPOT"``.
        elset: the element set it applies to.
        dofs: (dof at node 1, dof at node 2), 1-based; (dof,) for SPRING1/DASHPOT1; () for *A types.
        value: stiffness [N/m] or dashpot coefficient [N·s/m].
    """

    kind: str
    elset: str
    dofs: tuple[int, ...]
    value: float


@dataclass
class InpDeck:
    """The parts of an input deck that :func:`read_inp` understands (ids as in the file, 1-based).

    Attributes:
        heading: the ``*HEADING`` text.
        node_ids: [N] int64; node_coords: [N, 3] [m].
        elements: element type -> (ids [E] int64, connectivity [E, n] int64 node ids).
        elsets, nsets: name -> sorted id arrays (names as written; see ``original_names``).
        materials: name -> :class:`InpMaterial`.
        sections: (element set, material) of each ``*SOLID SECTION``.
        springs: ``*SPRING``/``*DASHPOT`` cards.
        boundaries: (node id or set name, first DOF, last DOF) per ``*BOUNDARY`` line; symmetry
            types become (target, d, d) with d the normal DOF.
        surfaces: name -> list of (element id or set name, face label "S1".."S6").
        face_springs: (element id, face label) -> (k_n, k_t) [Pa/m] from warptrack comments.
        equations: ``*EQUATION`` constraints, each a list of (node id, DOF, coefficient).
        original_names: (namespace "elset"/"nset"/"material", deck name) -> warptrack name, from
            the ``** warptrack:name`` comments.
    """

    heading: str = ""
    node_ids: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    node_coords: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    elements: dict[str, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)
    elsets: dict[str, np.ndarray] = field(default_factory=dict)
    nsets: dict[str, np.ndarray] = field(default_factory=dict)
    materials: dict[str, InpMaterial] = field(default_factory=dict)
    sections: list[tuple[str, str]] = field(default_factory=list)
    springs: list[InpSpring] = field(default_factory=list)
    boundaries: list[tuple[int | str, int, int]] = field(default_factory=list)
    surfaces: dict[str, list[tuple[int | str, str]]] = field(default_factory=dict)
    face_springs: dict[tuple[int, str], tuple[float, float]] = field(default_factory=dict)
    equations: list[list[tuple[int, int, float]]] = field(default_factory=list)
    original_names: dict[tuple[str, str], str] = field(default_factory=dict)

    def name(self, namespace: str, inp_name: str) -> str:
        """The warptrack name of a deck name (deck names are upper case here, as in ABAQUS)."""
        return self.original_names.get((namespace, inp_name.upper()), inp_name)

    def element_nodes(self) -> dict[int, tuple[str, np.ndarray]]:
        """Element id -> (type, node ids)."""
        out = {}
        for etype, (ids, conn) in self.elements.items():
            for e, nodes in zip(ids.tolist(), conn):
                out[e] = (etype, nodes)
        return out


def _keyword(line: str) -> tuple[str, dict[str, str]]:
    parts = [p.strip() for p in line[1:].split(",")]
    params = {}
    for p in parts[1:]:
        if not p:
            continue
        k, _, v = p.partition("=")
        params[k.strip().upper()] = v.strip()
    return parts[0].upper(), params


def _fields(line: str) -> list[str]:
    f = [p.strip() for p in line.split(",")]
    while f and f[-1] == "":
        f.pop()
    return f


def read_inp(path) -> InpDeck:
    """Parse ``*HEADING``, ``*NODE``, ``*ELEMENT``, ``*NSET``/``*ELSET`` (lists and GENERATE),
    ``*MATERIAL`` (``*DENSITY``, ``*ELASTIC``, ``*VISCOELASTIC, TIME=PRONY``), ``*SOLID SECTION``,
    ``*SPRING``/``*DASHPOT``, ``*EQUATION``, ``*BOUNDARY`` and ``*SURFACE, TYPE=ELEMENT``; other keywords are
    skipped. ``*INCLUDE`` is not followed."""
    text = Path(path).read_text()
    deck = InpDeck()
    node_ids, node_xyz = [], []
    elem = defaultdict(lambda: ([], []))
    elsets: dict[str, list] = defaultdict(list)
    nsets: dict[str, list] = defaultdict(list)
    key, params = None, {}
    material: InpMaterial | None = None
    spring_card: dict | None = None
    pending: list[str] = []  # element continuation
    heading: list[str] = []

    surface = ""
    equation: list | None = None  # the terms of the *EQUATION being read
    equation_terms = 0

    def upper_set(name):
        return name.strip().upper()

    for raw in text.splitlines():
        line = raw.strip()
        if not line:
            continue
        if line.startswith("**"):
            m = re.match(r"\*\*\s*warptrack:name\s+(elset|nset|material)\s+(\S+)\s(.*)$", raw.strip())
            if m:
                deck.original_names[(m.group(1), m.group(2).upper())] = m.group(3)
            m = re.match(r"\*\*\s*warptrack:face-spring\s+(\d+)\s+(S\d)\s+(\S+)\s+(\S+)", line)
            if m:
                deck.face_springs[(int(m.group(1)), m.group(2).upper())] = (float(m.group(3)), float(m.group(4)))
            continue
        if line.startswith("*"):
            key, params = _keyword(line)
            for name_key in ("NSET", "ELSET", "NAME", "MATERIAL"):
                if name_key in params:
                    params[name_key] = params[name_key].upper()
            pending = []
            spring_card = None
            equation = None
            if key == "MATERIAL":
                material = InpMaterial(name=params.get("NAME", ""))
                deck.materials[material.name] = material
            elif key not in ("ELASTIC", "DENSITY", "VISCOELASTIC"):
                material = None
            if key == "ELASTIC" and material is not None:
                material.moduli = params.get("MODULI", "LONG TERM").upper().replace("_", " ")
            elif key == "SOLID SECTION":
                deck.sections.append((params.get("ELSET", ""), params.get("MATERIAL", "")))
            elif key in ("SPRING", "DASHPOT"):
                spring_card = {"kind": key, "elset": params.get("ELSET", ""), "lines": []}
            elif key == "SURFACE":
                surface = params.get("NAME", "")
                deck.surfaces.setdefault(surface, [])
            continue
        f = _fields(line)
        if key == "HEADING":
            heading.append(line)
        elif key == "NODE":
            node_ids.append(int(f[0]))
            xyz = [float(v) for v in f[1:4]] + [0.0] * (3 - len(f[1:4]))
            node_xyz.append(xyz)
            if "NSET" in params:
                nsets[upper_set(params["NSET"])].append(int(f[0]))
        elif key == "ELEMENT":
            etype = params.get("TYPE", "").upper()
            need = ELEMENT_NODE_COUNT.get(etype)
            if need is None:
                continue
            pending += f
            if len(pending) < need + 1:
                continue
            ids, conn = elem[etype]
            ids.append(int(pending[0]))
            conn.append([int(v) for v in pending[1:need + 1]])
            if "ELSET" in params:
                elsets[upper_set(params["ELSET"])].append(int(pending[0]))
            pending = []
        elif key in ("NSET", "ELSET"):
            target = nsets if key == "NSET" else elsets
            name = upper_set(params[key])
            if "GENERATE" in params:
                a, b = int(f[0]), int(f[1])
                step = int(f[2]) if len(f) > 2 else 1
                target[name] += list(range(a, b + 1, step))
            else:
                for v in f:
                    if re.fullmatch(r"-?\d+", v):
                        target[name].append(int(v))
                    else:  # a set of sets
                        target[name] += target.get(upper_set(v), [])
        elif key == "DENSITY" and material is not None:
            material.density = float(f[0])
        elif key == "ELASTIC" and material is not None:
            material.elastic = (float(f[0]), float(f[1]))
        elif key == "VISCOELASTIC" and material is not None:
            if params.get("TIME", "").upper() == "PRONY":
                material.prony.append((float(f[0]), float(f[1]) if len(f) > 1 and f[1] else 0.0, float(f[2])))
        elif key in ("SPRING", "DASHPOT") and spring_card is not None:
            spring_card["lines"].append(f)
            elset = spring_card["elset"]
            etype = _elset_type(elsets, elem, elset)
            grounded = etype.endswith("1")
            axial = etype.endswith("A")
            lines = spring_card["lines"]
            if axial and len(lines) == 1:
                deck.springs.append(InpSpring(spring_card["kind"], elset, (), float(lines[0][0])))
                spring_card = None
            elif not axial and len(lines) == 2:
                dofs = tuple(int(v) for v in lines[0][: 1 if grounded else 2])
                deck.springs.append(InpSpring(spring_card["kind"], elset, dofs, float(lines[1][0])))
                spring_card = None
        elif key == "BOUNDARY":
            target = int(f[0]) if re.fullmatch(r"\d+", f[0]) else upper_set(f[0])
            if len(f) >= 2 and f[1].upper() in SYMMETRY_TYPES:
                d = SYMMETRY_TYPES[f[1].upper()] + 1
                deck.boundaries.append((target, d, d))
            elif len(f) >= 2 and f[1].upper() == "ENCASTRE":
                deck.boundaries.append((target, 1, 6))
            elif len(f) >= 2:
                first = int(f[1])
                last = int(f[2]) if len(f) > 2 and f[2] else first
                deck.boundaries.append((target, first, last))
        elif key == "EQUATION":
            if equation is None:
                equation_terms, equation = int(f[0]), []
                continue
            equation += [(int(f[i]), int(f[i + 1]), float(f[i + 2])) for i in range(0, len(f) - 2, 3)]
            if len(equation) >= equation_terms:
                deck.equations.append(equation)
                equation = None
        elif key == "SURFACE":
            target = int(f[0]) if re.fullmatch(r"\d+", f[0]) else upper_set(f[0])
            deck.surfaces[surface].append((target, f[1].upper() if len(f) > 1 else ""))

    deck.heading = "\n".join(heading)
    deck.node_ids = np.array(node_ids, dtype=np.int64)
    deck.node_coords = np.array(node_xyz, dtype=np.float64).reshape(-1, 3)
    deck.elements = {t: (np.array(i, dtype=np.int64), np.array(c, dtype=np.int64).reshape(len(i), -1))
                     for t, (i, c) in elem.items()}
    deck.elsets = {k: np.unique(np.array(v, dtype=np.int64)) for k, v in elsets.items()}
    deck.nsets = {k: np.unique(np.array(v, dtype=np.int64)) for k, v in nsets.items()}
    return deck


def _elset_type(elsets, elem, elset: str) -> str:
    """Element type of the first element of a set (to know how a *SPRING card's lines read)."""
    ids = elsets.get(elset, [])
    if not ids:
        return "SPRING2"
    first = ids[0]
    for etype, (eids, _) in elem.items():
        if first in eids:
            return etype
    return "SPRING2"


# -- deck -> warptrack ----------------------------------------------------------------------------------

def _material_from_card(name: str, card: InpMaterial) -> Material:
    if card.density is None or card.elastic is None:
        raise ValueError(f"material {card.name}: *DENSITY and *ELASTIC are required")
    g = tuple(p[0] for p in card.prony)
    k = tuple(p[1] for p in card.prony)
    tau = tuple(p[2] for p in card.prony)
    if all(ki == 0 for ki in k) and any(gi != 0 for gi in g):
        relax = "deviatoric"
    elif all(ki == gi for ki, gi in zip(k, g)):
        relax = "all"
    else:
        raise ValueError(f"material {card.name}: Prony k_i must equal g_i (relax='all') or be 0 "
                         "(relax='deviatoric') to map onto a warptrack Material")
    return Material(name=name, density=card.density, youngs_modulus=card.elastic[0],
                    poisson=card.elastic[1], prony_g=g, prony_tau=tau, relax=relax)


def model_record_from_deck(deck: InpDeck) -> ModelRecord:
    """A :class:`ModelRecord` from a deck: C3D8* elements, their sets and materials, connectors
    from the ``WT_CONN_*`` springs and dashpots (one connector per node pair and DOF, or one with
    axis −1 where all three DOFs agree), fixed DOFs from ``*BOUNDARY``, absorbing faces from the
    ``WT_ABSORBING`` surface (impedances from the owners' materials, springs from the warptrack
    comments). Nodes and elements are renumbered 0.. in file order."""
    spring_node_ids = set(deck.nsets.get(SPRING_NODES, np.zeros(0, dtype=np.int64)).tolist())
    keep = np.array([int(n) not in spring_node_ids for n in deck.node_ids], dtype=bool)
    node_index = {int(n): i for i, n in enumerate(deck.node_ids[keep])}
    solid_ids, solid_conn = [], []
    for etype in SOLID_TYPES:
        if etype in deck.elements:
            ids, conn = deck.elements[etype]
            solid_ids.append(ids)
            solid_conn.append(conn)
    if not solid_ids:
        raise ValueError("the deck has no C3D8/C3D8R/C3D8I elements")
    ids = np.concatenate(solid_ids)
    order = np.argsort(ids, kind="stable")
    ids = ids[order]
    conn = np.concatenate(solid_conn)[order]
    hex_index = {int(e): i for i, e in enumerate(ids)}
    hexes = np.vectorize(node_index.__getitem__, otypes=[np.int64])(conn) if conn.size else conn
    materials, mat_index = [], {}
    for name, card in deck.materials.items():
        mat_index[name.upper()] = len(materials)
        materials.append(_material_from_card(deck.name("material", name), card))
    hex_material = np.full(len(ids), -1, dtype=np.int64)
    for elset, mat in deck.sections:
        members = [hex_index[e] for e in deck.elsets.get(elset, []) if e in hex_index]
        hex_material[members] = mat_index[mat.upper()]
    if np.any(hex_material < 0):
        raise ValueError(f"{int(np.sum(hex_material < 0))} elements have no *SOLID SECTION")
    internal = ("NALL",)
    hex_sets, node_sets = {}, {}
    for name, members in deck.elsets.items():
        if name.upper().startswith(("WT_CONN_", "WT_ABSORB_", "WT_MAT", "WT_SPRING_")):
            continue
        sel = [hex_index[e] for e in members.tolist() if e in hex_index]
        hex_sets[deck.name("elset", name)] = np.array(sorted(sel), dtype=np.int64)
    for name, members in deck.nsets.items():
        if name.upper() in internal or name.upper().startswith(("WT_SYMM_", "WT_FIXED_", SPRING_NODES)):
            continue
        node_sets[deck.name("nset", name)] = np.array(sorted(node_index[n] for n in members.tolist()), dtype=np.int64)
    mesh = Mesh(nodes=deck.node_coords[keep].copy(), hexes=hexes, hex_material=hex_material,
                node_sets=node_sets, hex_sets=hex_sets)

    node_free = np.ones((mesh.node_count, 3))
    for target, first, last in deck.boundaries:
        nodes = [target] if isinstance(target, int) else deck.nsets[target].tolist()
        dofs = [d - 1 for d in range(first, last + 1) if 1 <= d <= 3]
        for n in nodes:
            if n in node_index:
                node_free[node_index[n], dofs] = 0.0

    # connectors
    enodes = deck.element_nodes()
    per_dof: dict[tuple[int, int], dict[int, list]] = defaultdict(lambda: defaultdict(lambda: [0.0, 0.0]))
    for card in deck.springs:
        if not card.elset.upper().startswith("WT_CONN_"):
            continue
        slot = 0 if card.kind == "SPRING" else 1
        for e in deck.elsets[card.elset].tolist():
            etype, nodes = enodes[e]
            a = node_index[int(nodes[0])]
            b = node_index[int(nodes[1])] if len(nodes) > 1 else -1
            per_dof[(a, b)][card.dofs[0] - 1][slot] += card.value
    con_nodes, con_axis, con_k, con_c = [], [], [], []
    for (a, b), dofs in per_dof.items():
        values = [tuple(dofs[d]) if d in dofs else None for d in range(3)]
        if all(v is not None for v in values) and values[0] == values[1] == values[2]:
            items = [(-1, values[0])]
        else:
            items = [(d, v) for d, v in enumerate(values) if v is not None]
        for axis, (k, c) in items:
            con_nodes.append((a, b))
            con_axis.append(axis)
            con_k.append(k)
            con_c.append(c)

    # multi-point springs: an equation −u_1(spring node) + Σ g·u = 0, and the node's SPRING1/DASHPOT1
    spring_kc: dict[int, list] = defaultdict(lambda: [0.0, 0.0])
    for card in deck.springs:
        if card.elset.upper().startswith("WT_SPRING_"):
            for e in deck.elsets[card.elset].tolist():
                spring_kc[int(enodes[e][1][0])][0 if card.kind == "SPRING" else 1] += card.value
    sp_start, sp_node, sp_coeff, sp_k, sp_c = [0], [], [], [], []
    for eq in deck.equations:
        head = eq[0]
        if head[0] not in spring_node_ids or head[1] != 1:
            continue
        rows: dict[int, np.ndarray] = {}
        for n, d, c in eq[1:]:
            rows.setdefault(node_index[n], np.zeros(3))[d - 1] += -c / head[2]
        sp_node += list(rows)
        sp_coeff += list(rows.values())
        sp_start.append(len(sp_node))
        k, c = spring_kc[head[0]]
        sp_k.append(k)
        sp_c.append(c)

    # absorbing faces
    from ..mesh import HEX_FACES

    face_nodes, face_owner, face_spring = [], [], []
    for target, label in deck.surfaces.get(ABSORBING_SURFACE, []):
        elements = [target] if isinstance(target, int) else deck.elsets[target].tolist()
        for e in elements:
            h = hex_index[e]
            local = int(label[1:]) - 1
            face_nodes.append(mesh.hexes[h][HEX_FACES[local]])
            face_owner.append(h)
            face_spring.append(deck.face_springs.get((e, label), (0.0, 0.0)))
    face_owner = np.array(face_owner, dtype=np.int64)
    if face_owner.size:
        mats = [materials[m] for m in hex_material[face_owner]]
        rho = np.array([m.density for m in mats])
        cd = np.array([m.p_wave_speed for m in mats])
        mu = np.array([m.shear_modulus for m in mats])
        impedance = np.stack([rho * cd, rho * np.sqrt(mu / rho)], axis=1)
    else:
        impedance = np.zeros((0, 2))
    return ModelRecord(
        mesh=mesh, materials=materials, node_free=node_free,
        connector_nodes=np.array(con_nodes, dtype=np.int64).reshape(-1, 2),
        connector_axis=np.array(con_axis, dtype=np.int64),
        connector_stiffness=np.array(con_k, dtype=np.float64),
        connector_damping=np.array(con_c, dtype=np.float64),
        spring_start=np.array(sp_start, dtype=np.int64),
        spring_node=np.array(sp_node, dtype=np.int64),
        spring_coeff=np.array(sp_coeff, dtype=np.float64).reshape(-1, 3),
        spring_stiffness=np.array(sp_k, dtype=np.float64),
        spring_damping=np.array(sp_c, dtype=np.float64),
        face_nodes=np.array(face_nodes, dtype=np.int64).reshape(-1, 4),
        face_owner=face_owner,
        face_impedance=impedance,
        face_spring=np.array(face_spring, dtype=np.float64).reshape(-1, 2),
    )
