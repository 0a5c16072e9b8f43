"""`lfd experiment assembly-fsa`'s body on a stand-in harness (no stack): after demonstrating
and segmenting it writes both automata and their splits into the result."""

from __future__ import annotations

import argparse
from pathlib import Path

from tests.planner.fsa_scenes import at, demo, segmentation
from tools.experiments import assembly_fsa


class StubHarness:
    """The harness calls the body makes, answered from hand-built data."""

    def __init__(self) -> None:
        self.rows = {}
        for i in range(4):
            d, b = demo(f"d{i}", [at(0.1), at(0.2), at(0.1), at(0.3)])
            self.rows[d.demo_id] = (d, b, [0, 1, 0, 2])

    def demonstrate(self, task, names, *, teacher_seed, result):
        result["demonstrations"] = [{"config": n} for n in names]
        return {}

    def segment(self, **_kw):
        return segmentation(self.rows)

    def assembled_demonstrations(self):
        return {d.demo_id: d for d, _b, _l in self.rows.values()}


def test_body_writes_both_automata(tmp_path: Path) -> None:
    args = argparse.Namespace(demos=4, chains=1, iters=1, seed=0, alpha=0.05, out_dir=tmp_path)
    result: dict = {}
    assembly_fsa.body(StubHarness(), args, result)
    assert [d["config"] for d in result["demonstrations"]] == ["demo-1", "demo-2", "demo-3", "demo-4"]
    basic, split = result["fsa"]["fsa-basic"], result["fsa"]["fsa-split"]
    assert basic["nodes"] == 3 and basic["branching_nodes"] == ["left-0"]
    assert split["nodes"] == 4 and split["branching_nodes"] == [] and split["splits"][0]["node"] == "left-0"
    for variant in ("fsa-basic", "fsa-split"):
        assert {"fsa.json", "fsa.dot", "skills.json"} <= {p.name for p in (tmp_path / variant).iterdir()}
