"""What an experiment leaves beside its MCAP file (tools/session_report.py, called by `lfd
experiment` once its stack is down, and by `lfd demo` with its replay checks): session.rrd,
fsa.png and report.md, over the short recorded pick-place session."""

from __future__ import annotations

import shutil

import cv2

from schemas import messages as m
from schemas import topics as T
from services.recording import read_recording
from tests.viewer.rrd_readback import Rrd
from tests.viewer.test_viewer_rrd import SESSION_FILE
from tools.session_report import write_report, write_session_outputs


def test_an_experiment_folder_gets_the_view_the_automaton_and_a_report(tmp_path):
    session = "pick-place-short"
    shutil.copy(SESSION_FILE, tmp_path / f"{session}.mcap")
    fsa = [m.TaskFSA.model_validate_json(x.data) for x in read_recording(SESSION_FILE).messages if x.topic == T.TASK_FSA.key][-1]
    result = {
        "experiment": "pick-place", "seed": 1, "session": session, "mcap": str(tmp_path / f"{session}.mcap"),
        "demonstrations": [{"config": "demo-1", "demo_id": "pick-place/demo-1/t", "success": True, "duration_s": 13.6}],
        "segmentation": [{"demo_id": "pick-place/demo-1/t", "arm": "left", "segments": [
            {"start": 0, "end": 5, "label": 0, "skill": "left/0@torso", "frame": "torso"},
            {"start": 5, "end": 9, "label": 1, "skill": "left/1@red_block", "frame": None}]}],
        "segmentation_log_probability": -123.4,
        "trial_results": [{"config": "seed-1", "success": False, "detail": "timed out", "reason": "timed out"}],
        "trials": 1, "successes": 0,
    }
    write_session_outputs(tmp_path, result, progress=False)
    assert Rrd.read(tmp_path / "session.rrd").recording_id == session
    assert result["rrd"] == str(tmp_path / "session.rrd") and "rerun" in result["rerun_command"]
    assert result["fsa_id"] == fsa.fsa_id
    picture = cv2.imread(result["fsa_figure"])
    assert picture is not None and picture.shape[0] > 100 and picture.shape[1] > 200
    report = (tmp_path / "report.md").read_text()
    assert result["report"] == str(tmp_path / "report.md")
    for needed in ("# pick-place, seed 1", "session.rrd", "![task automaton](fsa.png)", "1 of 2 segments with a frame",
                   "| 1 | seed-1 | **no** | timed out |", "-123.4"):
        assert needed in report, needed
    with_checks = write_report(tmp_path, result, {"perception": 0, "segmenter": 1}).read_text()
    assert "| perception | identical outputs |" in with_checks and "| segmenter | **different**" in with_checks
