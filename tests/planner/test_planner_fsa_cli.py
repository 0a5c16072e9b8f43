"""`lfd fsa build`: from a Segmentation JSON, an `lfd segment` result or a session MCAP, the
automaton as fsa.json (a TaskFSA), fsa.dot, fsa.svg and, with demonstrations, skills.json."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from schemas import messages as m
from schemas import topics as T
from services.recording import SessionWriter, channel_specs
from tests.planner.fsa_scenes import at, demo, segmentation
from tools.cli import main


def _rows():
    """Label 1 after label 0 (frame torso) and after label 2 (frame red_block): it splits by frames."""
    rows = {}
    for i in range(3):
        d, b = demo(f"a{i}", [at(0.1), at(0.2), at(0.3)])
        rows[f"a{i}"] = (d, b, [0, 1, 3])
        d, b = demo(f"b{i}", [at(-0.1), at(0.25), at(0.3)])
        rows[f"b{i}"] = (d, b, [2, 1, 3])
    seg = segmentation(rows)
    for entry in seg.demos:
        if entry.demo_id.startswith("b"):
            entry.segments[1] = entry.segments[1].model_copy(update={"frame": "red_block", "skill": "left/1@red_block"})
    return rows, seg


def test_build_from_a_segmentation_json_gives_the_structure(tmp_path: Path, capsys) -> None:
    _rows_, seg = _rows()
    path = tmp_path / "seg.json"
    path.write_text(seg.model_dump_json())
    assert main(["fsa", "build", str(path), "--out", str(tmp_path / "out")]) == 0
    printed = capsys.readouterr().out
    assert "split left-1 -> left-1-A (parents left-0; 3 exemplars) + left-1-B (parents left-2; 3 exemplars): frames {torso} vs {red_block}" in printed
    assert "structure only" in printed
    fsa = m.TaskFSA.model_validate_json((tmp_path / "out" / "fsa.json").read_text())
    assert fsa.variant == "fsa-split" and fsa.fsa_id == "fsa-split:seg1" and fsa.alpha == 0.05
    nodes = {n.node_id: n for n in fsa.nodes}
    assert set(nodes) == {"start", "end", "left-0", "left-1-A", "left-1-B", "left-2", "left-3"}
    assert nodes["left-1-B"].skill == "left/1" and nodes["left-1-B"].frame == "red_block"
    assert fsa.details["left-1-A"].frames == {"torso": 3} and fsa.splits[0].criteria == ["frames"]
    assert {(e.source, e.target, e.count) for e in fsa.edges} >= {("left-0", "left-1-A", 3), ("left-2", "left-1-B", 3), ("left-1-A", "left-3", 3)}
    dot = (tmp_path / "out" / "fsa.dot").read_text()
    assert '"left-1-B" -> "left-3" [label="3"];' in dot and "red_block 3" in dot
    if shutil.which("dot"):
        assert (tmp_path / "out" / "fsa.svg").read_text().lstrip().startswith("<?xml")
    assert not (tmp_path / "out" / "skills.json").exists()

    assert main(["fsa", "build", str(path), "--variant", "fsa-basic", "--out", str(tmp_path / "basic")]) == 0
    basic = m.TaskFSA.model_validate_json((tmp_path / "basic" / "fsa.json").read_text())
    assert len(basic.nodes) == 6 and basic.splits == [] and basic.alpha is None


def test_build_from_a_session_trains_classifiers_and_writes_the_skill_library(tmp_path: Path, capsys) -> None:
    rows, seg = _rows()
    with SessionWriter(directory=tmp_path, session_id="s", channels=channel_specs(with_foxglove=False), rotate_size_bytes=1 << 30) as writer:
        msgs = [(T.DEMONSTRATION, d) for d, _b, _l in rows.values()] + [(T.SEGMENTATION, seg)]
        for k, (topic, msg) in enumerate(msgs):
            writer.write(topic.key, msg.model_dump_json().encode(), log_time_ns=k + 1, publish_time_ns=k + 1, sequence=k)
    assert main(["fsa", "build", str(tmp_path / "s.mcap"), "--variant", "asm", "--out", str(tmp_path / "out")]) == 0
    assert "transition classifiers at:" in capsys.readouterr().out
    library = json.loads((tmp_path / "out" / "skills.json").read_text())
    assert library["objects"] == ["block"] and set(library["nodes"]) == {"left-0", "left-1", "left-2", "left-3"}
    first = library["nodes"]["left-0"][0]
    assert first["demo_id"] == "a0" and len(first["trajectory"]) == 5 and first["times_s"][0] == 0.0 and len(first["final_observation"]) == 38
    fsa = m.TaskFSA.model_validate_json((tmp_path / "out" / "fsa.json").read_text())
    assert fsa.variant == "asm" and any(e.count == 0 for e in fsa.edges), "every transition is open to the skill memory"


def test_build_reads_lfd_segment_output_and_refuses_what_is_not_a_segmentation(tmp_path: Path, capsys) -> None:
    _rows_, seg = _rows()
    doc = {"inputs": [{"file": f"x.mcap#{d.demo_id}/{d.arm}", "labels": [], "segments": [s.model_dump() for s in d.segments]} for d in seg.demos]}
    (tmp_path / "segment.json").write_text(json.dumps(doc))
    assert main(["fsa", "build", str(tmp_path / "segment.json"), "--out", str(tmp_path / "out")]) == 0
    assert len(m.TaskFSA.model_validate_json((tmp_path / "out" / "fsa.json").read_text()).splits) == 1
    (tmp_path / "matrix.json").write_text(json.dumps({"inputs": [{"file": "walk.txt", "segments": []}]}))
    (tmp_path / "other.json").write_text(json.dumps({"hello": 1}))
    for bad in ("matrix.json", "other.json"):
        assert main(["fsa", "build", str(tmp_path / bad), "--out", str(tmp_path / "bad")]) == 2
    assert "not a demonstration stream" in capsys.readouterr().err


@pytest.mark.parametrize("alpha", ["0", "1.5"])
def test_a_bad_alpha_is_refused(tmp_path: Path, alpha: str) -> None:
    _rows_, seg = _rows()
    (tmp_path / "seg.json").write_text(seg.model_dump_json())
    assert main(["fsa", "build", str(tmp_path / "seg.json"), "--alpha", alpha, "--out", str(tmp_path / "out")]) == 2


def test_fsa_ic_keeps_the_corrections_in_and_draws_their_branch(tmp_path: Path, capsys) -> None:
    from tests.planner.test_planner_fsa_corrections import scene

    rows = scene()
    with SessionWriter(directory=tmp_path, session_id="s", channels=channel_specs(with_foxglove=False), rotate_size_bytes=1 << 30) as writer:
        msgs = [(T.DEMONSTRATION, d) for d, _b, _l in rows.values()] + [(T.SEGMENTATION, segmentation(rows))]
        for k, (topic, msg) in enumerate(msgs):
            writer.write(topic.key, msg.model_dump_json().encode(), log_time_ns=k + 1, publish_time_ns=k + 1, sequence=k)
    assert main(["fsa", "build", str(tmp_path / "s.mcap"), "--variant", "fsa-ic", "--out", str(tmp_path / "ic")]) == 0
    out = capsys.readouterr().out
    assert "fsa-ic: 3 demonstrations" in out
    assert "correction c1: the person took over at sample 13 in node left-2 (the replay's node left-2), went on to left-0" in out
    fsa = m.TaskFSA.model_validate_json((tmp_path / "ic" / "fsa.json").read_text())
    assert [c.attach_node for c in fsa.corrections] == ["left-2"]
    assert 'color="#d62728"' in (tmp_path / "ic" / "fsa.dot").read_text()
    assert main(["fsa", "build", str(tmp_path / "s.mcap"), "--variant", "fsa-split", "--out", str(tmp_path / "split")]) == 0
    assert "correction" not in capsys.readouterr().out
    assert 'color="#d62728"' not in (tmp_path / "split" / "fsa.dot").read_text()
