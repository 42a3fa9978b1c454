"""Snapshots of a run: node displacements (and element stresses) every N steps, kept on the device.

:class:`SnapshotRecorder` preallocates device buffers of ``capacity`` slots and copies into the next
slot with kernel launches only (the slot counter lives on the device, see
:mod:`warptrack.kernels.snapshots`), so recording does not synchronise the step loop and can be
captured into a CUDA graph. :meth:`SnapshotRecorder.to_numpy` brings the slots back (all at the
end, those recorded since the last one at a run's checkpoints) as :class:`Snapshots`, which saves
to and loads from ``.npz``; a run directory's snapshot files are read by :func:`load_run_snapshots`.

``snapshots.npz`` layout (all SI):

=================  =====================  ===========================================================
key                shape, dtype           meaning
=================  =====================  ===========================================================
``time``           [K] float64            simulated time of each snapshot [s]
``node_u``         [K, N, 3] float32      node displacement [m]
``hex_stress``     [K, M, 6] float32      Cauchy stress (xx, yy, zz, yz, xz, xy) [Pa]; absent if
                                          stress was not recorded
``body_names``     [B] str                rigid bodies (optional, see :class:`RigidBodyTrack`)
``body_origin``    [K, B, 3] float64      rigid-motion position of each body [m] (not magnified)
``body_displacement`` [K, B, 3] float64   dynamic displacement of each body [m] (magnified on export)
``body_pitch``     [K, B] float64         pitch about +y [rad] (magnified on export)
``format``         [] str                 ``"warptrack.snapshots/1"``
=================  =====================  ===========================================================
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import warp as wp

from ..kernels import snapshots as k_snapshots
from ..kernels.hex8 import vec6
from .npz import open_npz
from .results import SNAPSHOTS_FILE

SNAPSHOTS_FORMAT = "warptrack.snapshots/1"

#: Order of the six stress components in :attr:`State.hex_stress` and in snapshots.
STRESS_COMPONENTS = ("xx", "yy", "zz", "yz", "xz", "xy")


# -- derived stress measures --------------------------------------------------------------------

def von_mises(stress: np.ndarray) -> np.ndarray:
    """Von Mises stress sqrt(3 J2) [Pa] of stresses [..., 6] in (xx, yy, zz, yz, xz, xy) order [Pa]."""
    s = np.asarray(stress, dtype=np.float64)
    sxx, syy, szz, syz, sxz, sxy = (s[..., i] for i in range(6))
    return np.sqrt(
        0.5 * ((sxx - syy) ** 2 + (syy - szz) ** 2 + (szz - sxx) ** 2) + 3.0 * (syz**2 + sxz**2 + sxy**2)
    )


def vertical_stress(stress: np.ndarray) -> np.ndarray:
    """σ_zz [Pa] (z is up; compression negative) of stresses [..., 6]."""
    return np.asarray(stress, dtype=np.float64)[..., 2]


def nodal_average(hexes: np.ndarray, values: np.ndarray, node_count: int) -> np.ndarray:
    """Average of element values over the elements that share each node.

    Args:
        hexes: element node indices, shape [M, 8].
        values: one value per element, shape [M] or [K, M] (K snapshots).
        node_count: number of nodes N.

    Returns:
        shape [N] or [K, N]; nodes that no element of ``hexes`` touches get 0.
    """
    from scipy.sparse import csr_matrix

    values = np.asarray(values, dtype=np.float64)
    single = values.ndim == 1
    v = values[None] if single else values
    hexes = np.asarray(hexes, dtype=np.int64)
    M = hexes.shape[0]
    # incidence N × M (a node listed twice in one element counts twice, as in the sum over corners)
    incidence = csr_matrix((np.ones(8 * M), (hexes.ravel(), np.repeat(np.arange(M), 8))), shape=(node_count, M))
    count = np.asarray(incidence.sum(axis=1)).ravel()
    total = (incidence @ v.T).T
    out = np.where(count > 0, total / np.maximum(count, 1.0), 0.0)
    return out[0] if single else out


# -- host-side snapshot data ----------------------------------------------------------------------

@dataclass
class RigidBodyTracks:
    """Time histories of rigid bodies (car body, bogies, wheelsets) sampled at the snapshot times.

    The exported position is ``origin + scale · displacement`` and the exported pitch
    ``scale · pitch``, so bodies stay on the magnified track surface.

    Attributes:
        names: body names, B entries.
        origin: rigid-motion position (travel along x, static height) [m], shape [K, B, 3].
        displacement: dynamic displacement from ``origin`` [m], shape [K, B, 3].
        pitch: rotation about +y [rad], right-handed (positive turns +x towards −z), shape [K, B].
    """

    names: list[str]
    origin: np.ndarray
    displacement: np.ndarray
    pitch: np.ndarray

    def __post_init__(self):
        self.names = [str(n) for n in self.names]
        self.origin = np.asarray(self.origin, dtype=np.float64)
        self.displacement = np.asarray(self.displacement, dtype=np.float64)
        self.pitch = np.asarray(self.pitch, dtype=np.float64)
        K, B = self.pitch.shape if self.pitch.ndim == 2 else (-1, -1)
        if B != len(self.names) or self.origin.shape != (K, B, 3) or self.displacement.shape != (K, B, 3):
            raise ValueError(
                f"rigid bodies: names ({len(self.names)}), origin {self.origin.shape}, displacement "
                f"{self.displacement.shape} and pitch {self.pitch.shape} do not agree on [K, B]"
            )

    def subset(self, index) -> "RigidBodyTracks":
        return RigidBodyTracks(self.names, self.origin[index], self.displacement[index], self.pitch[index])


@dataclass
class Snapshots:
    """Snapshots on the host.

    Attributes:
        time: simulated time [s], shape [K].
        node_u: node displacement [m], shape [K, N, 3].
        hex_stress: element Cauchy stress (xx, yy, zz, yz, xz, xy) [Pa], shape [K, M, 6], or None.
        bodies: optional rigid-body tracks at the same times.
    """

    time: np.ndarray
    node_u: np.ndarray
    hex_stress: np.ndarray | None = None
    bodies: RigidBodyTracks | None = field(default=None)

    def __post_init__(self):
        self.time = np.asarray(self.time, dtype=np.float64).reshape(-1)
        self.node_u = np.asarray(self.node_u)
        K = self.time.shape[0]
        if self.node_u.ndim != 3 or self.node_u.shape[0] != K or self.node_u.shape[2] != 3:
            raise ValueError(f"snapshots: node_u has shape {self.node_u.shape}, expected [{K}, N, 3]")
        if self.hex_stress is not None:
            self.hex_stress = np.asarray(self.hex_stress)
            if self.hex_stress.ndim != 3 or self.hex_stress.shape[0] != K or self.hex_stress.shape[2] != 6:
                raise ValueError(f"snapshots: hex_stress has shape {self.hex_stress.shape}, expected [{K}, M, 6]")
        if self.bodies is not None and self.bodies.pitch.shape[0] != K:
            raise ValueError(f"snapshots: rigid bodies have {self.bodies.pitch.shape[0]} samples, expected {K}")

    @property
    def count(self) -> int:
        """Number of snapshots K."""
        return int(self.time.shape[0])

    @property
    def node_count(self) -> int:
        return int(self.node_u.shape[1])

    @property
    def hex_count(self) -> int | None:
        return None if self.hex_stress is None else int(self.hex_stress.shape[1])

    def every(self, n: int) -> "Snapshots":
        """Every n-th snapshot (the first one included)."""
        if n < 1:
            raise ValueError(f"every = {n} must be >= 1")
        return self.subset(slice(None, None, n))

    def subset(self, index) -> "Snapshots":
        return Snapshots(
            time=self.time[index],
            node_u=self.node_u[index],
            hex_stress=None if self.hex_stress is None else self.hex_stress[index],
            bodies=None if self.bodies is None else self.bodies.subset(index),
        )

    def check_mesh(self, mesh) -> None:
        """ValueError unless these snapshots are of ``mesh`` (a Mesh or a Model): the same node
        count and, where stresses were recorded, the same element count."""
        mesh = getattr(mesh, "mesh", mesh)
        if self.node_count != mesh.node_count:
            raise ValueError(f"snapshots have {self.node_count} nodes, the mesh {mesh.node_count} "
                             f"(snapshots of another run?)")
        if self.hex_stress is not None and self.hex_count != mesh.hex_count:
            raise ValueError(f"snapshots have stress of {self.hex_count} elements, the mesh {mesh.hex_count} "
                             f"(snapshots of another run?)")

    def after(self, earlier: "Snapshots") -> "Snapshots":
        """``earlier``'s snapshots before this one's first time, then this one's: the snapshots of a
        run resumed from a checkpoint, joined to those its first part wrote. ValueError if the two
        do not hold the same quantities of the same mesh and bodies."""
        if earlier.node_count != self.node_count or earlier.hex_count != self.hex_count:
            raise ValueError(f"snapshots to join differ: {earlier.node_count} and {self.node_count} nodes, "
                             f"stresses of {earlier.hex_count} and {self.hex_count} elements")
        if (earlier.bodies is None) != (self.bodies is None) or (
                self.bodies is not None and earlier.bodies.names != self.bodies.names):
            raise ValueError("snapshots to join differ in their rigid bodies")
        keep = np.flatnonzero(earlier.time < self.time[0]) if self.count else np.arange(earlier.count)
        head = earlier.subset(keep)

        def join(a, b):
            return np.concatenate([a, b.astype(a.dtype, copy=False)])

        bodies = None
        if self.bodies is not None:
            bodies = RigidBodyTracks(self.bodies.names, join(head.bodies.origin, self.bodies.origin),
                                     join(head.bodies.displacement, self.bodies.displacement),
                                     join(head.bodies.pitch, self.bodies.pitch))
        return Snapshots(time=join(head.time, self.time), node_u=join(head.node_u, self.node_u),
                         hex_stress=None if self.hex_stress is None else join(head.hex_stress, self.hex_stress),
                         bodies=bodies)

    def von_mises(self) -> np.ndarray | None:
        """Element von Mises stress [Pa], shape [K, M], or None."""
        return None if self.hex_stress is None else von_mises(self.hex_stress)

    def vertical_stress(self) -> np.ndarray | None:
        """Element σ_zz [Pa], shape [K, M], or None."""
        return None if self.hex_stress is None else vertical_stress(self.hex_stress)

    # -- files ------------------------------------------------------------------------------
    def save(self, path, merged_parts: int | None = None) -> Path:
        """Write ``.npz`` (layout in the module docstring) atomically (a temporary file, then
        renamed: a process killed while writing leaves the previous file); returns the path.
        ``merged_parts``: the run directory's part files this file holds (:func:`save_run_snapshots`)."""
        path = Path(path)
        data = {"format": np.array(SNAPSHOTS_FORMAT), "time": self.time, "node_u": self.node_u}
        if merged_parts is not None:
            data["merged_parts"] = np.array(int(merged_parts))
        if self.hex_stress is not None:
            data["hex_stress"] = self.hex_stress
        if self.bodies is not None:
            data["body_names"] = np.array(self.bodies.names, dtype=str)
            data["body_origin"] = self.bodies.origin
            data["body_displacement"] = self.bodies.displacement
            data["body_pitch"] = self.bodies.pitch
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name + ".tmp")
        with open(tmp, "wb") as f:
            np.savez_compressed(f, **data)
        tmp.replace(path)
        return path

    @classmethod
    def load(cls, path) -> "Snapshots":
        """Read a file written by :meth:`save`; ValueError naming the file if it is not one."""
        import zipfile
        import zlib

        with open_npz(path, "snapshots file") as z:
            fmt = str(z["format"]) if "format" in z else "?"
            if fmt != SNAPSHOTS_FORMAT:
                raise ValueError(f"{path}: not a warptrack snapshots file (format {fmt!r}, expected {SNAPSHOTS_FORMAT!r})")
            try:
                bodies = None
                if "body_names" in z:
                    bodies = RigidBodyTracks(
                        names=list(z["body_names"]), origin=z["body_origin"],
                        displacement=z["body_displacement"], pitch=z["body_pitch"],
                    )
                return cls(
                    time=z["time"], node_u=z["node_u"],
                    hex_stress=z["hex_stress"] if "hex_stress" in z else None, bodies=bodies,
                )
            except (KeyError, EOFError, zipfile.BadZipFile, zlib.error) as exc:  # a damaged member
                raise ValueError(f"{path}: not a readable snapshots file ({type(exc).__name__}: {exc})") from None


# -- the snapshots of a run directory ------------------------------------------------------------
# A run writes the snapshots recorded since its last checkpoint as a part file next to each periodic
# checkpoint (snapshots.part0001.npz, ...), so that a process killed outright (no signal it can
# handle) keeps them, and snapshots.npz, all of them, when it ends; that file notes the highest part
# number it holds (``merged_parts``) and the parts go. A part numbered above it (a killed run's, or
# one left by a kill between the two steps) comes after snapshots.npz.

RUN_SNAPSHOTS_FILE = SNAPSHOTS_FILE
PART_PREFIX, PART_SUFFIX = "snapshots.part", ".npz"


def snapshot_parts(run_dir) -> list[tuple[int, Path]]:
    """(number, path) of the part files in ``run_dir``, in number order."""
    parts = []
    for f in Path(run_dir).glob(f"{PART_PREFIX}*{PART_SUFFIX}"):
        digits = f.name[len(PART_PREFIX):-len(PART_SUFFIX)]
        if digits.isdigit():
            parts.append((int(digits), f))
    return sorted(parts)


def _merged_parts(path: Path) -> int:
    """The highest part number snapshots.npz at ``path`` holds (0: none, or no such file)."""
    if not path.exists():
        return 0
    with open_npz(path, "snapshots file") as z:
        return int(z["merged_parts"]) if "merged_parts" in z.files else 0


def _last_part_number(run_dir: Path) -> int:
    """The highest part number in ``run_dir``, on disk or held by snapshots.npz; a damaged
    snapshots.npz counts as holding none (it does not stop a run from writing its own)."""
    try:
        merged = _merged_parts(run_dir / RUN_SNAPSHOTS_FILE)
    except ValueError:
        merged = 0
    return max([n for n, _ in snapshot_parts(run_dir)] + [merged])


def save_snapshot_part(run_dir, snapshots: Snapshots) -> Path:
    """Write ``snapshots`` as the next part file of ``run_dir`` (numbered after every part there
    and every part snapshots.npz holds); returns its path."""
    run_dir = Path(run_dir)
    return snapshots.save(run_dir / f"{PART_PREFIX}{_last_part_number(run_dir) + 1:04d}{PART_SUFFIX}")


def save_run_snapshots(run_dir, snapshots: Snapshots) -> Path:
    """Write ``snapshots`` (all of the run's) as ``run_dir``/snapshots.npz, then delete the part
    files it replaces; returns its path."""
    run_dir = Path(run_dir)
    parts = snapshot_parts(run_dir)
    path = snapshots.save(run_dir / RUN_SNAPSHOTS_FILE, merged_parts=_last_part_number(run_dir))
    for _, f in parts:
        f.unlink(missing_ok=True)
    return path


def load_run_snapshots(run_dir) -> Snapshots | None:
    """The snapshots a run in ``run_dir`` wrote: snapshots.npz joined with the part files numbered
    after those it holds (each from its first time on, :meth:`Snapshots.after`); None if there are
    none. ValueError if the files do not join (snapshots of different meshes)."""
    run_dir = Path(run_dir)
    full = run_dir / RUN_SNAPSHOTS_FILE
    data, merged = (Snapshots.load(full), _merged_parts(full)) if full.exists() else (None, 0)
    for n, f in snapshot_parts(run_dir):
        if n > merged:
            part = Snapshots.load(f)
            data = part if data is None else part.after(data)
    return data


def save_snapshots(path, snapshots: Snapshots) -> Path:
    """Write ``snapshots`` to ``path`` (``.npz``)."""
    return snapshots.save(path)


def load_snapshots(path) -> Snapshots:
    """Read snapshots written by :func:`save_snapshots`."""
    return Snapshots.load(path)


# -- the device recorder --------------------------------------------------------------------------

class SnapshotRecorder:
    """Copies ``state.node_u`` (and ``state.hex_stress``) into preallocated device buffers.

    Usage::

        rec = SnapshotRecorder(model, every=10, capacity=steps // 10 + 1)
        rec.maybe_record(state, 0)
        for n in range(1, steps + 1):
            solver.step(state, next_state, control, dt); state, next_state = next_state, state
            rec.maybe_record(state, n)          # kernel launches only, every 10th step
        snaps = rec.to_numpy()                  # one synchronisation, at the end

    Device memory: capacity × (12 N + 24 M + 8) bytes (node_u float32 vec3, stress float32 vec6,
    time float64).

    Args:
        model: the :class:`~warptrack.model.Model` whose states are recorded.
        every: :meth:`maybe_record` records when ``step % every == 0``.
        capacity: number of slots K; recordings beyond it are dropped (and counted).
        record_stress: allocate and record the element stress. ``None``: decide at the first
            :meth:`record` from whether that state records stress (the buffer is allocated then, so
            make the first recording outside a graph capture).
    """

    def __init__(self, model, every: int = 1, capacity: int = 1, record_stress: bool | None = None):
        if every < 1:
            raise ValueError(f"SnapshotRecorder: every = {every} must be >= 1")
        if capacity < 1:
            raise ValueError(f"SnapshotRecorder: capacity = {capacity} must be >= 1")
        self.model = model
        self.every = int(every)
        self.capacity = int(capacity)
        d = model.device
        self.slot = wp.zeros(1, dtype=wp.int32, device=d)
        self.time = wp.zeros(self.capacity, dtype=wp.float64, device=d)
        self.node_u = wp.zeros((self.capacity, model.node_count), dtype=wp.vec3, device=d)
        self.hex_stress = None
        self.record_stress = record_stress
        if record_stress:
            self._allocate_stress()
        self.launch_count = 0
        """Recordings launched from the host (graph replays are not counted here; the device
        counter read by :meth:`to_numpy` is)."""

    def _allocate_stress(self):
        self.hex_stress = wp.zeros((self.capacity, self.model.hex_count), dtype=vec6, device=self.model.device)

    def memory_bytes(self) -> int:
        """Bytes held by the recorder's device buffers."""
        arrays = (self.slot, self.time, self.node_u, self.hex_stress)
        return sum(a.capacity for a in arrays if a is not None)

    def maybe_record(self, state, step: int) -> bool:
        """Record ``state`` if ``step % every == 0``; returns whether it did (host arithmetic only)."""
        if step % self.every != 0:
            return False
        self.record(state)
        return True

    def record(self, state) -> None:
        """Copy ``state`` into the next slot (kernel launches only, graph-capturable)."""
        has_stress = state.hex_stress.shape[0] > 0
        if self.record_stress is None:
            self.record_stress = has_stress
            if has_stress:
                self._allocate_stress()
        if self.record_stress and not has_stress:
            raise ValueError("SnapshotRecorder: record_stress is on but the state does not record stress "
                             "(create it with model.state(record_stress=True))")
        d = self.model.device
        if self.model.node_count:
            wp.launch(k_snapshots.store_vec3_snapshot, dim=self.model.node_count,
                      inputs=[state.node_u, self.slot], outputs=[self.node_u], device=d)
        if self.record_stress and self.model.hex_count:
            wp.launch(k_snapshots.store_vec6_snapshot, dim=self.model.hex_count,
                      inputs=[state.hex_stress, self.slot], outputs=[self.hex_stress], device=d)
        wp.launch(k_snapshots.advance_snapshot_slot, dim=1, inputs=[state.time],
                  outputs=[self.slot, self.time], device=d)
        self.launch_count += 1

    def reset(self) -> None:
        """Start again at slot 0 (buffers are overwritten by later recordings)."""
        self.slot.zero_()
        self.launch_count = 0

    def recorded_count(self) -> int:
        """Recordings made so far, dropped ones included (synchronises)."""
        return int(self.slot.numpy()[0])

    @property
    def dropped_count(self) -> int:
        """Recordings that found no free slot (synchronises)."""
        return max(0, self.recorded_count() - self.capacity)

    def to_numpy(self, start: int = 0) -> Snapshots:
        """Host copies of the recorded slots from slot ``start`` on (only those slots are copied;
        it waits for the device); later recordings do not change them."""
        k = min(self.recorded_count(), self.capacity)
        j = min(max(0, int(start)), k)
        stress = None
        if self.record_stress and self.hex_stress is not None:
            stress = self.hex_stress[j:k].numpy().reshape(k - j, self.model.hex_count, 6).copy()
        return Snapshots(
            time=self.time[j:k].numpy().copy(),
            node_u=self.node_u[j:k].numpy().reshape(k - j, self.model.node_count, 3).copy(),
            hex_stress=stress,
        )
