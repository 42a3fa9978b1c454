"""Running a study's cases: serially, in local worker processes, or on a Dask distributed cluster.

Output layout of ``run_sweep(study, DIR)``::

    DIR/study.toml            the study file as run, with the command line's overrides
    DIR/cases/<case_id>/      one run directory per case (summary.json, histories.npz, case.toml, ...)
    DIR/results.csv           one row per case (warptrack.studies.write_report)
    DIR/plots/*.png, DIR/trends.md
    DIR/sweep_summary.json    per case: status, error, whether it ran now, wall time; the failed ones

Resumable: a case whose summary.json says "completed" is not run again; an "interrupted" one with a
checkpoint continues from it (``resume=True``), as does one with a checkpoint and no summary (its
process was killed outright); any other is run afresh, and so is one whose checkpoint the runner
refuses to resume (a :class:`~warptrack.case.ResumeError`: another case, another layout, a
damaged file; ``resume_refused.txt`` in its folder says why). A case that fails (the
runner returns status "failed" or raises) is reported with its error and the others go on.

The runner is any callable ``runner(case, out_dir, *, overwrite, resume, progress) -> dict`` that
writes ``out_dir/summary.json``; the default is :func:`warptrack.runner.run_case`, imported in the
worker when a case runs. On a cluster, the worker's files are also sent back and written under DIR
when DIR is not on a filesystem the workers share.
"""

from __future__ import annotations

import json
import socket
import threading
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path

from .case import ResumeError, dump_toml
from .runner import refuse_file_as_out_dir
from .studies import Study, StudyCase, is_completed, read_summary, write_report

RETURNED_FILES = ("summary.json", "case.toml", "histories.npz", "histories.csv", "energy.csv", "ca_mortar_plan.npz")
"""Files of a case folder a cluster worker sends back (small: maxima, histories, energies, the plan view)."""

RETURNED_FILE_LIMIT_BYTES = 64 * 1024 * 1024
"""A file larger than this is not sent back from a cluster worker (it stays on the worker)."""

_RUN_LOCK = threading.Lock()
"""One case at a time per process: a Dask worker with several threads must not run two Warp
models at once in one process (module loading and device streams are per process)."""


@dataclass
class CaseOutcome:
    """What became of one case in this sweep.

    Attributes:
        case_id: the case's id (folder name).
        status: "completed", "failed", "interrupted" or "not run" (the sweep stopped first).
        error: the error message of a failed case (None otherwise).
        ran: True when this sweep ran it, False when it was already completed in DIR.
        wall_s: wall time of the run here [s] (0 when not run).
        host: where it ran.
    """

    case_id: str
    status: str
    error: str | None = None
    ran: bool = False
    wall_s: float = 0.0
    host: str = ""


@dataclass
class SweepResult:
    """The outcome of :func:`run_sweep`: per-case outcomes (study order) and the report's files."""

    study: Study
    out_dir: Path
    outcomes: list[CaseOutcome] = field(default_factory=list)
    report: dict = field(default_factory=dict)
    interrupted: bool = False

    @property
    def failed(self) -> list[CaseOutcome]:
        return [o for o in self.outcomes if o.status != "completed"]

    @property
    def ran(self) -> list[str]:
        return [o.case_id for o in self.outcomes if o.ran]


def _default_runner():
    from .runner import run_case

    return run_case


def run_one(case, case_dir: str, runner=None, return_files: bool = False, progress: bool = False) -> dict:
    """Run one case into ``case_dir`` (in whichever process this is called); never raises for a
    failing case. Returns {case_id, status, error, wall_s, host, files} (files: name -> bytes when
    ``return_files``). ``progress`` is passed to the runner (its per-step bar)."""
    case_dir = Path(case_dir)
    runner = runner or _default_runner()
    prior = read_summary(case_dir)
    # interrupted (a summary says so), or killed outright (a checkpoint and no summary): continue it
    resume = (case_dir / "checkpoint.npz").exists() and (prior is None or prior.get("status") == "interrupted")
    case_dir.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    with _RUN_LOCK:
        try:
            try:
                summary = runner(case, case_dir, overwrite=not resume, resume=resume, progress=progress) or {}
            except ResumeError as exc:  # its checkpoint cannot be resumed (another case or layout,
                if not resume:          # damaged): the sweep runs the case afresh, as a user would
                    raise
                (case_dir / "resume_refused.txt").write_text(f"not resumed, run afresh: {exc}\n")
                summary = runner(case, case_dir, overwrite=True, resume=False, progress=progress) or {}
            status = summary.get("status", "completed")
            error = summary.get("error")
            if status != "completed" and not error:
                error = f"run ended with status {status!r}"
        except Exception as exc:  # a failing case must not stop the sweep
            status, error = "failed", f"{type(exc).__name__}: {exc}"
            (case_dir / "error.txt").write_text(traceback.format_exc())
            on_disk = read_summary(case_dir) or {}
            # leave no stale "completed" (or resumable) summary behind a case that raised
            if on_disk.get("status") != "failed":
                (case_dir / "summary.json").write_text(json.dumps({"status": "failed", "error": error}, indent=2))
    out = {"case_id": case_dir.name, "status": status, "error": error, "wall_s": time.perf_counter() - t0,
           "host": socket.gethostname(), "files": {}}
    if return_files:
        for name in RETURNED_FILES:
            f = case_dir / name
            if f.is_file() and f.stat().st_size <= RETURNED_FILE_LIMIT_BYTES:
                out["files"][name] = f.read_bytes()
    return out


def _store_returned_files(case_dir: Path, files: dict) -> None:
    """Write the files a remote worker sent back, where DIR is not shared with it."""
    case_dir.mkdir(parents=True, exist_ok=True)
    for name, data in files.items():
        f = case_dir / name
        if not f.exists() or f.stat().st_size != len(data):
            tmp = f.with_name(f.name + ".part")
            tmp.write_bytes(data)
            tmp.replace(f)


def _serial(todo, cases_dir, runner, report, progress):
    for sc in todo:
        try:
            res = run_one(sc.case, str(cases_dir / sc.case_id), runner, progress=progress)
        except KeyboardInterrupt:
            res = {"status": "interrupted", "error": "interrupted by the user (Ctrl-C)"}
        report(sc, res)
        if res["status"] == "interrupted":  # the runner caught a Ctrl-C: stop the sweep too
            raise KeyboardInterrupt


def _init_worker(counter, gpu_ids) -> None:
    """Pool initializer: number the worker and, when the cases run on "cuda" and several GPUs are
    visible, give it one of them (round robin) before Warp initialises CUDA in this process."""
    import os

    with counter.get_lock():
        index = counter.value
        counter.value += 1
    os.environ["WARPTRACK_WORKER_INDEX"] = str(index)
    if gpu_ids:
        os.environ["CUDA_VISIBLE_DEVICES"] = gpu_ids[index % len(gpu_ids)]


def _visible_gpus(todo) -> list[str]:
    """GPU ids to spread over worker processes: only for cases on an unindexed "cuda" device."""
    import os

    if not todo or todo[0].case.device != "cuda":
        return []
    visible = os.environ.get("CUDA_VISIBLE_DEVICES")
    if visible is not None:
        return [g.strip() for g in visible.split(",") if g.strip()]
    import warp as wp

    return [str(i) for i in range(wp.get_cuda_device_count())]


def _local_pool(todo, cases_dir, runner, report, workers):
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed

    ctx = multiprocessing.get_context("spawn")  # fresh interpreters: no forked Warp/CUDA state
    gpus = _visible_gpus(todo)
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_init_worker,
                               initargs=(ctx.Value("i", 0), gpus if len(gpus) > 1 else []))
    futures = {}
    try:
        futures = {pool.submit(run_one, sc.case, str(cases_dir / sc.case_id), runner): sc for sc in todo}
        for fut in as_completed(futures):
            sc = futures[fut]
            try:
                res = fut.result()
            except Exception as exc:  # the worker process died (crash, out of memory)
                res = {"status": "failed", "error": f"worker process failed: {type(exc).__name__}: {exc}"}
            report(sc, res)
    except KeyboardInterrupt:
        pool.shutdown(wait=False, cancel_futures=True)
        raise
    pool.shutdown(wait=True)


def _dask(todo, cases_dir, runner, report, scheduler):
    try:
        from dask.distributed import Client, as_completed
    except ImportError:  # pragma: no cover
        raise RuntimeError("--scheduler needs dask.distributed: pip install warptrack[distributed]") from None
    client = scheduler if isinstance(scheduler, Client) else Client(scheduler)
    futures = {}
    try:
        futures = {client.submit(run_one, sc.case, str(cases_dir / sc.case_id), runner, True, pure=False,
                                 key=f"warptrack-{sc.case_id}-{time.time_ns()}"): sc for sc in todo}
        for fut in as_completed(futures):
            sc = futures[fut]
            try:
                res = fut.result()
                _store_returned_files(cases_dir / sc.case_id, res.pop("files", {}))
            except Exception as exc:  # the worker died or the task could not run there
                res = {"status": "failed", "error": f"dask task failed: {type(exc).__name__}: {exc}"}
            report(sc, res)
    except KeyboardInterrupt:
        client.cancel(list(futures))
        raise
    finally:
        if client is not scheduler:
            client.close()


def _write_study_file(study: Study, overrides: dict, out_dir: Path) -> None:
    text = study.source.read_text() if study.source else f'name = "{study.name}"\n'
    header = ["# study as run by `warptrack sweep`"]
    if overrides:
        header.append("# command-line overrides (applied over [base], under the axes):")
        header += [f"#   {line}" for line in dump_toml(_nest(overrides)).splitlines() if line]
    (out_dir / "study.toml").write_text("\n".join(header) + "\n" + text)


def _nest(flat: dict) -> dict:
    out: dict = {}
    for k, v in flat.items():
        section, _, key = k.partition(".")
        out.setdefault(section, {})[key] = v
    return out


def run_sweep(study: Study, out_dir, *, overrides: dict | None = None, workers: int = 1, scheduler=None,
              runner=None, progress: bool = True, report_only: bool = False) -> SweepResult:
    """Run every not-yet-completed case of ``study`` into ``out_dir/cases/`` and write the report.

    Args:
        study: the study.
        out_dir: output folder (created).
        overrides: ``{"section.key": value}`` applied to every case over the study's base (not to a
            swept key).
        workers: local worker processes (1: one case after another in this process). With cases
            on device "cuda" and several visible GPUs, the workers take them round robin.
        scheduler: a Dask scheduler address (or a ``dask.distributed.Client``); overrides ``workers``.
        runner: the run function (default :func:`warptrack.runner.run_case`); for worker processes
            and clusters it must be picklable (a module-level function).
        progress: show a progress bar across cases (tqdm); serially, also the runner's own bar.
        report_only: run nothing; rewrite the report from the case folders.
    Returns:
        The :class:`SweepResult`. A Ctrl-C stops the sweep after writing the report and sets
        ``interrupted``.
    """
    overrides = dict(overrides or {})
    out_dir = Path(out_dir).resolve()
    cases = study.cases(overrides)
    cases_dir = out_dir / "cases"
    refuse_file_as_out_dir(out_dir)
    cases_dir.mkdir(parents=True, exist_ok=True)
    _write_study_file(study, overrides, out_dir)

    outcomes: dict[str, CaseOutcome] = {}
    todo: list[StudyCase] = []
    for sc in cases:
        if is_completed(cases_dir / sc.case_id):
            outcomes[sc.case_id] = CaseOutcome(sc.case_id, "completed", ran=False)
        elif report_only:
            s = read_summary(cases_dir / sc.case_id) or {}
            outcomes[sc.case_id] = CaseOutcome(sc.case_id, s.get("status", "not run"), s.get("error"))
        else:
            todo.append(sc)

    bar = None
    if progress and todo:
        from tqdm import tqdm

        bar = tqdm(total=len(cases), initial=len(cases) - len(todo), unit="case", desc=f"sweep {study.name}",
                   dynamic_ncols=True)

    def report(sc: StudyCase, res: dict) -> None:
        o = CaseOutcome(sc.case_id, res.get("status", "failed"), res.get("error"), ran=True,
                        wall_s=float(res.get("wall_s", 0.0)), host=res.get("host", ""))
        outcomes[sc.case_id] = o
        if bar is not None:
            bar.update(1)
            n_bad = sum(x.status != "completed" for x in outcomes.values())
            bar.set_postfix_str(f"last {sc.case_id} {o.status}" + (f", {n_bad} not completed" if n_bad else ""))
            if o.status != "completed":
                bar.write(f"case {sc.case_id} {o.status}: {o.error}")

    interrupted = False
    try:
        if todo:
            if scheduler is not None:
                _dask(todo, cases_dir, runner, report, scheduler)
            elif workers > 1:
                _local_pool(todo, cases_dir, runner, report, workers)
            else:
                _serial(todo, cases_dir, runner, report, progress)
    except KeyboardInterrupt:
        interrupted = True
    finally:
        if bar is not None:
            bar.close()

    ordered = [outcomes.get(sc.case_id) or CaseOutcome(sc.case_id, "not run") for sc in cases]
    result = SweepResult(study=study, out_dir=out_dir, outcomes=ordered, interrupted=interrupted)
    result.report = write_report(study, cases, out_dir)
    summary = {
        "study": study.name,
        "source": str(study.source) if study.source else None,
        "overrides": overrides,
        "executor": ("dask " + str(scheduler if isinstance(scheduler, str) else "client")) if scheduler is not None
        else (f"{workers} local processes" if workers > 1 else "serial"),
        "case_count": len(cases),
        "completed": sum(o.status == "completed" for o in ordered),
        "ran_now": result.ran,
        "failed": [{"case_id": o.case_id, "status": o.status, "error": o.error} for o in result.failed],
        "interrupted": interrupted,
        "cases": [{"case_id": o.case_id, "values": sc.values, "status": o.status, "error": o.error,
                   "ran_now": o.ran, "wall_s": o.wall_s, "host": o.host} for o, sc in zip(ordered, cases)],
    }
    (out_dir / "sweep_summary.json").write_text(json.dumps(summary, indent=2))
    return result
