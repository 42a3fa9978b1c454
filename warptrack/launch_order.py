"""Programmatic dependent launch for captured step loops: the next kernel starts while the one
before it finishes.

In a CUDA graph every kernel node normally waits for its predecessors to finish, and the GPU
then spends about a microsecond starting it (benchmarks/NOTES.md §34: 2.1 µs per step for two
one-thread kernels). On sm_90 and later an edge between two kernel nodes can be made
*programmatic*: the dependent grid is launched as soon as every block of the one before it has
signalled (``griddepcontrol.launch_dependents``), and each of its threads then waits in
``griddepcontrol.wait`` until the grids before it have completed and their writes are visible.
The start-up of one kernel thus overlaps the end of the one before.

That is safe only for a kernel that waits before it reads or writes anything, so
:func:`make_programmatic` changes an edge only where the dependent node's kernel was written
that way: its body starts with ``inputs_ready()`` (:mod:`warptrack.kernels.launch_order`),
which is read from the kernel's source (:func:`waiting_kernel_keys`) and matched by Warp's key
in the node's function name. Every other edge (from or to a copy or a memset, into a kernel of
Warp's own or one of ours that does not wait) is left as it is; the kernel an edge comes from
need not wait. Limitation: the match is by key, so a kernel defined outside warptrack (in a
model extension, say) with the same qualified name as one of ours (``advance_time``) would be
taken for it; the solver applies the edges only to a one-stream step, which a model with an
extension has only with ``streams = 1``. The results are the same numbers: the ordering of
every read and write is kept, only the launch overlaps.

The pass edits the graph that ``wp.capture_end`` returns, before Warp instantiates it at the
first ``wp.capture_launch``. It calls the CUDA driver (``cuGraphGetEdges`` and friends, CUDA
12.3+) through ctypes.
"""

from __future__ import annotations

import ast
import ctypes
import functools
import inspect
import re

import warp as wp

#: CUgraphNodeType of a kernel node, and the edge data of a programmatic edge (cuda.h)
_NODE_TYPE_KERNEL = 0
_PORT_PROGRAMMATIC = 1
_DEPENDENCY_PROGRAMMATIC = 1
#: the first compute capability with griddepcontrol
MIN_ARCH = 90

#: which eligible edges :func:`make_programmatic` changes by default: "all", or "chain" (only an
#: edge whose source has no other dependent and whose destination no other dependency: the
#: links of one stream's chain, not a fork or a join between streams)
EDGES = "all"

_WARP_NAME = re.compile(r"^(?P<key>.+)_[0-9a-f]{8}_cuda_kernel_forward$")


class _EdgeData(ctypes.Structure):
    _fields_ = [("from_port", ctypes.c_ubyte), ("to_port", ctypes.c_ubyte), ("type", ctypes.c_ubyte),
                ("reserved", ctypes.c_ubyte * 5)]


def _kernel_sources():
    from . import kernels as _k
    import importlib
    import pkgutil

    for info in pkgutil.iter_modules(_k.__path__):
        module = importlib.import_module(f"{_k.__name__}.{info.name}")
        yield inspect.getsource(module)


def _is_kernel(node: ast.FunctionDef) -> bool:
    for d in node.decorator_list:
        target = d.func if isinstance(d, ast.Call) else d
        if isinstance(target, ast.Attribute) and target.attr == "kernel":
            return True
    return False


def _is_call_to(stmt, name: str) -> bool:
    if not (isinstance(stmt, ast.Expr) and isinstance(stmt.value, ast.Call)):
        return False
    f = stmt.value.func
    return (isinstance(f, ast.Name) and f.id == name) or (isinstance(f, ast.Attribute) and f.attr == name)


def starts_with_wait(func: ast.FunctionDef) -> bool:
    """Whether a kernel's body begins (after its docstring) with ``inputs_ready()``."""
    body = list(func.body)
    if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant) \
            and isinstance(body[0].value.value, str):
        body = body[1:]
    return bool(body) and _is_call_to(body[0], "inputs_ready")


def waiting_keys_in(source: str) -> set[str]:
    """Warp keys of the kernels in ``source`` whose body starts with ``inputs_ready()``. A kernel
    defined inside a factory function gets Warp's key for it, its qualified name with ``.`` and
    ``<``/``>`` written as ``_`` (``_make_x.<locals>.k`` → ``_make_x__locals__k``)."""
    keys = set()

    def visit(node, scope):
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef)):
                qual = scope + [child.name]
                if _is_kernel(child) and starts_with_wait(child):
                    keys.add(re.sub(r"[.<>]", "_", ".".join(qual)))
                visit(child, qual + ["<locals>"])
            elif isinstance(child, ast.ClassDef):
                visit(child, scope + [child.name])
            else:
                visit(child, scope)

    visit(ast.parse(source), [])
    return keys


@functools.cache
def waiting_kernel_keys() -> frozenset[str]:
    """Warp keys of every kernel in ``warptrack.kernels`` that starts by waiting for its inputs."""
    keys = set()
    for source in _kernel_sources():
        keys |= waiting_keys_in(source)
    return frozenset(keys)


def key_of_function_name(name: str) -> str | None:
    """The Warp kernel key in a CUDA function name ``<key>_<hash8>_cuda_kernel_forward``, or None
    for a function Warp did not generate from a kernel."""
    m = _WARP_NAME.match(name)
    return m.group("key") if m else None


def supported(device) -> bool:
    """Whether ``device`` can run programmatic edges: a CUDA device of sm_90 or later, for which
    Warp also compiles sm_90+ code, whose driver exports the CUDA 12.3 graph-edge calls."""
    d = wp.get_device(device)
    # the arch Warp compiles for, not the card's: with PTX it can be lower (wp.config.
    # ptx_target_arch, or the oldest GPU of the machine), and below sm_90 inputs_ready()
    # compiles to nothing, so a programmatic edge would let a kernel read too early
    if not d.is_cuda or d.arch < MIN_ARCH or (d.get_cuda_compile_arch() or 0) < MIN_ARCH:
        return False
    try:
        _driver()
    except (OSError, AttributeError):
        return False
    return True


@functools.cache
def _driver():
    cu = ctypes.CDLL("libcuda.so.1")
    p, sz = ctypes.c_void_p, ctypes.c_size_t
    cu.cuGraphGetEdges_v2.argtypes = [p, ctypes.POINTER(p), ctypes.POINTER(p), ctypes.POINTER(_EdgeData),
                                      ctypes.POINTER(sz)]
    cu.cuGraphRemoveDependencies_v2.argtypes = [p, ctypes.POINTER(p), ctypes.POINTER(p),
                                                ctypes.POINTER(_EdgeData), sz]
    cu.cuGraphAddDependencies_v2.argtypes = [p, ctypes.POINTER(p), ctypes.POINTER(p),
                                             ctypes.POINTER(_EdgeData), sz]
    cu.cuGraphNodeGetType.argtypes = [p, ctypes.POINTER(ctypes.c_int)]
    cu.cuGraphKernelNodeGetParams_v2.argtypes = [p, p]
    cu.cuFuncGetName.argtypes = [ctypes.POINTER(ctypes.c_char_p), p]
    cu.cuKernelGetName.argtypes = [ctypes.POINTER(ctypes.c_char_p), p]
    return cu


def _check(result: int, call: str) -> None:
    if result != 0:
        raise RuntimeError(f"{call} failed with CUresult {result}")


def _kernel_name(cu, node) -> str | None:
    """Name of the function a kernel node launches (CUDA_KERNEL_NODE_PARAMS_v2: ``func`` at offset
    0, ``kern`` at offset 56)."""
    params = (ctypes.c_ubyte * 256)()
    _check(cu.cuGraphKernelNodeGetParams_v2(node, ctypes.addressof(params)), "cuGraphKernelNodeGetParams")
    func = ctypes.c_void_p.from_buffer(params, 0).value
    kern = ctypes.c_void_p.from_buffer(params, 56).value
    name = ctypes.c_char_p()
    if func:
        _check(cu.cuFuncGetName(ctypes.byref(name), func), "cuFuncGetName")
    elif kern:
        _check(cu.cuKernelGetName(ctypes.byref(name), kern), "cuKernelGetName")
    else:
        return None
    return name.value.decode() if name.value else None


def make_programmatic(graph, device=None, edges: str | None = None) -> dict:
    """Make every kernel → kernel edge of a captured, not yet launched ``graph`` (``wp.Graph``
    from ``wp.capture_end``/``wp.ScopedCapture``) programmatic where the dependent kernel waits
    for its inputs (``edges``: "all" or "chain", see :data:`EDGES`). Returns counts: ``edges``
    (all), ``kernel_edges`` (between two kernel nodes) and ``programmatic`` (changed). A device
    without the feature, or a graph already instantiated, is refused with a RuntimeError naming
    the reason."""
    d = wp.get_device(device if device is not None else graph.device)
    if not supported(d):
        raise RuntimeError(f"programmatic launch needs a CUDA device of sm_{MIN_ARCH}+ and a CUDA 12.3+ "
                           f"driver; {d} has neither or not both")
    if graph.graph_exec is not None:
        raise RuntimeError("programmatic launch: the graph was already instantiated (launched); "
                           "apply make_programmatic right after the capture")
    edges = EDGES if edges is None else edges
    if edges not in ("all", "chain"):
        raise ValueError(f"edges = {edges!r} is not one of 'all', 'chain'")
    cu = _driver()
    waiting = waiting_kernel_keys()
    with d.context_guard:
        n = ctypes.c_size_t(0)
        _check(cu.cuGraphGetEdges_v2(graph.graph, None, None, None, ctypes.byref(n)), "cuGraphGetEdges")
        count = n.value
        src = (ctypes.c_void_p * count)()
        dst = (ctypes.c_void_p * count)()
        data = (_EdgeData * count)()
        _check(cu.cuGraphGetEdges_v2(graph.graph, src, dst, data, ctypes.byref(n)), "cuGraphGetEdges")
        types, names = {}, {}

        def node_type(node):
            if node not in types:
                t = ctypes.c_int(-1)
                _check(cu.cuGraphNodeGetType(node, ctypes.byref(t)), "cuGraphNodeGetType")
                types[node] = t.value
            return types[node]

        def waits(node):
            if node not in names:
                name = _kernel_name(cu, node)
                names[node] = name is not None and key_of_function_name(name) in waiting
            return names[node]

        out_degree, in_degree = {}, {}
        for j in range(count):
            out_degree[src[j]] = out_degree.get(src[j], 0) + 1
            in_degree[dst[j]] = in_degree.get(dst[j], 0) + 1
        kernel_edges = changed = 0
        for j in range(count):
            a, b = src[j], dst[j]
            if node_type(a) != _NODE_TYPE_KERNEL or node_type(b) != _NODE_TYPE_KERNEL:
                continue
            kernel_edges += 1
            if data[j].type != 0 or data[j].from_port != 0 or not waits(b):
                continue
            if edges == "chain" and (out_degree[a] != 1 or in_degree[b] != 1):
                continue
            fa, fb = (ctypes.c_void_p * 1)(a), (ctypes.c_void_p * 1)(b)
            old = (_EdgeData * 1)(data[j])
            new = (_EdgeData * 1)(_EdgeData(_PORT_PROGRAMMATIC, 0, _DEPENDENCY_PROGRAMMATIC))
            _check(cu.cuGraphRemoveDependencies_v2(graph.graph, fa, fb, old, 1), "cuGraphRemoveDependencies")
            result = cu.cuGraphAddDependencies_v2(graph.graph, fa, fb, new, 1)
            if result != 0:  # put the plain edge back: the graph must keep every dependency
                _check(cu.cuGraphAddDependencies_v2(graph.graph, fa, fb, old, 1), "cuGraphAddDependencies")
                _check(result, "cuGraphAddDependencies (programmatic)")
            changed += 1
    return {"edges": count, "kernel_edges": kernel_edges, "programmatic": changed}
