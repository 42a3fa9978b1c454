"""Small benchmark harness: environment record, timing of captured step loops, JSON output."""

from __future__ import annotations

import json
import platform
import subprocess
import time
from pathlib import Path

import warp as wp


def git_commit() -> str:
    """Short commit of the code the benchmarks run: a ``COMMIT`` file at the tree's root (written
    with the tree when it is exported without its git metadata, as for the device machine, whose
    copy of the git metadata can be older than the files), else the checkout's HEAD ("" outside
    a checkout)."""
    stamp = Path(__file__).parent.parent / "COMMIT"
    if stamp.is_file():
        return stamp.read_text().strip()
    try:
        return subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                              cwd=Path(__file__).parent).stdout.strip()
    except OSError:
        return ""


def environment(device) -> dict:
    d = wp.get_device(device)
    commit = git_commit()
    return {
        "device": str(d),
        "device_name": d.name,
        "warp_version": wp.config.version,
        "git_commit": commit,
        "python": platform.python_version(),
        "host": platform.node(),
    }


def time_steps(step_pair, device, steps: int, use_graph: bool = True, prepare=None) -> dict:
    """Time ``steps`` steps; ``step_pair()`` advances two steps (a→b, b→a). On CUDA the loop
    is captured once as a graph of `chunk` step pairs and launched repeatedly; ``prepare(graph)``
    (e.g. ``ExplicitSolver.prepare_graph``) edits the captured graph before its first launch and
    returns counts, reported as ``programmatic``."""
    d = wp.get_device(device)
    pairs = max(1, steps // 2)
    if d.is_cuda and use_graph:
        chunk = min(pairs, 50)
        with wp.ScopedCapture(device=d) as cap:
            for _ in range(chunk):
                step_pair()
        edited = prepare(cap.graph) if prepare is not None else {}
        wp.capture_launch(cap.graph)  # warm-up
        wp.synchronize_device(d)
        launches = max(1, pairs // chunk)
        t0 = time.perf_counter()
        for _ in range(launches):
            wp.capture_launch(cap.graph)
        wp.synchronize_device(d)
        elapsed = time.perf_counter() - t0
        n = 2 * chunk * launches
    else:
        edited = {}
        step_pair()
        wp.synchronize_device(d)
        t0 = time.perf_counter()
        for _ in range(pairs):
            step_pair()
        wp.synchronize_device(d)
        elapsed = time.perf_counter() - t0
        n = 2 * pairs
    return {"steps": n, "wall_s": elapsed, "ms_per_step": 1e3 * elapsed / n, "graph": bool(d.is_cuda and use_graph),
            "programmatic": edited}


def write_json(path, payload) -> None:
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    Path(path).write_text(json.dumps(payload, indent=2))
    print(json.dumps(payload, indent=2))
