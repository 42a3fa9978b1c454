"""Programmatic dependent launch (warptrack.launch_order): which kernels may start early, and that
a step loop whose edges were made programmatic computes the same numbers.

The safety rule is structural: an edge into a kernel becomes programmatic only when that kernel's
body starts with ``inputs_ready()`` (griddepcontrol.wait), so it reads nothing its predecessors
have not finished writing. The CPU tests check that rule on source text and on the kernel keys
Warp really assigns; the CUDA tests check the edited graph on a device.
"""

import numpy as np
import pytest
import warp as wp

from warptrack import launch_order, verification as V
from warptrack.builder import ModelBuilder, set_force_layout
from warptrack.case import RESULT_NEUTRAL_KEYS, Case, CaseError, case_from_dict
from warptrack.kernels import hex8 as k_hex8
from warptrack.kernels import integrate as k_integrate
from warptrack.kernels import linalg as k_linalg
from warptrack.materials import Material
from warptrack.model import Control
from warptrack.solver import ExplicitSolver, SolverConfig

SOURCE = '''
import warp as wp

@wp.kernel
def waits(a: wp.array(dtype=float)):
    """doc"""
    inputs_ready()
    a[0] = 1.0

@wp.kernel(enable_backward=False)
def reads_first(a: wp.array(dtype=float)):
    x = a[0]
    inputs_ready()

def not_a_kernel():
    inputs_ready()

def factory(K):
    @wp.kernel(enable_backward=False, module="unique")
    def inner(a: wp.array(dtype=float)):
        lo.inputs_ready()
        a[0] = 2.0
    return inner
'''


def test_waiting_kernels_found_in_source():
    """Only kernels whose first statement (after the docstring) is the wait qualify; a kernel in a
    factory gets Warp's key for a nested function."""
    assert launch_order.waiting_keys_in(SOURCE) == {"waits", "factory__locals__inner"}


def test_keys_are_warps_keys():
    """The keys read from source are the keys Warp gives the real kernels: the integrator and the
    element-force variants (factory kernels), a plain step kernel; the static solve's vector
    kernels do not wait and are not listed."""
    keys = launch_order.waiting_kernel_keys()
    kernels = [k_integrate.integrate_nodes_kernel(8), k_integrate.integrate_nodes_kernel(0),
               k_hex8.hex8_force_kernel(False, 1, False, True, gather=True, remainder=False, packed=True),
               k_hex8.hex8_force_kernel(True, 3, True, False, gather=False, remainder=True, packed=False),
               k_integrate.advance_time]
    for k in kernels:
        assert k.key in keys, k.key
    assert k_linalg.combine_operator.key not in keys


def test_function_names_map_to_keys(device):
    """A compiled kernel's CUDA function name (``<key>_<hash8>_cuda_kernel_forward``, built by Warp's
    codegen) gives back its key; names Warp did not generate give None."""
    from warp._src import codegen

    k = k_integrate.advance_time
    t = wp.zeros(1, dtype=wp.float64, device=device)
    wp.launch(k, dim=1, inputs=[t, 1.0], outputs=[t], device=device)  # loads: the kernel gets its hash
    assert launch_order.key_of_function_name(codegen.cuda_kernel_forward_name(k)) == k.key
    assert launch_order.key_of_function_name("memset_kernel") is None
    assert launch_order.key_of_function_name("advance_time_cuda_kernel_forward") is None


def test_not_supported_below_sm90_code(device):
    """Where Warp compiles PTX for an older architecture than the card's (here forced with
    ``ptx_target_arch = 75``), inputs_ready() compiles to nothing, so no edge may be made
    programmatic even on an sm_90 card."""
    if not device.startswith("cuda"):
        pytest.skip("needs a CUDA device")
    d = wp.get_device(device)
    saved = wp.config.ptx_target_arch, wp.config.cuda_output
    try:
        wp.config.ptx_target_arch, wp.config.cuda_output = 75, "ptx"
        assert d.get_cuda_compile_arch() == 75
        assert not launch_order.supported(d)
    finally:
        wp.config.ptx_target_arch, wp.config.cuda_output = saved


def test_config_and_case_key():
    """The switch is a bool at both boundaries and a result-neutral case key."""
    with pytest.raises(ValueError, match="programmatic_launch"):
        SolverConfig(programmatic_launch=1)
    assert "solver.programmatic_launch" in RESULT_NEUTRAL_KEYS
    assert case_from_dict({"solver": {"programmatic_launch": False}}).programmatic_launch is False
    assert Case().programmatic_launch is True
    with pytest.raises(CaseError, match="solver.programmatic_launch"):
        case_from_dict({"solver": {"programmatic_launch": "yes"}})


def test_not_used_off_cuda():
    """On the CPU nothing is edited and a request to edit is refused by name."""
    model, _, _ = V.cantilever((4, 1, 1), "cpu")
    solver = ExplicitSolver(model)
    assert not solver.programmatic_launch_used
    assert solver.prepare_graph(object()) == {}
    with pytest.raises(RuntimeError, match="sm_90"):
        launch_order.make_programmatic(type("G", (), {"device": wp.get_device("cpu"), "graph_exec": None})())


def _loop(solver, a, b, dt, pairs, programmatic):
    with wp.ScopedCapture(device=solver.model.device) as cap:
        for _ in range(pairs):
            solver.step(a, b, Control(gravity=(0.0, 0.0, -9.81)), dt)
            solver.step(b, a, Control(gravity=(0.0, 0.0, -9.81)), dt)
    counts = launch_order.make_programmatic(cap.graph) if programmatic else {}
    for _ in range(3):
        wp.capture_launch(cap.graph)
    return counts


def _block(device):
    """A clamped elastic block with no loads and no node forces (as bench_step's)."""
    b = ModelBuilder()
    b.add_material(Material(name="soil", density=1800.0, youngs_modulus=2.3e7, poisson=0.45))
    b.add_block("block", (0, 0, 0), (0.8, 0.2, 0.1), (8, 2, 1), 0)
    b.fix(b.add_node_set("bottom", where=lambda x, y, z: z < 1e-9))
    return b.finalize(device)


@pytest.mark.parametrize("model_kind,layout", [("cantilever", "padded"), ("cantilever", "builder"),
                                               ("block", "builder")])
def test_programmatic_loop_same_bits(device, model_kind, layout):
    """A captured loop of 20 steps gives the same bits with and without programmatic edges: the
    gather assembly has no atomics (the cantilever's tip load is added by its own kernel, on a
    side stream), so the GPU result is deterministic and a read of a value before its writer
    finished would likely show as a difference (exact comparison, no tolerance; a race depends
    on timing, so this is a check, not a proof: the proof is the structural rule). Every kernel → kernel
    edge is changed (all step kernels wait). The graph has a bounded number of edges per step:
    a side stream without work is not forked (before, its capture dependencies piled up and 100
    steps of the block had 5,149 edges): the block's step is element kernel → integrator (2 per
    step); the cantilever's adds the load kernel on a side stream, which depends on the fork (the
    previous integrator) and on its stream's previous kernel (a capture merges a stream's
    dependencies with the event's), and the integrator on it: 5 per step."""
    if not (device.startswith("cuda") and launch_order.supported(device)):
        pytest.skip("programmatic launch needs an sm_90+ CUDA device")
    if model_kind == "cantilever":
        model, _, _ = V.cantilever((20, 2, 2), device)
    else:
        model = _block(device)
    if layout == "padded":
        set_force_layout(model, "padded")
    solver = ExplicitSolver(model, SolverConfig(force_assembly="gather"))
    assert solver.streams_used == 3  # the default 4 streams: two node-force streams, one group
    # the solver applies the edges itself only to a one-stream step (the block's, not the
    # cantilever's with its load kernel on a side stream); the test applies them to both
    assert solver.programmatic_launch_used == (model_kind == "block")
    dt = solver.stable_dt()
    runs = []
    for programmatic in (False, True):
        a, b = model.state(), model.state()
        a.node_v.fill_(wp.vec3(0.0, 0.0, 0.1))
        counts = _loop(solver, a, b, dt, 10, programmatic)
        runs.append((a.node_u.numpy(), a.node_v.numpy(), a.node_u_lo.numpy(), counts))
    assert np.abs(runs[0][0]).max() > 0
    for x, y in zip(runs[0][:3], runs[1][:3]):
        assert np.array_equal(x, y)
    counts, steps = runs[1][3], 20
    assert counts["programmatic"] == counts["kernel_edges"] == counts["edges"]
    per_step = 5 if model_kind == "cantilever" else 2  # exactly 97 and 39 edges, as derived above
    assert 2 * steps - 2 <= counts["edges"] <= steps * per_step


def test_edge_into_kernel_that_does_not_wait_kept(device):
    """advance_time (waits) → combine_operator (does not) → advance_time: only the second edge is
    made programmatic; the graph then runs and gives the same values as without the edit."""
    if not (device.startswith("cuda") and launch_order.supported(device)):
        pytest.skip("programmatic launch needs an sm_90+ CUDA device")
    n = 256
    out = []
    for programmatic in (False, True):
        t = wp.zeros(1, dtype=wp.float64, device=device)
        free = wp.full(n, wp.vec3(1.0), dtype=wp.vec3, device=device)
        x = wp.full(n, wp.vec3(2.0), dtype=wp.vec3, device=device)
        z = wp.zeros(n, dtype=wp.vec3, device=device)
        with wp.ScopedCapture(device=device) as cap:
            wp.launch(k_integrate.advance_time, dim=1, inputs=[t, 0.5], outputs=[t], device=device)
            wp.launch(k_linalg.combine_operator, dim=n, inputs=[free, x, x, 1.0, 3.0], outputs=[z], device=device)
            wp.launch(k_integrate.advance_time, dim=1, inputs=[t, 0.25], outputs=[t], device=device)
        if programmatic:
            counts = launch_order.make_programmatic(cap.graph)
            assert counts == {"edges": 2, "kernel_edges": 2, "programmatic": 1}
        wp.capture_launch(cap.graph)
        out.append((t.numpy()[0], z.numpy()))
        with pytest.raises(RuntimeError, match="instantiated"):
            launch_order.make_programmatic(cap.graph)
    assert out[0][0] == out[1][0] == 0.75
    assert np.array_equal(out[0][1], out[1][1])
    assert np.all(out[1][1] == 4.0)  # z = α·(−x)·free + β·x = −2 + 6


def test_chain_policy_leaves_forks_and_joins(device):
    """A diamond of four advance_time kernels over two streams (fork after the first, join before
    the last): "all" makes its four edges programmatic, "chain" none of them (each is a fork or a
    join), and both graphs give the same time (0.5 + 0.25 + 0.125 + 1.0 on two clocks)."""
    if not (device.startswith("cuda") and launch_order.supported(device)):
        pytest.skip("programmatic launch needs an sm_90+ CUDA device")
    side = wp.Stream(device)
    for edges, expected in (("all", 4), ("chain", 0)):
        t = wp.zeros(1, dtype=wp.float64, device=device)
        s = wp.zeros(1, dtype=wp.float64, device=device)
        u = wp.zeros(1, dtype=wp.float64, device=device)
        with wp.ScopedCapture(device=device) as cap:
            main = wp.get_stream(device)
            wp.launch(k_integrate.advance_time, dim=1, inputs=[t, 0.5], outputs=[t], device=device)
            side.wait_stream(main)
            with wp.ScopedStream(side, sync_enter=False):
                wp.launch(k_integrate.advance_time, dim=1, inputs=[t, 0.25], outputs=[s], device=device)
            wp.launch(k_integrate.advance_time, dim=1, inputs=[t, 0.125], outputs=[u], device=device)
            main.wait_stream(side)
            wp.launch(k_integrate.advance_time, dim=1, inputs=[s, 1.0], outputs=[s], device=device)
        counts = launch_order.make_programmatic(cap.graph, edges=edges)
        assert counts == {"edges": 4, "kernel_edges": 4, "programmatic": expected}
        wp.capture_launch(cap.graph)
        assert (t.numpy()[0], u.numpy()[0], s.numpy()[0]) == (0.5, 0.625, 1.75)
