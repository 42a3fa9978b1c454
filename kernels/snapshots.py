"""Copy a state's fields into slot k of preallocated snapshot buffers, on the device.

The slot index lives in a one-entry device counter, so recording needs no host synchronisation and
a loop of steps plus recordings can be captured into a CUDA graph: each replay writes the next
slot. The store kernels read the counter; :func:`advance_snapshot_slot` (launched after them on the
same stream) writes the time and increments it. Slots at or beyond the buffers' first dimension are
not written, but the counter still counts them, so the host can report dropped snapshots.
"""

import warp as wp

from .hex8 import vec6
from .launch_order import inputs_ready

wp.set_module_options({"enable_backward": False})


@wp.kernel
def store_vec3_snapshot(
    # State in:
    value_in: wp.array(dtype=wp.vec3),
    slot_in: wp.array(dtype=wp.int32),
    # Data out:
    buffer_out: wp.array2d(dtype=wp.vec3),
):
    """buffer_out[slot, i] = value_in[i] (one thread per entity)."""
    inputs_ready()  # programmatic launch: nothing is read before this
    i = wp.tid()
    k = slot_in[0]
    if k < buffer_out.shape[0]:
        buffer_out[k, i] = value_in[i]


@wp.kernel
def store_vec6_snapshot(
    # State in:
    value_in: wp.array(dtype=vec6),
    slot_in: wp.array(dtype=wp.int32),
    # Data out:
    buffer_out: wp.array2d(dtype=vec6),
):
    """buffer_out[slot, i] = value_in[i] (one thread per entity)."""
    inputs_ready()  # programmatic launch: nothing is read before this
    i = wp.tid()
    k = slot_in[0]
    if k < buffer_out.shape[0]:
        buffer_out[k, i] = value_in[i]


@wp.kernel
def advance_snapshot_slot(
    # State in:
    time_in: wp.array(dtype=wp.float64),
    # Data out:
    slot_inout: wp.array(dtype=wp.int32),
    time_out: wp.array(dtype=wp.float64),
):
    """time_out[slot] = time_in[0] (if the slot exists), then slot += 1 (one thread)."""
    inputs_ready()  # programmatic launch: nothing is read before this
    k = slot_inout[0]
    if k < time_out.shape[0]:
        time_out[k] = time_in[0]
    slot_inout[0] = k + 1
