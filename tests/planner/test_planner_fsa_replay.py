"""`lfd replay SESSION.mcap --into planner --compare` on a recorded FSA run: a fresh planner
service fed the recorded inputs reproduces the automaton, every decision (candidates,
distances, choice), every skill request and status, field for field; a tampered decision is caught."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from schemas import messages as m
from schemas import topics as T
from services.planner.replay import PlannerCore
from services.recording import SessionWriter, channel_specs
from tests.planner.fsa_scenes import BLOCK, HOME, FakeExecutor, at, demo, objects, segmentation, state

REPO_ROOT = Path(__file__).resolve().parents[2]


class Logged:
    """A planner core whose inputs and outputs are logged in order, as the recorder sees them."""

    def __init__(self, inner) -> None:
        self.inner, self.log = inner, []

    def handle(self, msg: m.Message) -> list:
        self.log.append((T.BY_MODEL[type(msg)], msg))
        out = self.inner.handle(msg)
        self.log.extend(out)
        return out


def _session(directory: Path, name: str, *, tamper: bool) -> Path:
    rows = {}
    for demo_id, dx, labels in (("d1", 0.0, [0, 1, 0, 1, 2]), ("d2", 0.04, [0, 1, 2, 3, 2])):
        d, bounds = demo(demo_id, [at(dx + 0.1), at(dx + 0.2, 0.04), at(dx + 0.1), at(dx + 0.25), at(dx)], block=[BLOCK[0] + dx, *BLOCK[1:]])
        rows[demo_id] = (d, bounds, labels)
    planner = Logged(PlannerCore())
    for d, _b, _l in rows.values():
        planner.handle(d)
    planner.handle(segmentation(rows))
    block_now = [BLOCK[0] + 0.03, *BLOCK[1:]]
    planner.handle(objects(1, block=block_now))
    planner.handle(state(2, HOME))
    FakeExecutor(block=block_now).run(planner, m.TeleopEvent(stamp_ns=10, kind="replay_task", method="fsa-split"), HOME)
    decisions = [msg for _t, msg in planner.log if isinstance(msg, m.PlannerDecision)]
    assert len(decisions) >= 4 and decisions[-1].chosen == "end"
    assert any(d.rule == "nearest-neighbour" for d in decisions), "the run has a classified decision"
    seqs: dict[str, int] = {}
    with SessionWriter(directory=directory, session_id=name, channels=channel_specs(with_foxglove=False), rotate_size_bytes=1 << 30) as writer:
        for k, (topic, msg) in enumerate(planner.log):
            if topic.producers == ("planner",):
                msg = msg.model_copy(update={"seq": seqs.setdefault(topic.key, 0)})
                seqs[topic.key] += 1
                if tamper and isinstance(msg, m.PlannerDecision) and msg.step == 1:
                    msg = msg.model_copy(update={"candidates": [c.model_copy(update={"distance": 9.0}) for c in msg.candidates]})
            log_ns = 1_000_000 * (k + 1)
            writer.write(topic.key, msg.model_dump_json().encode(), log_time_ns=log_ns, publish_time_ns=log_ns, sequence=k)
    return directory / f"{name}.mcap"


def _compare(path: Path) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "tools.cli", "replay", str(path), "--into", "planner", "--compare"],
        cwd=REPO_ROOT, capture_output=True, text=True, timeout=150,
    )  # fmt: skip


def test_a_recorded_fsa_run_replays_identically_and_a_changed_decision_is_caught(tmp_path: Path) -> None:
    same = _compare(_session(tmp_path, "same", tamper=False))
    assert same.returncode == 0, same.stdout + same.stderr
    assert "identical" in same.stdout and f"{T.PLANNER_DECISION.key} " in same.stdout and f"{T.TASK_FSA.key} 1/1" in same.stdout
    tampered = _compare(_session(tmp_path, "tampered", tamper=True))
    assert tampered.returncode == 1, tampered.stdout + tampered.stderr
    assert f"{T.PLANNER_DECISION.key}[1].candidates[0].distance" in tampered.stdout
