"""The dynamic-run driver: preload, step loop with device-side probes, checkpoints, failure
handling, and the run directory (summary.json, histories, resolved case, plots).

A long run loses nothing: checkpoints every ``case.checkpoint_every`` seconds of wall time,
``resume=True`` continues from the last one (the preload and the energy baseline kept), and
Ctrl-C, SIGTERM or an exception writes what was computed (``status`` in summary.json says why it
stopped); a signal takes effect after the chunk of steps in progress, so the checkpoint holds
one whole step. A non-finite displacement stops the run naming
the step, the node and its set.
"""

from __future__ import annotations

import contextlib
import json
import math
import signal
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import warp as wp

from .case import Case, CaseError, ResumeError, dump_toml
from .io.npz import open_npz
from .kernels import probes as k_probes


class RunError(RuntimeError):
    """A run that cannot continue (non-finite state, runaway energy)."""


@dataclass
class ProbeSet:
    """What to record each sample: named columns of node DOFs (displacement and velocity), element
    stress components (of one element, or a weighted sum over elements), connector forces (z),
    multi-point spring forces and extra device values (float64, e.g. vehicle ones).

    Column names: ``time``, then ``u:<name>`` per node probe, ``v:<name>`` per node probe,
    ``s:<name>`` per stress probe, ``f:<name>`` per connector probe, ``f:<name>`` per spring
    probe, then ``extra_names``.
    """

    node_names: list[str] = field(default_factory=list)
    node_ids: list[int] = field(default_factory=list)
    node_dofs: list[int] = field(default_factory=list)
    hex_names: list[str] = field(default_factory=list)
    hex_ids: list[list[int]] = field(default_factory=list)
    hex_weights: list[list[float]] = field(default_factory=list)
    hex_components: list[int] = field(default_factory=list)
    connector_names: list[str] = field(default_factory=list)
    connector_ids: list[int] = field(default_factory=list)
    spring_names: list[str] = field(default_factory=list)
    spring_ids: list[int] = field(default_factory=list)
    extra_names: list[str] = field(default_factory=list)

    def add_node(self, name, node, dof=2):
        self.node_names.append(name)
        self.node_ids.append(int(node))
        self.node_dofs.append(int(dof))

    def add_stress(self, name, hex_id, component=2):
        """Stress ``component`` (Voigt: xx, yy, zz, yz, xz, xy) of element ``hex_id`` [Pa]."""
        self.add_stress_sum(name, [hex_id], [1.0], component)

    def add_stress_sum(self, name, hex_ids, weights, component=2):
        """Σ w_e σ_e[component] over elements ``hex_ids`` with ``weights`` [-] (e.g. the weights of
        :func:`warptrack.track.probes.point_stress_weights`) [Pa]."""
        ids = [int(e) for e in np.atleast_1d(hex_ids)]
        w = [float(x) for x in np.atleast_1d(weights)]
        if not ids or len(ids) != len(w):
            raise ValueError(f"stress probe {name!r}: {len(ids)} elements and {len(w)} weights "
                             "(need as many weights as elements, at least one)")
        self.hex_names.append(name)
        self.hex_ids.append(ids)
        self.hex_weights.append(w)
        self.hex_components.append(int(component))

    def add_connector(self, name, connector):
        self.connector_names.append(name)
        self.connector_ids.append(int(connector))

    def add_spring(self, name, spring):
        self.spring_names.append(name)
        self.spring_ids.append(int(spring))

    @property
    def columns(self) -> list[str]:
        return (["time"] + [f"u:{n}" for n in self.node_names] + [f"v:{n}" for n in self.node_names]
                + [f"s:{n}" for n in self.hex_names] + [f"f:{n}" for n in self.connector_names]
                + [f"f:{n}" for n in self.spring_names]
                + list(self.extra_names))


class Recorder:
    """Device history buffer [rows, columns] filled by :func:`record_probes` without host sync.

    ``extras``: (names, getter) pairs; ``getter(state)`` returns a float64 device array of
    len(names) values of that state (e.g. the vehicle's wheel forces), appended to each row."""

    def __init__(self, model, probes: ProbeSet, rows: int, extras=(), envelope_hexes=None):
        d = model.device
        env = np.asarray([] if envelope_hexes is None else envelope_hexes, dtype=np.int32)
        self.envelope_hexes = env
        self._env_hex = wp.array(env, dtype=wp.int32, device=d)
        self._env_ref = wp.zeros(len(env), dtype=float, device=d)
        self.envelope = wp.zeros(len(env), dtype=float, device=d)
        self.model = model
        self.probes = probes
        self.extras = list(extras)
        self._empty = wp.zeros(0, dtype=wp.float64, device=d)
        self.columns = probes.columns + [n for names, _ in self.extras for n in names]
        self.history = wp.zeros((rows, len(self.columns)), dtype=wp.float64, device=d)
        self.count = wp.zeros(1, dtype=wp.int32, device=d)

        def ints(a):
            return wp.array(np.asarray(a, dtype=np.int32), dtype=wp.int32, device=d)

        self._node = ints(probes.node_ids)
        self._dof = ints(probes.node_dofs)
        self._hex_start = ints(np.concatenate([[0], np.cumsum([len(i) for i in probes.hex_ids])]))
        self._hex = ints([e for ids in probes.hex_ids for e in ids])
        self._hex_w = wp.array(np.asarray([w for ws in probes.hex_weights for w in ws], dtype=np.float64),
                               dtype=wp.float64, device=d)
        self._comp = ints(probes.hex_components)
        self._con = ints(probes.connector_ids)
        self._spring = ints(probes.spring_ids)

    def record(self, state) -> None:
        if len(self.envelope_hexes):
            wp.launch(k_probes.update_envelope, dim=len(self.envelope_hexes),
                      inputs=[self._env_hex, state.hex_stress, self.count],
                      outputs=[self._env_ref, self.envelope], device=self.model.device)
        wp.launch(k_probes.record_probes, dim=len(self.probes.columns) - len(self.probes.extra_names),
                  inputs=[self._node, self._dof, self._hex_start, self._hex, self._hex_w, self._comp, self._con, self._spring,
                          state.time, state.node_u, state.node_v, state.hex_stress, state.connector_force,
                          state.spring_force, self._empty, self.count],
                  outputs=[self.history], device=self.model.device)
        col = len(self.probes.columns)
        for names, getter in self.extras:
            wp.launch(k_probes.record_values, dim=len(names), inputs=[getter(state), col, self.count],
                      outputs=[self.history], device=self.model.device)
            col += len(names)
        wp.launch(k_probes.advance_counter, dim=1, inputs=[self.count], device=self.model.device)

    def to_numpy(self) -> np.ndarray:
        n = int(self.count.numpy()[0])
        return self.history.numpy()[: min(n, self.history.shape[0])]

    def restore(self, rows: np.ndarray) -> None:
        """Put the rows of a checkpoint back; refused when they have other columns (a checkpoint
        of a run whose probes differ, e.g. written before the probe columns changed)."""
        rows = np.asarray(rows)
        if rows.ndim != 2 or (len(rows) and rows.shape[1] != len(self.columns)):
            raise ValueError(f"checkpoint history has {rows.shape[-1] if rows.ndim == 2 else '?'} columns, this "
                             f"run records {len(self.columns)} ({', '.join(self.columns[:3])}, ...): it was written "
                             "by a run with other probes; rerun without --resume")
        h = np.zeros(self.history.shape)
        h[: len(rows)] = rows
        self.history.assign(h)
        self.count.assign(np.array([len(rows)], dtype=np.int32))


def refuse_file_as_out_dir(out: Path) -> None:
    """ValueError if ``--out`` names an existing file (a run or a sweep writes a directory there)."""
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {out}: not a directory (a file of that name exists)")


def check_output_dir(out: Path, overwrite: bool, resume: bool) -> None:
    """Refuse to write into a directory holding another run unless told to."""
    refuse_file_as_out_dir(out)
    if out.exists() and (out / "summary.json").exists() and not (overwrite or resume):
        raise ValueError(f"--out {out}: the directory holds another run (summary.json); pass --overwrite "
                         f"to replace it or --resume to continue it")
    if out.is_dir() and not (overwrite or resume):
        # no summary.json: the process was killed outright (a stop it could handle writes one)
        if (out / "checkpoint.npz").exists():
            raise ValueError(f"--out {out}: the directory holds the checkpoint of a run that did not finish "
                             f"(checkpoint.npz, no summary: killed?); pass --resume to continue it or "
                             f"--overwrite to replace it")
        left = run_files_in(out)
        if left:
            raise ValueError(f"--out {out}: the directory holds run files ({', '.join(left[:3])}"
                             f"{', ...' if len(left) > 3 else ''}) and no summary.json: a run that did not "
                             f"finish (killed?) or files of that name; pass --overwrite to replace them")
    if resume and not overwrite and not (out / "checkpoint.npz").exists() and (out / "summary.json").exists():
        status = json.loads((out / "summary.json").read_text()).get("status")
        raise ValueError(f"--resume {out}: no checkpoint to continue (the run there is {status}); pass "
                         f"--overwrite to run it again")
    out.mkdir(parents=True, exist_ok=True)


#: the files a run writes into its directory (all of them go when ``--overwrite`` replaces it)
RUN_FILES = ("summary.json", "checkpoint.npz", "case.toml", "model.npz", "histories.csv", "histories.npz", "energy.csv",
             "ca_mortar_plan.npz", "snapshots.npz", "snapshots.usd", "figure10_histories.png",
             "figure11_table8.png", "energy.png", "checkpoint.tmp.npz", "snapshots.npz.tmp", "histories.tmp.npz", "energy.tmp.csv")
# and the snapshot part files (warptrack.io.snapshots.snapshot_parts); the .tmp files are those a
# process killed while writing a checkpoint or snapshots leaves (both are written, then renamed)


def run_files_in(out: Path) -> list[str]:
    """The names of the run files (:data:`RUN_FILES`, the snapshot parts) in ``out``."""
    from .io.snapshots import snapshot_parts

    return [n for n in RUN_FILES if (out / n).exists()] + [f.name for _, f in snapshot_parts(out)]


def remove_run_files(out: Path, echo=print) -> None:
    """Delete the files of the run in ``out`` (:data:`RUN_FILES`), so that none of a replaced run
    (snapshots of a finer mesh, say) is left beside the new one; other files stay, and an export
    folder of the old run gets a note."""
    replaced = run_files_in(out)
    for name in replaced:
        (out / name).unlink(missing_ok=True)
    for tmp in out.glob("snapshots.part*.npz.tmp"):
        tmp.unlink(missing_ok=True)
    if replaced and (out / "vtk").is_dir():
        echo(f"note: {out / 'vtk'} holds an export of the replaced run; it is left as it was")


def check_resumed_case(out: Path, case: Case) -> None:
    """Refuse to resume the checkpoint in ``out`` with a case other than the one it was run with
    (``out/case.toml``): only the keys of :data:`~warptrack.case.RESULT_NEUTRAL_KEYS` may change."""
    from .case import case_differences, load_case

    diffs = case_differences(load_case(out / "case.toml"), case)
    if diffs:
        raise ValueError(f"--resume {out}: the case differs from the checkpointed run's case.toml in "
                         f"{', '.join(diffs)}; resume with that case (warptrack run {out / 'case.toml'} --resume) "
                         f"or pass --overwrite to start again")


def first_bad_node(model, state) -> int:
    bad = wp.full(1, -1, dtype=wp.int32, device=model.device)
    wp.launch(k_probes.check_finite, dim=model.node_count, inputs=[state.node_u, bad], device=model.device)
    return int(bad.numpy()[0])


def node_set_of(model, node: int) -> str:
    names = [n for n, ids in model.mesh.node_sets.items() if n != "all" and node in set(ids.tolist())]
    return ", ".join(names) or "all"


#: Checkpoint layout: 2 since the Prony histories became slot-major (benchmarks/NOTES.md §9), 3
#: since the state carries the multi-point springs (the distributed fastener, NOTES.md §12); a
#: checkpoint of another layout is refused, not misread. Extras (``extra/<name>``: the preload's
#: result, the energy samples) are optional within a format: a checkpoint without them resumes
#: with a fresh preload and energy baseline.
CHECKPOINT_FORMAT = 3


def save_checkpoint(path: Path, step: int, state, history: np.ndarray, extras: dict | None = None) -> None:
    """Write the state after ``step`` steps, the probe history and ``extras`` (name → array: what
    a resume needs besides the state, e.g. the preload's result) to ``path`` (atomically)."""
    data = {f"state/{k}": v for k, v in state.to_numpy().items()}
    data["format"] = np.array(CHECKPOINT_FORMAT)
    data["step"] = np.array(step)
    data["history"] = history
    data.update({f"extra/{k}": np.asarray(v) for k, v in (extras or {}).items()})
    tmp = path.with_suffix(".tmp.npz")
    np.savez(tmp, **data)
    tmp.replace(path)


def load_checkpoint(path: Path):
    """(step, state arrays, probe history, extras) of a checkpoint written by :func:`save_checkpoint`;
    a checkpoint of another state layout is refused."""
    f = open_npz(path, "checkpoint", "; pass --overwrite to start the run again")
    with f:
        fmt = int(f["format"]) if "format" in f.files else 1
        if fmt != CHECKPOINT_FORMAT:
            raise ValueError(f"{path}: checkpoint format {fmt}, this warptrack reads format "
                             f"{CHECKPOINT_FORMAT} only (its state layout differs: Prony histories, springs): "
                             "rerun without --resume")
        state = {k[len("state/"):]: f[k] for k in f.files if k.startswith("state/")}
        extras = {k[len("extra/"):]: f[k] for k in f.files if k.startswith("extra/")}
        return int(f["step"]), state, f["history"], extras


class _DeferredStop:
    """Ctrl-C (SIGINT) or SIGTERM (a batch system's stop) during :func:`run_loop`: noted, and the
    run stops after the chunk in progress, whose steps swap two state buffers, so that the
    checkpoint holds one whole step; a second signal stops at once (no checkpoint then). Installs
    its handlers only in the main thread (Python delivers signals there) and restores the
    previous ones on exit."""

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self):
        self.signal = None
        self._previous = {}

    def _handle(self, signum, frame):
        if self.signal is not None:
            raise KeyboardInterrupt
        self.signal = signum

    def message(self) -> str:
        if self.signal == signal.SIGTERM:
            return "stopped by SIGTERM"
        return "interrupted by the user (Ctrl-C)"

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            for sig in self.SIGNALS:
                self._previous[sig] = signal.getsignal(sig)
                signal.signal(sig, self._handle)
        return self

    def __exit__(self, *exc):
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)
        self._previous.clear()
        return False


class ChunkRunner:
    """``k`` explicit steps then one probe record, as kernel launches only.

    On a CUDA device with ``graph`` the sequence is captured once per (start buffer, k) as a CUDA
    graph and replayed, so a chunk costs one launch instead of ~20 per step; everything a step
    reads that changes (time, vehicle position, histories) lives in device arrays, so replays
    advance like fresh launches. If the capture fails, the runner warns and launches eagerly.
    Every step but the chunk's last defers the extensions' energy account to the next step's
    side stream (``ExplicitSolver.step(defer_extensions=True)``), so a chunk ends joined and
    its record sees complete states. ``__call__(a, b, k)`` returns the (current, spare) states
    after the chunk.
    """

    def __init__(self, solver, control, dt: float, recorder, graph: bool = True):
        self.solver, self.control, self.dt, self.recorder = solver, control, dt, recorder
        self.device = solver.model.device
        self.graph = bool(graph) and self.device.is_cuda
        self._graphs = {}
        self.programmatic = {}  # the last capture's edge counts (ExplicitSolver.prepare_graph)
        self._programmatic_ok = True  # False after an edited graph failed to instantiate

    def _launch(self, a, b, k):
        for i in range(k):  # the extensions' energy account beside the next step's elements, but the last
            self.solver.step(a, b, self.control, self.dt, defer_extensions=i < k - 1)
            a, b = b, a
        self.recorder.record(a)
        return a, b

    def __call__(self, a, b, k: int):
        if not self.graph:
            return self._launch(a, b, k)
        key = (id(a), id(b), k)
        entry = self._graphs.get(key)
        if entry is None:
            try:
                with wp.ScopedCapture(device=self.device) as cap:
                    after = self._launch(a, b, k)  # recorded, not run: the replay below runs it
            except Exception as exc:  # pragma: no cover (CUDA only)
                import warnings

                warnings.warn(f"CUDA graph capture failed ({exc}); launching kernels one by one", stacklevel=2)
                self.graph = False
                return self._launch(a, b, k)
            entry = self._graphs[key] = (cap.graph, after)
            if self._programmatic_ok and self.solver.programmatic_launch_used:
                try:
                    self.programmatic = self.solver.prepare_graph(cap.graph)
                    wp.capture_launch(cap.graph)  # instantiates the edited graph
                except (RuntimeError, OSError, AttributeError) as exc:  # pragma: no cover (CUDA only)
                    import warnings

                    warnings.warn(f"the CUDA graph's programmatic edges failed ({exc}); "
                                  "capturing it again without them", stacklevel=2)
                    self._programmatic_ok, self.programmatic = False, {}
                    del self._graphs[key]
                    return self(a, b, k)
                return after
        graph, after = entry
        wp.capture_launch(graph)
        return after


def run_loop(solver, control, state_a, state_b, dt: float, steps: int, recorder: Recorder,
             record_every: int, out: Path, checkpoint_every: float, start_step: int = 0,
             progress: bool = True, energy_check=None, on_record=None, graph: bool = True,
             checkpoint_extras=None, on_checkpoint=None, energy_every: int = 0) -> dict:
    """Step ``steps`` times from ``start_step``; returns {status, steps_done, wall_s, final state}.

    Steps go in chunks of ``record_every``, each followed by a probe record (:class:`ChunkRunner`;
    with ``graph`` on a CUDA device a chunk is one captured CUDA graph).

    ``energy_check(state, record) -> str | None`` is called at each health check (about once a
    second of wall time) with ``record`` False, and after every ``energy_every`` steps (counted
    from step 0; 0: never) and the last with ``record`` True: the sampled accounts then depend on
    the case, not on the machine's speed. A returned message stops the run as a runaway. ``on_record(state, step)`` is called
    after each probe record (snapshots). ``checkpoint_extras(elapsed_s) -> dict`` gives the extras
    each checkpoint carries (:func:`save_checkpoint`), ``elapsed_s`` [s] the loop's wall time so far.
    ``on_checkpoint()`` is called just before each periodic checkpoint is written (the histories
    so far and the snapshots recorded since the last one go to disk then, so that a process
    killed outright keeps them readable).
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
    chunk_runner = ChunkRunner(solver, control, dt, recorder, graph)
    whole = True  # the state and the history hold step n (no chunk cut short)
    stop = _DeferredStop()
    try:
        with stop:
            while n < steps:
                chunk = min(record_every, steps - n)
                whole = False
                a, b = chunk_runner(a, b, chunk)
                n += chunk
                whole = True
                if on_record is not None:
                    on_record(a, n)
                now = time.perf_counter()
                if bar is not None:
                    bar.update(chunk)
                    bar.set_postfix_str(f"t = {n * dt:.4f} s", refresh=False)
                sample = energy_every > 0 and (n % energy_every == 0 or n >= steps)
                if now - t_check > 1.0 or n >= steps or sample:
                    t_check = now
                    bad = first_bad_node(model, a)
                    if bad >= 0:
                        raise RunError(f"non-finite displacement at step {n} (t = {n * dt:.6g} s), node {bad} "
                                       f"in set(s) {node_set_of(model, bad)}")
                    if energy_check is not None:
                        msg = energy_check(a, sample)
                        if msg:
                            raise RunError(f"runaway energy at step {n} (t = {n * dt:.6g} s): {msg}")
                if checkpoint_every > 0 and now - t_ckpt > checkpoint_every:
                    t_ckpt = now
                    if on_checkpoint is not None:
                        on_checkpoint()
                    save_checkpoint(out / "checkpoint.npz", n, a, recorder.to_numpy(),
                                    checkpoint_extras(now - t_wall0) if checkpoint_extras else None)
                if stop.signal is not None and n < steps:
                    status, error = "interrupted", stop.message()
                    break
    except KeyboardInterrupt:  # a second Ctrl-C, or one outside the main thread's handler
        status, error = "interrupted", "interrupted by the user (Ctrl-C)"
    except RunError as exc:
        status, error = "failed", str(exc)
    finally:
        if bar is not None:
            bar.close()
    if status != "completed":
        if whole:
            save_checkpoint(out / "checkpoint.npz", n, a, recorder.to_numpy(),
                            checkpoint_extras(time.perf_counter() - t_wall0) if checkpoint_extras else None)
        else:  # stopped inside a chunk: the buffers hold a mix of steps, keep the last checkpoint
            error += f" inside a chunk after step {n}: not checkpointed (the last periodic checkpoint stays)"
    return {"status": status, "error": error, "steps_done": n, "wall_s": time.perf_counter() - t_wall0,
            "state": a, "programmatic_edges": chunk_runner.programmatic}


def write_energy_history(out: Path, samples: list[dict]) -> None:
    """energy.csv: the sampled energy accounts, one row per sample (:func:`_energy_sampler`):
    ``time_s`` [s] and the accounts of :meth:`ExplicitSolver.energies` [J] (totals since the
    start of the run, the preloaded state's included; ``balance`` 0 for a perfect integration)."""
    if not samples:
        return
    columns = list(dict.fromkeys(k for e in samples for k in e))  # a resumed old checkpoint's lack time_s
    rows = np.array([[float(e.get(k, math.nan)) for k in columns] for e in samples])
    tmp = out / "energy.tmp.csv"
    np.savetxt(tmp, rows, delimiter=",", header=",".join(columns), comments="")
    tmp.replace(out / "energy.csv")


def write_histories(out: Path, columns: list[str], rows: np.ndarray, csv: bool = True) -> None:
    """histories.npz (written, then renamed: a kill while writing leaves the previous one) and,
    with ``csv``, histories.csv."""
    tmp = out / "histories.tmp.npz"
    np.savez(tmp, columns=np.array(columns), data=rows)
    tmp.replace(out / "histories.npz")
    if csv:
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


#: energy samples of a run: one after every :func:`energy_interval` steps
ENERGY_SAMPLES = 100


def energy_interval(steps: int, record_every: int) -> int:
    """Steps between the energy samples of a run of ``steps`` steps: the multiple of
    ``record_every`` that gives at most :data:`ENERGY_SAMPLES` samples (and the last step's)."""
    return record_every * max(1, math.ceil(steps / (ENERGY_SAMPLES * record_every)))


def _energy_sampler(solver):
    """Energy health check and record: returns (check(state, record=True) -> message | None,
    samples list). A recorded sample is the account (:meth:`ExplicitSolver.energies` [J]) with
    its state's time ``time_s`` [s]; the first recorded one is the balance's baseline."""
    samples = []

    def check(state, record=True):
        e = solver.energies(state)
        if record or not samples:
            samples.append({"time_s": float(state.time.numpy()[0]), **e})
        if not all(math.isfinite(v) for v in e.values()):
            return "non-finite energy " + ", ".join(k for k, v in e.items() if not math.isfinite(v))
        base = samples[0]
        work = abs(e["external_work"] - base["external_work"]) + abs(base["strain"]) + abs(base["kinetic"]) + 1.0
        if e["kinetic"] > 100.0 * work:
            return f"kinetic energy {e['kinetic']:.3g} J exceeds 100 x the energy supplied ({work:.3g} J)"
        return None

    return check, samples


def energy_report(samples: list[dict]) -> dict:
    """Energy balance of the run from the sampled accounts (changes since the first sample, the
    preloaded state's: ``initial``; ``final`` the last sample) [J]."""
    if len(samples) < 2:
        return {}
    samples = [{k: v for k, v in e.items() if k != "time_s"} for e in samples]
    base = samples[0]
    d = [{k: v - base[k] for k, v in e.items()} for e in samples]
    internal = max(max(abs(x["strain"]) for x in d), 1e-30)
    hourglass = max(abs(x["hourglass"]) for x in d)
    scale = max(max(abs(x["external_work"]) for x in d), internal, 1e-30)
    return {
        "hourglass_to_internal": hourglass / internal,
        "balance_error_to_work": max(abs(x["balance"]) for x in d) / scale,
        "samples": len(samples),
        "initial": {k: float(v) for k, v in base.items()},
        "final": {k: float(v) for k, v in samples[-1].items()},
    }


def _kept_preload(extras: dict) -> dict | None:
    """The preload a checkpoint carries ({seconds, loads, solves, u_reference}), or None for a
    checkpoint written without it (then a resume solves the preload again)."""
    if "preload_u_reference" not in extras or "preload_json" not in extras:
        return None
    info = json.loads(str(extras["preload_json"]))
    return {"seconds": info["seconds"], "info": {"loads": np.asarray(info["loads"]), "solves": info["solves"]},
            "u_reference": np.asarray(extras["preload_u_reference"], dtype=np.float64)}


@contextlib.contextmanager
def _refused_resume():
    """A ValueError inside (the checkpoint, its case or its layout refused) becomes a
    :class:`~warptrack.case.ResumeError`, which a sweep answers by running the case afresh."""
    try:
        yield
    except ResumeError:
        raise
    except ValueError as exc:
        raise ResumeError(str(exc)) from None


def check_device(name: str, key: str = "run.device") -> None:
    """Refuse a device (``key`` names the setting) that this machine does not have, before anything
    is built."""
    try:
        wp.get_device(name)
    except (ValueError, RuntimeError):
        have = " | ".join(d.alias for d in wp.get_devices())
        raise CaseError(f"{key} = {name!r} is not a device on this machine (here: {have})") from None


def run_case(case: Case, out_dir, *, overwrite: bool = False, resume: bool = False, progress: bool = False,
             echo=print) -> dict:
    """Run one case into ``out_dir``; returns the summary (also written to summary.json).

    Writes summary.json (maxima, model size, dt, steps, wall time, energy balance), histories.csv
    and .npz, case.toml (the resolved case), model.npz (mesh for the exporters), plots, and a
    checkpoint if the run stops early. Never raises for a failed run: ``status``/``error`` say why.
    """
    from . import scenario as sc_mod

    out = Path(out_dir)
    check_output_dir(out, overwrite, resume)
    resuming = resume and (out / "checkpoint.npz").exists()  # else a resume starts afresh
    with _refused_resume():
        if resuming and (out / "case.toml").exists():
            check_resumed_case(out, case)
        ckpt = load_checkpoint(out / "checkpoint.npz") if resuming else None  # unreadable: refused before the build
    wp.init()
    check_device(case.device)
    t_start = time.perf_counter()
    sc = sc_mod.build_scenario(case)  # bad input is refused here, before a run is replaced
    model = sc.model
    if not resuming:  # a fresh run (with --resume too when there is no checkpoint): none of an
        remove_run_files(out, echo)  # earlier run's files may stay (check_output_dir asked first)
    write_case(out, case)
    try:
        from .io.results import save_model

        save_model(out / "model.npz", model)
    except Exception as exc:  # exporters are optional for a run
        echo(f"note: model.npz not written ({exc})")
    mem = model.memory_bytes()
    echo(f"warptrack run: {model.hex_count} hexahedra, {model.node_count} nodes, "
         f"{model.connector_count} connectors, {model.spring_count} springs, {model.face_count} absorbing faces; "
         f"dt = {sc.dt:.3e} s, "
         f"{sc.steps} steps ({sc.steps * sc.dt:.3f} s simulated); device {model.device}"
         f"{f' ({sc.solver.cpu_threads_used} threads)' if sc.solver.cpu_threads_used > 1 else ''}; "
         f"model {mem / 2**20:.1f} MiB")
    a = model.state(record_stress=True)
    b = model.state(record_stress=True)
    rows_cap = sc.steps // case.record_every + 2
    ca_hexes = model.mesh.hex_set("ca_mortar")
    recorder = Recorder(model, sc.probes, rows_cap, sc.extras, envelope_hexes=ca_hexes)
    start_step = 0
    with _refused_resume():
        kept = _kept_preload(ckpt[3]) if ckpt is not None else None
    t0 = time.perf_counter()
    if kept is not None:  # the checkpoint's state is preloaded already: only the references
        pre, t_preload = kept["info"], kept["seconds"]
        with _refused_resume():
            sc_mod.restore_preload(sc, kept["u_reference"])
        echo(f"preload of the first run kept ({t_preload:.1f} s then)")
    else:
        pre = sc_mod.preload(sc, a)
        t_preload = time.perf_counter() - t0
    u_ref = sc.vehicle.node_u_reference
    check, samples = _energy_sampler(sc.solver)
    dynamic_before = 0.0
    if ckpt is not None:
        start_step, saved, hist, extras = ckpt
        with _refused_resume():
            a.load_numpy(saved)
            recorder.restore(hist)
        if "energy_json" in extras:  # the balance keeps the first run's baseline
            samples.extend(json.loads(str(extras["energy_json"])))
        dynamic_before = float(extras.get("dynamic_run_s", 0.0))  # the earlier parts' step loops
        echo(f"resuming at step {start_step}")
    b.assign(a)
    pre_record = {"seconds": t_preload, "loads": np.atleast_1d(pre.get("loads", [])).tolist(),
                  "solves": [dict(x) for x in pre.get("solves", [])]}

    def checkpoint_extras(elapsed_s):
        return {"preload_u_reference": u_ref, "preload_json": json.dumps(pre_record, default=float),
                "energy_json": json.dumps(samples, default=float),
                "dynamic_run_s": np.float64(dynamic_before + elapsed_s)}
    # compile before timing: one step on copies; its energies (the element energies of the
    # preloaded state: a static solve does not write them) are the balance's baseline
    t0 = time.perf_counter()
    c, d = model.state(record_stress=True), model.state(record_stress=True)
    c.assign(a)
    sc.solver.step(c, d, sc.control, sc.dt)
    wp.synchronize_device(model.device)
    t_compile = time.perf_counter() - t0
    check(d, record=False)  # recorded only as a first run's baseline (a resume has its samples)
    del c, d
    snaps, on_record, flush_snapshots = None, None, None
    every = case.snapshot_every or (max(1, sc.steps // 200) if case.usd else 0)
    if every:
        from .io.snapshots import SnapshotRecorder

        every = max(case.record_every, (every // case.record_every) * case.record_every)
        cap = sc.steps // every + 2
        snaps = SnapshotRecorder(model, every=every, capacity=cap)
        # vehicle DOFs and position at the snapshot times, copied on the device (no host sync)
        body_q = wp.zeros(cap * 10, dtype=wp.float64, device=model.device)
        body_x = wp.zeros(cap, dtype=wp.float64, device=model.device)
        slot = [0]

        def snapshot(state):
            if slot[0] < cap:
                vs = state.extensions["vehicle"]
                wp.copy(body_q, vs.q, dest_offset=10 * slot[0], count=10)
                wp.copy(body_x, vs.x, dest_offset=slot[0], count=1)
            snaps.record(state)
            slot[0] += 1

        snapshot(a)  # the first record sizes the stress buffer outside any graph capture
        # a resumed state off the snapshot grid is not a snapshot of the run: its slot is left out
        first_kept = 1 if ckpt is not None and start_step % every else 0

        def recorded(start):
            """The snapshots of slots ``start`` … recorded so far, with the vehicle at their times."""
            data = snaps.to_numpy(start)
            k = start + data.count
            data.bodies = sc_mod.vehicle_bodies(sc, body_q[10 * start:10 * k].numpy().reshape(-1, 10),
                                                body_x[start:k].numpy())
            return data

        flushed = [first_kept]

        def on_record(state, n):
            if n % every == 0:
                snapshot(state)

        def flush_snapshots():
            from .io.snapshots import save_snapshot_part

            data = recorded(flushed[0])
            if data.count:
                try:
                    save_snapshot_part(out, data)
                except (OSError, ValueError) as exc:  # a part not written must not stop the run:
                    echo(f"note: snapshots not written at this checkpoint ({exc}); they stay in memory")
                    return  # the next checkpoint, or the run's end, writes them
                flushed[0] += data.count

    def on_checkpoint():
        """What a run killed outright keeps besides its checkpoint: the histories so far (the
        .npz; the .csv at the end) and the snapshots (:func:`flush_snapshots`)."""
        try:
            write_histories(out, recorder.columns, recorder.to_numpy(), csv=False)
        except OSError as exc:
            echo(f"note: histories not written at this checkpoint ({exc})")
        if flush_snapshots is not None:
            flush_snapshots()

    loop = run_loop(sc.solver, sc.control, a, b, sc.dt, sc.steps, recorder, case.record_every, out,
                    case.checkpoint_every, start_step, progress, energy_check=check, on_record=on_record,
                    graph=case.cuda_graph, checkpoint_extras=checkpoint_extras, on_checkpoint=on_checkpoint,
                    energy_every=energy_interval(sc.steps, case.record_every))
    rows = recorder.to_numpy()
    write_histories(out, recorder.columns, rows)  # before the snapshots, whose writing may fail
    write_energy_history(out, samples)
    snapshots_error = None
    if snaps is not None:
        from .io import snapshots as snapshots_io

        data = recorded(first_kept)
        if ckpt is not None:  # a resume: the snapshots its first part(s) wrote come first (this
            try:              # part's own files, all from its first snapshot's time on, drop out)
                earlier = snapshots_io.load_run_snapshots(out)
                if earlier is not None:
                    data = data.after(earlier)
            except (OSError, ValueError) as exc:
                echo(f"note: the snapshots before the resume are not kept ({exc})")
        # a file that cannot be written (a full disk, a USD library error) must not lose the run
        try:
            snapshots_io.save_run_snapshots(out, data)
        except Exception as exc:
            snapshots_error = f"snapshots not written: {type(exc).__name__}: {exc}"
            echo(f"note: {snapshots_error}")
        if case.usd:
            try:
                from .io.usd import write_usd

                write_usd(out / "snapshots.usd", model, data, scale=case.usd_scale, bodies=data.bodies,
                          body_half_extents=sc_mod.VEHICLE_BODY_HALF_EXTENTS)
            except Exception as exc:
                usd_error = f"snapshots.usd not written: {type(exc).__name__}: {exc}"
                snapshots_error = f"{snapshots_error}; {usd_error}" if snapshots_error else usd_error
                echo(f"note: {usd_error}")
    maxima = sc_mod.summarize(sc, recorder.columns, rows, u_ref)
    centroids = model.mesh.nodes[model.mesh.hexes[ca_hexes]].mean(axis=1)
    np.savez(out / "ca_mortar_plan.npz", x=centroids[:, 0], y=centroids[:, 1], stress=recorder.envelope.numpy(),
             kind=np.array("envelope: each element's largest compressive change of sigma_zz over the run [Pa]"))
    energy = energy_report(samples)
    summary = {
        "status": loop["status"], "error": loop["error"],
        **{k: maxima.get(k) for k in sc_mod.SUMMARY_KEYS},
        "ca_mortar_profile": maxima.get("ca_mortar_profile"),
        "elements": model.hex_count, "nodes": model.node_count, "connectors": model.connector_count,
        "springs": model.spring_count,
        "absorbing_faces": model.face_count, "element_classes": getattr(model, "class_count", None),
        "dt_s": sc.dt, "steps": sc.steps, "steps_done": loop["steps_done"],
        "simulated_s": loop["steps_done"] * sc.dt, "device": str(model.device),
        "streams_used": sc.solver.streams_used,
        "cpu_threads_used": sc.solver.cpu_threads_used,
        # the captured chunk's edges made programmatic (SolverConfig.programmatic_launch; {}: none)
        "programmatic_edges": loop.get("programmatic_edges", {}),
        "wall_time_s": time.perf_counter() - t_start, "build_s": sc.build_s, "preload_s": t_preload,
        "preload_kept": kept is not None,
        "compile_s": t_compile, "dynamic_run_s": loop["wall_s"],
        # with the step loops of the parts before a resume (their times up to their checkpoints)
        "dynamic_run_s_all_parts": dynamic_before + loop["wall_s"],
        "ms_per_step": 1e3 * loop["wall_s"] / max(1, loop["steps_done"] - start_step),
        "energy": energy, "hourglass_to_internal": energy.get("hourglass_to_internal"),
        "preload_wheel_loads_kN": [float(x) / 1e3 for x in np.atleast_1d(pre.get("loads", []))],
        # each static solve of the preload (self-weight first): method, iterations and the
        # residual norm reached [N] against the tolerance (tol × the right-hand side's norm)
        "preload_solves": [dict(s) for s in pre.get("solves", [])],
        "case": case.to_toml_dict(),
    }
    if snapshots_error:
        summary["snapshots_error"] = snapshots_error
    write_summary(out, summary)
    if loop["status"] == "completed":
        (out / "checkpoint.npz").unlink(missing_ok=True)
    try:
        from .plots import plot_energy, plot_run

        plot_run(out, recorder.columns, rows, summary, u_ref, sc)
        plot_energy(out, samples)
    except Exception as exc:  # a plot failure must not lose the run
        echo(f"note: plots not written ({exc})")
    return summary
