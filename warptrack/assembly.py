"""Block assembly of the element forces (``SolverConfig.force_assembly = "block"``).

The gather assembly writes 8 corner forces per element and the integrator sums each node's
corners: 8 × 12 bytes written and read again per element, plus an 8-entry incidence list. The
block assembly sums inside the element kernel first. The elements of a group are cut, in their
launch order, into chunks of B (the CUDA block); a block keeps its chunk's corner forces in
shared memory and sums them per node of the chunk into one *partial* force. The integrator then
gathers each node's partials, one per chunk that touches the node. On the track meshes a chunk of
128 elements touches about 2.5 nodes per element, so the forces that go through global memory
drop from 8 to about 2.5 per element. Every sum runs in a fixed order (the plan's), so results
are bit-reproducible, like the gather's, and equal to them within float32 summation-order
rounding.

:func:`block_plan` builds the plan on the host (numpy); :class:`BlockAssembly` holds it on the
device with the partial-force buffer.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import warp as wp


@dataclass
class BlockPlan:
    """Host arrays of a block assembly for one block size ``block`` (B).

    Attributes:
        block: elements per chunk (the kernel's threads per block) [-].
        chunk_partial_start: per element group, (chunks + 1) first partial of each chunk (global
            partial numbering: the groups' partials follow each other).
        partial_corner_start: (P + 1) first entry of each partial in ``partial_corner``.
        partial_corner: the chunk's corners summed into each partial, coded a·B + lane (int16).
        partial_node: (P) node of each partial.
        node_partial_start: (N + 1) first entry of each node in ``node_partial_slot``.
        node_partial_slot: each node's partials, in increasing order (the integrator's gather).
    """

    block: int
    chunk_partial_start: list
    partial_corner_start: np.ndarray
    partial_corner: np.ndarray
    partial_node: np.ndarray
    node_partial_start: np.ndarray
    node_partial_slot: np.ndarray

    @property
    def partial_count(self) -> int:
        return int(self.partial_node.shape[0])


def block_plan(hexes: np.ndarray, groups: list, node_count: int, block: int) -> BlockPlan:
    """The block-assembly plan of elements ``hexes`` (M, 8) launched as ``groups`` (a list of
    element-id arrays, one kernel launch each) in chunks of ``block`` elements.

    Within a chunk the partials follow the node numbers and each partial's corners the order
    (lane, corner); a node's partials follow the chunks. Raises ValueError if ``block`` is
    outside [1, 1024] (the corner codes must fit int16: 8·1024 − 1)."""
    if not (isinstance(block, (int, np.integer)) and 1 <= block <= 1024):
        raise ValueError(f"block assembly: block = {block!r} is outside [1, 1024] (an integer)")
    hexes = np.asarray(hexes, dtype=np.int64)
    chunk_starts, corner_parts, code_parts, node_parts = [], [], [], []
    base = 0
    for ids in groups:
        ids = np.asarray(ids, dtype=np.int64)
        n = ids.shape[0]
        pos = np.arange(n)
        chunk = np.repeat(pos // block, 8)  # (n·8): corner (lane, a) in row-major order
        lane = np.repeat(pos % block, 8)
        corner = np.tile(np.arange(8), n)
        node = hexes[ids].ravel()
        key = chunk * node_count + node
        uniq, inverse = np.unique(key, return_inverse=True)  # sorted: by chunk, then node
        order = np.argsort(inverse, kind="stable")  # each partial's corners in (lane, a) order
        corner_parts.append(np.bincount(inverse, minlength=uniq.shape[0]))
        code_parts.append((corner * block + lane)[order])
        node_parts.append(uniq % node_count)
        n_chunks = -(-n // block)
        first = np.searchsorted(uniq // node_count, np.arange(n_chunks + 1))
        chunk_starts.append((base + first).astype(np.int32))
        base += uniq.shape[0]
    counts = np.concatenate(corner_parts) if corner_parts else np.zeros(0, np.int64)
    partial_corner_start = np.concatenate([[0], np.cumsum(counts)]).astype(np.int32)
    partial_corner = (np.concatenate(code_parts) if code_parts else np.zeros(0)).astype(np.int16)
    partial_node = (np.concatenate(node_parts) if node_parts else np.zeros(0)).astype(np.int64)
    by_node = np.argsort(partial_node, kind="stable")
    start = np.zeros(node_count + 1, dtype=np.int64)
    np.add.at(start, partial_node + 1, 1)
    return BlockPlan(
        block=int(block), chunk_partial_start=chunk_starts, partial_corner_start=partial_corner_start,
        partial_corner=partial_corner, partial_node=partial_node.astype(np.int32),
        node_partial_start=np.cumsum(start).astype(np.int32), node_partial_slot=by_node.astype(np.int32),
    )


class BlockAssembly:
    """A :class:`BlockPlan` on the device, with its partial-force buffer [N] (written by the
    element kernel, read by the integrator)."""

    def __init__(self, plan: BlockPlan, device):
        def arr(a, dtype):
            return wp.array(np.ascontiguousarray(a), dtype=dtype, device=device)

        self.plan = plan
        self.block = plan.block
        self.chunk_partial_start = [arr(c, wp.int32) for c in plan.chunk_partial_start]
        self.partial_corner_start = arr(plan.partial_corner_start, wp.int32)
        self.partial_corner = arr(plan.partial_corner, wp.int16)
        self.node_partial_start = arr(plan.node_partial_start, wp.int32)
        self.node_partial_slot = arr(plan.node_partial_slot, wp.int32)
        self.partials = wp.zeros(plan.partial_count, dtype=wp.vec3, device=device)


def block_size_for(device, requested: int) -> int:
    """The chunk size a block assembly can use on ``device``: ``requested`` on CUDA; on the CPU
    1 unless ``wp.config.enable_cpu_blocks`` is on (Warp's CPU runs one lane per block otherwise,
    and a chunk must be one block)."""
    dev = wp.get_device(device)
    if dev.is_cuda or getattr(wp.config, "enable_cpu_blocks", False):
        return int(requested)
    return 1


__all__ = ["BlockAssembly", "BlockPlan", "block_plan", "block_size_for"]
