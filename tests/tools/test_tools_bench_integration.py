"""`lfd bench integration`: the demonstrations and corrections of a recorded session segmented
anew and the fsa-ic automaton built, timed, one JSON document (a short sampler run here)."""

from __future__ import annotations

import json

from schemas import topics as T
from services.bus.node import encode
from services.recording import SessionWriter, channel_specs
from tests.segmenter.test_segmenter_grasp_split import _demo
from tools.cli import main


def _session(tmp_path, *, with_correction: bool):
    demos = [_demo(f"task/demo-{k}", leg, top) for k, (leg, top) in enumerate(
        [((0.6, 0.1), (0.5, -0.1)), ((0.68, 0.16), (0.46, -0.14)), ((0.58, 0.22), (0.52, -0.06))])]  # fmt: skip
    if with_correction:
        c = _demo("task/correction-1", (0.62, 0.12), (0.5, -0.08))
        demos.append(c.model_copy(update={"is_correction": True, "correction_start_ns": c.times_ns[5], "correction_node": "left-0"}))
    with SessionWriter(directory=tmp_path, session_id="s", channels=channel_specs(with_foxglove=False), rotate_size_bytes=1 << 30) as w:
        for i, demo in enumerate(demos):
            w.write(T.DEMONSTRATION.key, encode(demo), log_time_ns=i + 1, publish_time_ns=i + 1, sequence=i)
    return tmp_path / "s.mcap"


def test_the_integration_benchmark_times_segmentation_and_the_fsa_build(tmp_path, capsys):
    session = _session(tmp_path, with_correction=True)
    assert main(["bench", "integration", str(session), "--chains", "1", "--iters", "5"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["demonstrations"] == 3 and doc["corrections"] == ["task/correction-1"]
    assert (doc["chains"], doc["iterations"], doc["grasp_split_m"]) == (1, 5, 0.05)
    assert 0 < doc["segment_s"] <= doc["total_s"] and doc["fsa_build_s"] >= 0
    assert doc["within_target"] == (doc["total_s"] < doc["target_s"] == 60.0)
    assert doc["nodes"] >= 1


def test_the_integration_benchmark_needs_a_correction(tmp_path, capsys):
    session = _session(tmp_path, with_correction=False)
    assert main(["bench", "integration", str(session), "--chains", "1", "--iters", "5"]) == 2
    assert "no correction" in capsys.readouterr().err
