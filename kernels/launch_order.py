"""Programmatic dependent launch (PDL) on the device: a kernel that calls ``inputs_ready()``
as its first statement may be started by the GPU before the kernels it depends on have finished.

On sm_90 and later, ``griddepcontrol.wait`` holds the thread until every grid this launch depends
on through a programmatic graph edge has completed and its memory writes are visible; without such
an edge (an ordinary launch, a plain graph edge) it returns at once. ``griddepcontrol.
launch_dependents`` then lets the grids that depend on this one be launched while it runs, so
their start-up overlaps its work. Before sm_90 and on the CPU both compile to nothing.

A kernel calls it as the first statement of its body (after the docstring, before anything
else, ``wp.tid()`` included): nothing it reads before the call is guaranteed to be written.
The host's graph pass (``warptrack.launch_order``) gives a kernel node a programmatic incoming
edge only when its kernel's source has that form.
"""

import warp as wp


@wp.func_native("""
#if defined(__CUDA_ARCH__) && (__CUDA_ARCH__ >= 900)
    asm volatile("griddepcontrol.wait;" ::: "memory");
    asm volatile("griddepcontrol.launch_dependents;" ::: "memory");
#endif
""")
def inputs_ready():
    """Wait for the grids this one depends on (programmatic edges), then let its dependents launch."""
    ...
