"""The committed Table 8 comparisons (docs/table8_*.json, written by benchmarks/table8.py from a
run's summary.json) meet issue 6's criterion: each of rail displacement, slab displacement, CA
mortar stress and fastener force lies inside a measured range of Table 8 or within 25 % of the
paper's value — or is marked a departure *with* a physical explanation. The verdicts are
recomputed here from the numbers, so an edited verdict cannot pass."""

import json
from pathlib import Path

import pytest

from warptrack.plots import paper_table8

DOCS = Path(__file__).resolve().parents[1] / "docs"
FILES = sorted(DOCS.glob("table8_*.json"))


@pytest.mark.parametrize("path", FILES, ids=[p.stem for p in FILES])
def test_table8_criterion(path):
    ref = paper_table8()
    data = json.loads(path.read_text())["table8"]
    assert set(data) == set(ref["quantities"])
    for i, q in enumerate(ref["quantities"]):
        r = data[q]
        assert r["paper"] == ref["paper"][i]
        lo_a, hi_a = ref["measured_a_low"][i], ref["measured_a_high"][i]
        lo_b, hi_b = ref["measured_b_low"][i], ref["measured_b_high"][i]
        lo_b = 0.0 if lo_b != lo_b else lo_b  # NaN: no lower bound
        inside = lo_a <= r["ours"] <= hi_a or lo_b <= r["ours"] <= hi_b
        near = abs(r["ours"] / ref["paper"][i] - 1.0) <= 0.25
        if not (inside or near):
            assert r["verdict"] == "departure" and len(r["explanation"]) > 40, q


def test_there_is_a_comparison():
    assert FILES, "no docs/table8_*.json"
