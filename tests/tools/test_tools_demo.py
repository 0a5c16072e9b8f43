"""`lfd demo`'s own logic, quickly: the commands it runs, in order, with what arguments, how
it reads the experiment's result, its summary and its exit code. Its two steps are real
commands with tests of their own (tests/experiment/test_experiment_pick_place.py runs the
experiment; tests/perception/test_perception_replay.py and tests/replay/test_replay_bus.py
run `lfd replay --into SERVICE --compare`); a whole demo takes many minutes, so here the
command runner (`demo_cmd._lfd`, one subprocess per command) is replaced by a recorder."""

from __future__ import annotations

import argparse
import json

import pytest

from tools import demo_cmd


class _Runner:
    """Stands in for `lfd COMMAND ...` subprocesses: records each argv, writes the result an
    experiment would, returns the exit code configured for that command."""

    def __init__(self, out, *, experiment_rc=0, replay_rc=None, write_result=True):
        self.out, self.calls = out, []
        self.experiment_rc, self.replay_rc = experiment_rc, replay_rc or {}
        self.write_result = write_result

    def __call__(self, *args: str) -> int:
        self.calls.append(list(args))
        if args[0] == "experiment":
            if self.write_result:
                (self.out / "result.json").write_text(json.dumps({
                    "mcap": str(self.out / "s.mcap"), "demonstrations": [{}] * 5, "all_segments_framed": True,
                    "successes": 2, "trials": 3, "figure": str(self.out / "segmentation.png")}))
            return self.experiment_rc
        return self.replay_rc.get(args[args.index("--into") + 1], 0)


def _run(monkeypatch, tmp_path, *argv, **runner_kw):
    runner = _Runner(tmp_path, **runner_kw)
    monkeypatch.setattr(demo_cmd, "_lfd", runner)
    parser = argparse.ArgumentParser()
    demo_cmd.register(parser)
    return demo_cmd.run(parser.parse_args([*argv, "--out", str(tmp_path)])), runner


def test_demo_runs_the_experiment_then_replays_its_recording_into_both_services(monkeypatch, tmp_path, capsys):
    code, runner = _run(monkeypatch, tmp_path, "--trials", "3", "--seed", "4")
    assert code == 0
    assert runner.calls == [
        ["experiment", "pick-place", "--trials", "3", "--seed", "4", "--out", str(tmp_path)],
        ["replay", str(tmp_path / "s.mcap"), "--into", "perception", "--compare"],
        ["replay", str(tmp_path / "s.mcap"), "--into", "segmenter", "--compare"],
    ]
    out = capsys.readouterr().out
    assert "demonstrations: 5, all segments framed: True" in out
    assert "replays: 2 of 3 novel configurations succeeded" in out
    assert f"everything is in {tmp_path.resolve()}/" in out
    assert "s.mcap: the recording (lfd inspect / lfd replay it)" in out
    assert "replay --into perception --compare: identical" in out and "replay --into segmenter --compare: identical" in out


def test_demo_defaults(monkeypatch, tmp_path):
    _code, runner = _run(monkeypatch, tmp_path)
    assert runner.calls[0] == ["experiment", "pick-place", "--trials", "3", "--seed", "0", "--out", str(tmp_path)]


@pytest.mark.parametrize("experiment_rc, replay_rc, different", [
    (1, {}, None),                      # a trial failed: still replayed and summarised, exit 1
    (0, {"segmenter": 1}, "segmenter"),  # the segmenter did not reproduce its outputs
    (0, {"perception": 2}, "perception"),
])
def test_demo_fails_when_a_step_fails(monkeypatch, tmp_path, capsys, experiment_rc, replay_rc, different):
    code, runner = _run(monkeypatch, tmp_path, experiment_rc=experiment_rc, replay_rc=replay_rc)
    assert code == 1
    assert len(runner.calls) == 3
    out = capsys.readouterr().out
    if different:
        assert f"replay --into {different} --compare: DIFFERENT" in out


def test_demo_without_a_result_stops_after_the_experiment(monkeypatch, tmp_path, capsys):
    code, runner = _run(monkeypatch, tmp_path, experiment_rc=1, write_result=False)
    assert code == 1
    assert [c[0] for c in runner.calls] == ["experiment"]
    assert "the experiment left no result" in capsys.readouterr().err
