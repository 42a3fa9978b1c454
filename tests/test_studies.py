"""Parametric studies and sweeps: the study format, stable case ids, resume, failure isolation, the
report (table, plots, trends), and a tiny real study run serially and on a local Dask cluster.

The machinery tests (resume, fault injection, report) use ``fake_run_case``, a TEST DOUBLE of
:func:`warptrack.runner.run_case` defined here: it writes a run directory with the runner's summary
keys computed from the case values in microseconds, so the sweep logic is tested without the cost
of a simulation. The real-run tests use the real runner (coarse preset, a few steps).
"""

from __future__ import annotations

import csv
import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest

from warptrack import cli
from warptrack.case import ResumeError, dump_toml
from warptrack.studies import (MAXIMA_KEYS, StudyError, case_id, list_studies, load_study, profile_checks,
                               study_from_dict, trend_checks)
from warptrack.sweep import run_sweep

# --------------------------------------------------------------------------------------------------
# Test doubles (not used outside this file)

FAIL_TEMPERATURE_C = 0.0
"""[°C] ``failing_fake_run_case`` raises for a case at this CA mortar temperature."""


def _fake_maxima(case) -> dict:
    """Smooth made-up maxima of the case values whose changes have the paper's signs (softer CA
    mortar when warmer: more displacement and compression, less stress; more response when faster;
    a stiffer fastener: less rail displacement, more CA mortar stress)."""
    t, v, k = case.temperature, case.speed * 3.6, case.fastener_stiffness / 1e6
    return {
        "rail_displacement_mm": 1.4 * (50.0 / k) ** 0.2 * (1 + 0.001 * (v - 300)),
        "slab_displacement_mm": 0.33 * (1 + 0.002 * t) * (1 + 0.0016 * (v - 200)),
        "ca_mortar_displacement_mm": 0.33 * (1 + 0.0018 * t) * (1 + 0.0016 * (v - 200)),
        "ca_mortar_compression_mm": 0.035 * (1 + 0.02 * t) * (1 + 0.001 * (v - 200)),
        "ca_mortar_stress_kPa": 47.0 * (1 - 0.004 * t) * (1 + 0.0012 * (v - 200)) * (k / 50.0) ** 0.4,
        "ca_mortar_acceleration_g": 5.6 * (k / 50.0) ** 0.1,
        "base_displacement_mm": 0.25 * (1 + 0.001 * t),
        "fastener_force_kN": 52.0 * (k / 50.0) ** 0.3,
        "wheel_rail_force_kN": 80.0 * (1 + 0.0003 * (v - 200)),
        "car_body_acceleration_m_s2": 0.1 * v / 200.0,
    }


def fake_run_case(case, out_dir, *, overwrite=False, resume=False, progress=False) -> dict:
    """TEST DOUBLE of warptrack.runner.run_case: writes summary.json (the runner's keys, a CA mortar
    profile), histories.npz, case.toml and ca_mortar_plan.npz, and logs the call to
    ``out_dir/../_fake_runs.log`` (one line: case folder, resume flag)."""
    out = Path(out_dir)
    if (out / "summary.json").exists() and not (overwrite or resume):
        raise ValueError(f"{out} holds another run")
    out.mkdir(parents=True, exist_ok=True)
    with open(out.parent / "_fake_runs.log", "a") as f:
        f.write(f"{out.name} {int(resume)}\n")
    m = _fake_maxima(case)
    x = np.linspace(0.0, 2.48, 9)
    summary = {**m, "status": "completed", "error": None,
               "ca_mortar_profile": {"x_from_centre_m": x.tolist(),
                                     "displacement_mm": (0.33 - 0.05 * np.sin(x / 2.48 * np.pi)).tolist(),
                                     "stress_kPa": (20 + 3 * x + 15 * np.maximum(x - 1.57, 0) ** 2).tolist()}}
    (out / "summary.json").write_text(json.dumps(summary))
    np.savez(out / "histories.npz", columns=np.array(["time", "u:rail"]), data=np.zeros((3, 2)))
    (out / "case.toml").write_text(dump_toml(case.to_toml_dict()))
    gx, gy = np.linspace(-2.5, 2.5, 11), np.linspace(0.0, 1.2, 5)
    np.savez(out / "ca_mortar_plan.npz", x=gx, y=gy, stress=-1e3 * (1 + np.abs(gx))[None, :] * np.ones((5, 1)))
    return summary


def failing_fake_run_case(case, out_dir, **kw) -> dict:
    """TEST DOUBLE: like ``fake_run_case`` but raises for the case at FAIL_TEMPERATURE_C."""
    if case.temperature == FAIL_TEMPERATURE_C:
        raise RuntimeError("injected fault")
    return fake_run_case(case, out_dir, **kw)


def _runs(out: Path) -> list[str]:
    log = out / "cases" / "_fake_runs.log"
    return log.read_text().split("\n")[:-1] if log.exists() else []


def _table(path: Path) -> list[dict]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


TINY_STUDY = {
    "name": "tiny",
    "description": "two temperatures x two speeds, zipped fastener/damping",
    "reproduces": ["test"],
    "trends": ["temperature"],
    "base": {"vehicle": {"speed_kmh": 300.0}},
    "axes": [{"track.temperature_C": [-20.0, 0.0, 40.0]}],
    "figures": [{"kind": "maxima", "x": "track.temperature_C", "file": "t.png"}],
}


# --------------------------------------------------------------------------------------------------
# The study format and case ids


def test_axes_product_and_zip():
    study = study_from_dict({
        "name": "grid",
        "base": {"track": {"fastener_stiffness_kN_per_mm": 60.0}, "irregularity.class": 0},
        "axes": [{"track.temperature_C": [-20.0, 40.0]},
                 {"vehicle.speed_kmh": [200.0, 250.0, 350.0], "irregularity.seed": [1, 2, 3]}],
    })
    cases = study.cases({"run.duration_s": 0.01})
    assert study.case_count == len(cases) == 6  # 2 x zip(3)
    assert [(sc.values["track.temperature_C"], sc.values["vehicle.speed_kmh"], sc.values["irregularity.seed"])
            for sc in cases] == [(t, v, s) for t in (-20.0, 40.0) for v, s in ((200.0, 1), (250.0, 2), (350.0, 3))]
    for sc in cases:
        assert sc.case.fastener_stiffness == 60e6 and sc.case.irregularity_class == 0
        assert sc.case.duration == 0.01
        assert math.isclose(sc.case.speed * 3.6, sc.values["vehicle.speed_kmh"])
    assert len({sc.case_id for sc in cases}) == 6


@pytest.mark.parametrize("data, message", [
    ({"name": "a", "axes": [{"track.temperatur_C": [1.0]}]}, "unknown case key 'track.temperatur_C'"),
    ({"name": "a", "axes": [{"track.temperature_C": [1.0, 2.0], "vehicle.speed_kmh": [200.0]}]}, "one length"),
    ({"name": "a", "axes": [{"track.temperature_C": [1.0]}, {"track.temperature_C": [2.0]}]}, "two axis tables"),
    ({"name": "a", "axes": [{"track.temperature_C": [60.0]}]}, "track.temperature_C = 60.0 is outside"),
    ({"name": "a", "axes": [{"track.temperature_C": [20.0, 20.0]}]}, "are the same case"),
    ({"name": "a", "colour": 1}, "unknown entry 'colour'"),
    ({"name": "a", "trends": ["nope"]}, "unknown paper trend"),
    ({"name": "a", "figures": [{"kind": "maxima", "x": "vehicle.speed_kmh"}]}, "must be a swept key"),
])
def test_bad_study_names_the_problem(data, message):
    with pytest.raises(StudyError, match=message):
        study_from_dict(data).cases()


def test_override_of_a_swept_key_is_refused():
    with pytest.raises(StudyError, match="swept"):
        study_from_dict(TINY_STUDY).cases({"track.temperature_C": 20.0})


def test_shipped_studies():
    studies = {s.name: s for s in list_studies()}
    assert {n: s.case_count for n, s in studies.items()} == {"temperature": 4, "speed": 16, "fastener": 3,
                                                              "position": 1}
    speeds = {sc.case.speed * 3.6 for sc in studies["fastener"].cases()}
    assert len(speeds) == 1 and math.isclose(speeds.pop(), 350.0)
    # a case common to two studies has one id, so two studies can share an output folder
    t_ids = {sc.case_id for sc in studies["temperature"].cases()}
    s_ids = {sc.case_id for sc in studies["speed"].cases()}
    assert len(t_ids & s_ids) == 4


def test_case_id_is_stable_and_ignores_the_device():
    a = study_from_dict(TINY_STUDY).cases()
    b = study_from_dict(TINY_STUDY).cases({"run.device": "cuda:0", "run.checkpoint_every_s": 5.0})
    c = study_from_dict(TINY_STUDY).cases({"run.duration_s": 0.5})
    assert [x.case_id for x in a] == [x.case_id for x in b]
    assert not {x.case_id for x in a} & {x.case_id for x in c}
    assert a[0].case_id.startswith("coarse_v300_T-20_k50_")
    assert case_id(a[0].case) == a[0].case_id


# --------------------------------------------------------------------------------------------------
# Sweep machinery (test double runner)


def test_rerun_runs_only_the_missing_cases(tmp_path):
    study = study_from_dict(TINY_STUDY)
    ids = [sc.case_id for sc in study.cases()]
    first = run_sweep(study, tmp_path, runner=fake_run_case, progress=False)
    assert first.ran == ids and not first.failed
    again = run_sweep(study, tmp_path, runner=fake_run_case, progress=False)
    assert again.ran == [] and len(_runs(tmp_path)) == 3

    # a sweep killed before one case finished: no summary.json there
    (tmp_path / "cases" / ids[1] / "summary.json").unlink()
    # and one killed mid-run: the runner left status "interrupted" and a checkpoint
    (tmp_path / "cases" / ids[2] / "summary.json").write_text(json.dumps({"status": "interrupted"}))
    (tmp_path / "cases" / ids[2] / "checkpoint.npz").write_bytes(b"")
    # and one whose process was killed outright (SIGKILL): a periodic checkpoint and no summary
    (tmp_path / "cases" / ids[0] / "summary.json").unlink()
    (tmp_path / "cases" / ids[0] / "checkpoint.npz").write_bytes(b"")
    third = run_sweep(study, tmp_path, runner=fake_run_case, progress=False)
    assert sorted(third.ran) == sorted(ids)
    # the interrupted and the killed one resumed, the one without a checkpoint ran afresh
    assert sorted(_runs(tmp_path)[3:]) == sorted([f"{ids[0]} 1", f"{ids[1]} 0", f"{ids[2]} 1"])
    summary = json.loads((tmp_path / "sweep_summary.json").read_text())
    assert summary["completed"] == 3 and summary["failed"] == []
    assert [c["ran_now"] for c in summary["cases"]] == [True, True, True]
    (tmp_path / "a_file").write_text("x")  # --out naming a file: refused before any case, as by run
    with pytest.raises(ValueError, match="a_file: not a directory"):
        run_sweep(study, tmp_path / "a_file", runner=fake_run_case, progress=False)


def test_a_checkpoint_that_cannot_be_resumed_runs_the_case_afresh(tmp_path):
    """A killed case whose checkpoint the runner refuses to resume (a ValueError: another case,
    another layout, a damaged file) is run afresh in the same sweep, and the refusal is kept."""
    study = study_from_dict(TINY_STUDY)
    ids = [sc.case_id for sc in study.cases()]
    run_sweep(study, tmp_path, runner=fake_run_case, progress=False)
    killed = tmp_path / "cases" / ids[0]
    (killed / "summary.json").unlink()
    (killed / "checkpoint.npz").write_bytes(b"")

    def refusing_resume(case, out_dir, *, overwrite=False, resume=False, progress=False):
        if resume:
            raise ResumeError(f"{out_dir}/checkpoint.npz: not a readable checkpoint")
        return fake_run_case(case, out_dir, overwrite=overwrite, resume=resume, progress=progress)

    again = run_sweep(study, tmp_path, runner=refusing_resume, progress=False)
    assert again.ran == [ids[0]] and not again.failed
    assert _runs(tmp_path)[3:] == [f"{ids[0]} 0"]  # the fresh run
    assert "not a readable checkpoint" in (killed / "resume_refused.txt").read_text()
    assert json.loads((killed / "summary.json").read_text())["status"] == "completed"

    # any other ValueError of a resumed run (one inside its step loop, say) fails the case and
    # keeps its checkpoint: only a refused resume is run afresh
    (killed / "summary.json").unlink()

    def failing_resumed_run(case, out_dir, *, overwrite=False, resume=False, progress=False):
        raise ValueError("non-finite state in the resumed run")

    third = run_sweep(study, tmp_path, runner=failing_resumed_run, progress=False)
    assert [f.case_id for f in third.failed] == [ids[0]] and (killed / "checkpoint.npz").exists()


@pytest.mark.parametrize("workers", [1, 2])
def test_a_failing_case_does_not_stop_the_others(tmp_path, workers):
    study = study_from_dict(TINY_STUDY)
    result = run_sweep(study, tmp_path, runner=failing_fake_run_case, workers=workers, progress=False)
    bad = [sc.case_id for sc in study.cases() if sc.case.temperature == FAIL_TEMPERATURE_C]
    assert [o.case_id for o in result.failed] == bad
    assert "RuntimeError: injected fault" in result.failed[0].error
    assert sum(o.status == "completed" for o in result.outcomes) == 2
    summary = json.loads((tmp_path / "sweep_summary.json").read_text())
    assert [f["case_id"] for f in summary["failed"]] == bad and "injected fault" in summary["failed"][0]["error"]
    rows = {r["case_id"]: r for r in _table(tmp_path / "results.csv")}
    assert rows[bad[0]]["status"] == "failed" and rows[bad[0]]["slab_displacement_mm"] == ""
    assert "injected fault" in rows[bad[0]]["error"]
    assert (tmp_path / "cases" / bad[0] / "error.txt").exists()
    # fixed: the rerun runs only the failed case
    fixed = run_sweep(study, tmp_path, runner=fake_run_case, progress=False)
    assert fixed.ran == bad and not fixed.failed


def test_report_table_plots_and_trends(tmp_path):
    study = load_study("temperature")
    result = run_sweep(study, tmp_path, runner=fake_run_case, progress=False)
    rows = _table(tmp_path / "results.csv")
    assert [float(r["track.temperature_C"]) for r in rows] == [-20.0, 0.0, 20.0, 40.0]
    assert set(MAXIMA_KEYS) <= set(rows[0])
    # the table holds the summaries' floats exactly (written as repr)
    for r, sc in zip(rows, study.cases()):
        expected = _fake_maxima(sc.case)
        assert all(float(r[q]) == expected[q] for q in MAXIMA_KEYS)
    assert sorted(p.name for p in result.report["plots"]) == ["fig12_displacements_vs_temperature.png",
                                                              "fig13_ca_mortar_vs_temperature.png"]
    checks = {c["quantity"]: c for c in trend_checks(study, result.report["rows"])}
    # the test double's changes have the paper's signs; the paper's stress change is -24.9 %
    assert checks["ca_mortar_stress_kPa"]["verdict"].startswith("direction")
    assert math.isclose(checks["ca_mortar_stress_kPa"]["paper_percent"], 100 * (41.199 - 54.878) / 54.878)
    text = (tmp_path / "trends.md").read_text()
    assert "| ca_mortar_compression_mm |" in text and "Direction reproduced in 4 of 4" in text
    assert all(c["paper_condition"] for c in checks.values())  # 300 km/h, the paper's speed
    slower = run_sweep(study, tmp_path / "250", overrides={"vehicle.speed_kmh": 250.0}, runner=fake_run_case,
                       progress=False)
    assert not any(c["paper_condition"] for c in trend_checks(study, slower.report["rows"]))


def test_position_study_profile_and_plan(tmp_path):
    result = run_sweep(load_study("position"), tmp_path, runner=fake_run_case, progress=False)
    assert sorted(p.name for p in result.report["plots"]) == ["fig18_19_ca_mortar_profile.png",
                                                              "fig20_ca_mortar_plan_stress.png"]
    summary = json.loads(next((tmp_path / "cases").glob("*/summary.json")).read_text())
    pc = profile_checks(summary)
    assert pc["displacement_falls_then_rises"] and pc["stress_max_at_end"]
    assert pc["stress_slope_outer_kPa_per_m"] > pc["stress_slope_inner_kPa_per_m"]
    assert "falls then rises" in (tmp_path / "trends.md").read_text()


def test_dask_threads_cluster_gives_the_serial_table(tmp_path):
    """The Dask path (submit, gather, files sent back) with the test double on an in-process
    cluster; the real runner on a process cluster is test_tiny_study_serial_equals_dask."""
    distributed = pytest.importorskip("distributed")
    study = study_from_dict(TINY_STUDY)
    run_sweep(study, tmp_path / "serial", runner=fake_run_case, progress=False)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as cluster:
        result = run_sweep(study, tmp_path / "dask", runner=fake_run_case, scheduler=cluster.scheduler_address,
                           progress=False)
    assert not result.failed
    assert _table(tmp_path / "serial" / "results.csv") == _table(tmp_path / "dask" / "results.csv")


def test_cli_study_list_and_show(capsys):
    assert cli.main(["study", "list"]) == 0
    out = capsys.readouterr().out
    assert all(n in out for n in ("temperature", "speed", "fastener", "position"))
    assert cli.main(["study", "show", "speed"]) == 0
    out = capsys.readouterr().out
    assert "16 cases" in out and "Figure 15" in out
    assert cli.main(["sweep", "nope", "--out", "x"]) == 2
    assert "no shipped study" in capsys.readouterr().err


def test_cli_sweep_refuses_a_missing_device_before_any_case(tmp_path, capsys):
    """A device this machine lacks is one error up front, not a failed case per case."""
    out = tmp_path / "sweep"
    assert cli.main(["sweep", "speed", "--out", str(out), "--device", "cuda:99"]) == 2
    assert "run.device = 'cuda:99' is not a device" in capsys.readouterr().err
    assert not out.exists()


# --------------------------------------------------------------------------------------------------
# Real runs (warptrack.runner.run_case, coarse preset, a few steps, CPU)

REAL_DURATION_S = 0.002
"""[s] Simulated time of each real case: about 1,300 explicit steps of the coarse model after the
static preload, enough for non-zero maxima, short enough for the CPU test budget."""

REAL_SLABS = 3
"""Slabs of the real test model (the fewest allowed): about 1,400 hexahedra, a few seconds a case
on a CPU core; the 21-slab coarse model's static preload takes minutes there."""

TABLE_RTOL = 0.0
"""[-] Serial and Dask tables must be identical: the same case runs the same Warp CPU kernels on the
same inputs, and a CPU launch executes its threads one after another in a fixed order (atomics
included), so the results are bit-identical in any process; the CSV holds floats as repr."""

REAL_STUDY_TOML = """
name = "tiny-real"
description = "two CA mortar temperatures, coarse preset, a few steps"
trends = ["temperature"]

[base]
vehicle.speed_kmh = 300.0

[[axes]]
"track.temperature_C" = [-20.0, 40.0]

[[figures]]
kind = "maxima"
x = "track.temperature_C"
quantities = ["slab_displacement_mm", "ca_mortar_stress_kPa"]
"""


def _real_args(study: Path, out: Path) -> list[str]:
    return ["sweep", str(study), "--out", str(out), "--preset", "coarse", "--device", "cpu",
            "--set", f"run.duration_s={REAL_DURATION_S}", "--set", f"track.slabs={REAL_SLABS}", "--no-progress"]


def test_tiny_study_serial_equals_dask(tmp_path):
    """The real runner through the CLI, serially and on a LocalCluster of 2 worker processes
    started here: both complete and give the same table (TABLE_RTOL)."""
    distributed = pytest.importorskip("distributed")
    study = tmp_path / "tiny.toml"
    study.write_text(REAL_STUDY_TOML)
    assert cli.main(_real_args(study, tmp_path / "serial")) == 0
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        assert cli.main(_real_args(study, tmp_path / "dask") + ["--scheduler", cluster.scheduler_address]) == 0
    serial, dask = _table(tmp_path / "serial" / "results.csv"), _table(tmp_path / "dask" / "results.csv")
    assert [r["status"] for r in serial] == [r["status"] for r in dask] == ["completed"] * 2
    assert [r["case_id"] for r in serial] == [r["case_id"] for r in dask]
    for a, b in zip(serial, dask):
        for q in MAXIMA_KEYS:
            assert a[q] != "" and math.isfinite(float(a[q]))
            np.testing.assert_allclose(float(b[q]), float(a[q]), rtol=TABLE_RTOL, atol=0.0, err_msg=q)
    summary = json.loads((tmp_path / "dask" / "sweep_summary.json").read_text())
    assert summary["executor"].startswith("dask") and len(summary["ran_now"]) == 2
    # every case folder holds the runner's files
    for r in serial:
        assert {"summary.json", "histories.npz", "case.toml"} <= {p.name for p in (tmp_path / "dask" / "cases" / r["case_id"]).iterdir()}
