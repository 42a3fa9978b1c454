"""The committed 21-slab mesh-convergence record (docs/mesh_convergence_lateral_graded_21slabs_cpu.json,
the README's dynamic convergence table, issue 6) is what ``benchmarks/convergence.py`` derives
from the committed Table 8 records of its three runs (docs/table8_{coarse,paper,fine}_cpu.json),
so the table cannot be edited apart from the runs; its changes shrink from coarse → paper to
paper → fine in the four Table 8 quantities (issue 6's convergence criterion, recomputed here
from the values); and a level of another case is refused. Exact comparisons: the same numbers
through the same arithmetic."""

import json
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
sys.path.insert(0, str(ROOT / "benchmarks"))

import convergence  # noqa: E402

LEVELS = [(name, DOCS / f"table8_{name}_cpu.json") for name in ("coarse", "paper", "fine")]
RECORD = DOCS / "mesh_convergence_lateral_graded_21slabs_cpu.json"


def test_record_is_derived_from_the_table8_records():
    rec = convergence.convergence(LEVELS)
    committed = json.loads(RECORD.read_text())
    assert committed["presets"] == rec["presets"]
    assert committed["models"] == rec["models"]
    assert committed["quantities"] == rec["quantities"]


def test_table8_quantities_converge():
    q = json.loads(RECORD.read_text())["quantities"]
    for name in convergence.QUANTITIES:
        c1, c2 = q[name]["changes"]
        assert abs(c2) < abs(c1), name
        assert q[name]["shrinking"] is True, name


def test_a_level_of_another_case_is_refused(tmp_path):
    other = json.loads(LEVELS[1][1].read_text())
    other["case"]["vehicle"]["speed_kmh"] = 250.0
    path = tmp_path / "table8_other.json"
    path.write_text(json.dumps(other))
    with pytest.raises(SystemExit, match="vehicle.speed"):
        convergence.convergence([LEVELS[0], ("other", path)])
