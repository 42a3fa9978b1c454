"""The dynamic-run driver: preload, step loop with device-side probes, checkpoints, failure
handling, and the run directory (summary.json, histories, resolved case, plots).

A long run loses nothing: checkpoints every ``case.checkpoint_every`` seconds of wall time,
``resume=True`` continues from the last one, and Ctrl-C or an exception writes what was computed
(``status`` in summary.json says why it stopped). A non-finite displacement stops the run naming
the step, the node and its set.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import warp as wp

from .case import Case, dump_toml
from .kernels import probes as k_probes


class RunError(RuntimeError):
    """A run that cannot continue (non-finite state, runaway energy)."""


@dataclass
class ProbeSet:
    """What to record each sample: named columns of node DOFs (displacement and velocity), element
    stress components, connector forces (z) and extra device values (float64, e.g. vehicle ones).

    Column names: ``time``, then ``u:<name>`` per node probe, ``v:<name>`` per node probe,
    ``s:<name>`` per stress probe, ``f:<name>`` per connector probe, then ``extra_names``.
    """

    node_names: list[str] = field(default_factory=list)
    node_ids: list[int] = field(default_factory=list)
    node_dofs: list[int] = field(default_factory=list)
    hex_names: list[str] = field(default_factory=list)
    hex_ids: list[int] = field(default_factory=list)
    hex_components: list[int] = field(default_factory=list)
    connector_names: list[str] = field(default_factory=list)
    connector_ids: list[int] = field(default_factory=list)
    extra_names: list[str] = field(default_factory=list)

    def add_node(self, name, node, dof=2):
        self.node_names.append(name)
        self.node_ids.append(int(node))
        self.node_dofs.append(int(dof))

    def add_stress(self, name, hex_id, component=2):
        self.hex_names.append(name)
        self.hex_ids.append(int(hex_id))
        self.hex_components.append(int(component))

    def add_connector(self, name, connector):
        self.connector_names.append(name)
        self.connector_ids.append(int(connector))

    @property
    def columns(self) -> list[str]:
        return (["time"] + [f"u:{n}" for n in self.node_names] + [f"v:{n}" for n in self.node_names]
                + [f"s:{n}" for n in self.hex_names] + [f"f:{n}" for n in self.connector_names]
                + list(self.extra_names))


class Recorder:
    """Device history buffer [rows, columns] filled by :func:`record_probes` without host sync."""

    def __init__(self, model, probes: ProbeSet, rows: int, extra: wp.array | None = None):
        d = model.device
        self.model = model
        self.probes = probes
        self.extra = extra if extra is not None else wp.zeros(0, dtype=wp.float64, device=d)
        self.history = wp.zeros((rows, len(probes.columns)), dtype=wp.float64, device=d)
        self.count = wp.zeros(1, dtype=wp.int32, device=d)

        def ints(a):
            return wp.array(np.asarray(a, dtype=np.int32), dtype=wp.int32, device=d)

        self._node = ints(probes.node_ids)
        self._dof = ints(probes.node_dofs)
        self._hex = ints(probes.hex_ids)
        self._comp = ints(probes.hex_components)
        self._con = ints(probes.connector_ids)

    def record(self, state) -> None:
        wp.launch(k_probes.record_probes, dim=1,
                  inputs=[self._node, self._dof, self._hex, self._comp, self._con, state.time,
                          state.node_u, state.node_v, state.hex_stress, state.connector_force,
                          self.extra, self.count],
                  outputs=[self.history], device=self.model.device)
        wp.launch(k_probes.advance_counter, dim=1, inputs=[self.count], device=self.model.device)

    def to_numpy(self) -> np.ndarray:
        n = int(self.count.numpy()[0])
        return self.history.numpy()[: min(n, self.history.shape[0])]

    def restore(self, rows: np.ndarray) -> None:
        h = np.zeros(self.history.shape)
        h[: len(rows)] = rows
        self.history.assign(h)
        self.count.assign(np.array([len(rows)], dtype=np.int32))


def check_output_dir(out: Path, overwrite: bool, resume: bool) -> None:
    """Refuse to write into a directory holding another run unless told to."""
    if out.exists() and (out / "summary.json").exists() and not (overwrite or resume):
        raise ValueError(f"--out {out}: the directory holds another run (summary.json); pass --overwrite "
                         f"to replace it or --resume to continue it")
    out.mkdir(parents=True, exist_ok=True)


def first_bad_node(model, state) -> int:
    bad = wp.full(1, -1, dtype=wp.int32, device=model.device)
    wp.launch(k_probes.check_finite, dim=model.node_count, inputs=[state.node_u, bad], device=model.device)
    return int(bad.numpy()[0])


def node_set_of(model, node: int) -> str:
    names = [n for n, ids in model.mesh.node_sets.items() if n != "all" and node in set(ids.tolist())]
    return ", ".join(names) or "all"


def save_checkpoint(path: Path, step: int, state, history: np.ndarray) -> None:
    data = {f"state/{k}": v for k, v in state.to_numpy().items()}
    data["step"] = np.array(step)
    data["history"] = history
    tmp = path.with_suffix(".tmp.npz")
    np.savez(tmp, **data)
    tmp.replace(path)


def load_checkpoint(path: Path):
    with np.load(path) as f:
        state = {k[len("state/"):]: f[k] for k in f.files if k.startswith("state/")}
        return int(f["step"]), state, f["history"]


def run_loop(solver, control, state_a, state_b, dt: float, steps: int, recorder: Recorder,
             record_every: int, out: Path, checkpoint_every: float, start_step: int = 0,
             progress: bool = True, energy_check=None) -> dict:
    """Step ``steps`` times from ``start_step``; returns {status, steps_done, wall_s, final state}.

    ``energy_check(state) -> str | None`` is called at each health check (about once a second of
    wall time); a returned message stops the run as a runaway.
    """
    model = solver.model
    bar = None
    if progress:
        try:
            from tqdm import tqdm

            bar = tqdm(total=steps, initial=start_step, unit="step", dynamic_ncols=True,
                       desc="simulating", mininterval=0.5)
        except ImportError:  # pragma: no cover
            bar = None
    status = "completed"
    error = None
    t_wall0 = time.perf_counter()
    t_check = t_ckpt = t_wall0
    n = start_step
    a, b = state_a, state_b
    try:
        while n < steps:
            chunk = min(record_every, steps - n)
            for _ in range(chunk):
                solver.step(a, b, control, dt)
                a, b = b, a
            n += chunk
            recorder.record(a)
            now = time.perf_counter()
            if bar is not None:
                bar.update(chunk)
                bar.set_postfix_str(f"t = {n * dt:.4f} s", refresh=False)
            if now - t_check > 1.0 or n >= steps:
                t_check = now
                bad = first_bad_node(model, a)
                if bad >= 0:
                    raise RunError(f"non-finite displacement at step {n} (t = {n * dt:.6g} s), node {bad} "
                                   f"in set(s) {node_set_of(model, bad)}")
                if energy_check is not None:
                    msg = energy_check(a)
                    if msg:
                        raise RunError(f"runaway energy at step {n} (t = {n * dt:.6g} s): {msg}")
            if checkpoint_every > 0 and now - t_ckpt > checkpoint_every:
                t_ckpt = now
                save_checkpoint(out / "checkpoint.npz", n, a, recorder.to_numpy())
    except KeyboardInterrupt:
        status, error = "interrupted", "interrupted by the user (Ctrl-C)"
    except RunError as exc:
        status, error = "failed", str(exc)
    finally:
        if bar is not None:
            bar.close()
    if status != "completed":
        save_checkpoint(out / "checkpoint.npz", n, a, recorder.to_numpy())
    return {"status": status, "error": error, "steps_done": n, "wall_s": time.perf_counter() - t_wall0,
            "state": a}


def write_histories(out: Path, columns: list[str], rows: np.ndarray) -> None:
    np.savez(out / "histories.npz", columns=np.array(columns), data=rows)
    header = ",".join(columns)
    np.savetxt(out / "histories.csv", rows, delimiter=",", header=header, comments="")


def write_case(out: Path, case: Case) -> None:
    (out / "case.toml").write_text("# resolved case as run (warptrack run " + str(out) + ")\n"
                                   + dump_toml(case.to_toml_dict()))


def write_summary(out: Path, summary: dict) -> None:
    def clean(v):
        if isinstance(v, float) and not math.isfinite(v):
            return None
        if isinstance(v, (np.floating, np.integer)):
            return v.item()
        return v

    (out / "summary.json").write_text(json.dumps(
        {k: ({kk: clean(vv) for kk, vv in v.items()} if isinstance(v, dict) else clean(v))
         for k, v in summary.items()}, indent=2, default=str))
