"""Demonstrations -> segmentation with frames, on constructed reach-to-object motions."""

import numpy as np

from schemas import messages as m
from services.bus.config import BusConfig  # noqa: F401  (import check: the service package loads)
from services.segmenter.bparhmm import SamplerConfig
from services.segmenter.pipeline import segment_demonstrations
from services.segmenter.progress import ProgressGate

HOME = np.array([0.3, 0.4, 0.1])


def _reach(a, b, steps):
    s = 0.5 - 0.5 * np.cos(np.linspace(0, np.pi, steps))  # smooth, no idle
    return a + (b - a) * s[:, None]


def _demo(k, rng):
    """Reach the block (gripper open; 30 + k samples, the last at the block), grasp, carry it
    home (gripper closed; 28 + k samples). The block's position differs by up to 16 cm between
    demonstrations, so the reach's end points agree in the block's frame, not the torso's."""
    target = np.array([0.6, 0.0, -0.1]) + rng.uniform(-0.08, 0.08, 3) * [1, 1, 0]
    path = np.vstack([_reach(HOME, target, 30 + k), _reach(target, HOME, 28 + k)])
    path += rng.normal(0, 2e-4, path.shape)
    T = path.shape[0]
    quat = np.tile([0, 0.7071, 0, 0.7071], (T, 1))
    grip = np.concatenate([np.full(30 + k, 0.08), np.full(28 + k, 0.02)])[:, None]
    arm = np.hstack([path, quat, grip]).tolist()
    other = np.tile([0.3, -0.4, 0.1, 0, 0, 0, 1, 0.0], (T, 1)).tolist()
    obj = [*target, 0, 0, 0, 1]
    return m.Demonstration(
        stamp_ns=0,
        demo_id=f"d{k}",
        start_ns=0,
        end_ns=T * 100_000_000,
        times_ns=[i * 100_000_000 for i in range(T)],
        left=arm,
        right=other,
        active_arm=["left"] * T,
        object_poses={"block": [obj] * T},
    )


def test_segments_map_to_samples_and_get_frames():
    from services.segmenter.config import SegmenterConfig

    rng = np.random.default_rng(3)
    demos = [_demo(k, rng) for k in range(4)]
    calls = []
    seg = segment_demonstrations(
        demos,
        # the service's sampler settings for robot demonstrations, a short run
        sampler=SegmenterConfig().sampler.model_copy(update={"chains": 2, "iterations": 60, "workers": 1}),
        seed=5,
        request_id="r1",
        progress=lambda arm, c, done, total: calls.append((arm, c, done, total)),
    )
    assert calls and all(arm == "left" for arm, *_ in calls)
    assert [d.demo_id for d in seg.demos] == ["d0", "d1", "d2", "d3"], "only the active arm is segmented"
    for demo, ds in zip(demos, seg.demos):
        assert len(ds.labels) == len(demo.times_ns)
        assert ds.segments[0].start == 0 and ds.segments[-1].end == len(demo.times_ns)
        assert all(a.end == b.start for a, b in zip(ds.segments, ds.segments[1:]))
        assert all(s.skill.startswith("left/") for s in ds.segments)
    # The segment that ends at the block is grounded in the block's frame in every demo;
    # the one that ends at home in the torso frame.
    for k, ds in enumerate(seg.demos):
        at_block = 29 + k  # the reach's last sample
        containing = [s for s in ds.segments if s.start <= at_block < s.end]
        assert len(containing) == 1, ds.segments
        assert containing[0].frame == "block", f"{ds.demo_id}: the segment ending at the block: {containing[0]}"
        assert containing[0].skill.endswith("@block")
        assert ds.segments[-1].frame == m.TORSO_FRAME, f"{ds.demo_id}: the segment ending at home: {ds.segments[-1]}"
    assert seg.chains == 2 and len(seg.chain_log_probabilities) == 2


def test_segmentation_is_reproducible():
    rng = np.random.default_rng(4)
    demos = [_demo(k, rng) for k in range(3)]
    cfg = SamplerConfig(chains=2, iterations=30, workers=1)
    a = segment_demonstrations(demos, sampler=cfg, seed=9)
    b = segment_demonstrations(demos, sampler=cfg, seed=9)
    assert a.model_dump() == b.model_dump()


def test_progress_gate_is_order_independent():
    def run(order):
        gate = ProgressGate(chains=2, steps=4)
        out = []
        for chain, done in order:
            out += gate.update("left", chain, done, 100)
        return out

    a = run([(0, 10), (0, 50), (1, 30), (1, 100), (0, 100)])
    b = run([(1, 30), (0, 10), (1, 100), (0, 50), (0, 100)])
    assert a == b == [("left", 25, 100), ("left", 50, 100), ("left", 75, 100), ("left", 100, 100)]


def test_lfd_segment_reads_a_recorded_session(tmp_path):
    """A session MCAP with only the segmenter's inputs: demonstrations are assembled from it."""
    import json

    from tools.cli import main

    _write_session(tmp_path, session_id="s", n_demos=3, seed=1)
    out = tmp_path / "r.json"
    assert main(["segment", str(tmp_path / "s.mcap"), "--chains", "1", "--iters", "20", "--workers", "1", "--out", str(out)]) == 0
    doc = json.loads(out.read_text())
    assert [e["file"].split("#")[1] for e in doc["inputs"]] == ["demo-001/left", "demo-002/left", "demo-003/left"]
    assert all(len(e["labels"]) == 58 + k * 2 for k, e in enumerate(doc["inputs"]))


def test_lfd_segment_refuses_a_session_without_demonstrations(tmp_path, capsys):
    from services.recording import SessionWriter, channel_specs
    from tools.cli import main

    with SessionWriter(directory=tmp_path, session_id="e", channels=channel_specs(with_foxglove=False), rotate_size_bytes=1 << 30):
        pass
    assert main(["segment", str(tmp_path / "e.mcap"), "--out", str(tmp_path / "x.json")]) == 2
    assert "no demonstrations" in capsys.readouterr().err


def test_short_runs_are_absorbed_by_the_longer_neighbour():
    from services.segmenter.pipeline import absorb_short_runs

    labels = np.array([0] * 6 + [1] + [0] * 2 + [2] * 8 + [3, 3] + [2] * 3 + [-1] * 4 + [5] + [4] * 5)
    out = absorb_short_runs(labels, 3)
    expected = np.array([0] * 9 + [2] * 13 + [-1] * 4 + [4] * 6)
    np.testing.assert_array_equal(out, expected)
    np.testing.assert_array_equal(absorb_short_runs(labels, 1), labels)


def test_smoothing_keeps_quaternions_unit_and_edges():
    from services.segmenter.preprocess import smooth_stream

    rng = np.random.default_rng(0)
    v = np.hstack([np.cumsum(rng.normal(0, 0.01, (50, 3)), 0), np.tile([0, 0, 0, 1.0], (50, 1)) + rng.normal(0, 0.01, (50, 4)), np.ones((50, 1))])
    out = smooth_stream(v, 1.0)
    np.testing.assert_allclose(np.linalg.norm(out[:, 3:7], axis=1), 1.0)
    assert np.diff(out[:, :3], 2, axis=0).std() < np.diff(v[:, :3], 2, axis=0).std()
    np.testing.assert_array_equal(smooth_stream(v, 0), v)


def _write_session(tmp_path, *, session_id: str, n_demos: int, seed: int):
    """A recorded session (tmp_path/<session_id>.mcap) of ``n_demos`` left-arm demonstrations."""
    from schemas import topics as T
    from schemas.geometry import Pose
    from services.bus.node import encode
    from services.recording import SessionWriter, channel_specs

    rng = np.random.default_rng(seed)
    msgs, t = [], 0
    for k in range(n_demos):
        demo = _demo(k, rng)
        msgs.append((T.TELEOP_EVENT, m.TeleopEvent(stamp_ns=t, kind="demo_start", arm="left")))
        for row in demo.left:
            arm = m.ArmState(torso_from_tool=Pose.from_list(row[:7]), gripper_opening_m=row[7])
            other = m.ArmState(torso_from_tool=Pose.from_list([0.3, -0.4, 0.1, 0, 0, 0, 1]), gripper_opening_m=0.0)
            msgs.append((T.ROBOT_STATE, m.RobotState(stamp_ns=t, joint_names=[], joint_positions_rad=[], joint_velocities_rad_s=[], left=arm, right=other)))
            t += 100_000_000
        msgs.append((T.TELEOP_EVENT, m.TeleopEvent(stamp_ns=t, kind="demo_end")))
        t += 100_000_000
    with SessionWriter(directory=tmp_path, session_id=session_id, channels=channel_specs(with_foxglove=False), rotate_size_bytes=1 << 30) as w:
        for i, (topic, msg) in enumerate(msgs):
            w.write(topic.key, encode(msg), log_time_ns=i + 1, publish_time_ns=msg.stamp_ns, sequence=i)
    return tmp_path / f"{session_id}.mcap"


def test_lfd_segment_on_a_session_uses_the_service_settings_and_takes_overrides(tmp_path, capsys):
    import json

    from services.segmenter.config import SegmenterConfig
    from tools.cli import main

    session = _write_session(tmp_path, session_id="q", n_demos=2, seed=2)
    out = tmp_path / "r.json"
    base = ["segment", str(session), "--chains", "1", "--iters", "5", "--workers", "1", "--out", str(out)]
    assert main(base) == 0
    config = json.loads(out.read_text())["config"]
    service = SegmenterConfig().sampler
    assert (config["sigma_prior"], config["nu0_extra"]) == (service.sigma_prior, service.nu0_extra)
    assert (config["chains"], config["iterations"]) == (1, 5)
    assert main([*base, "--set", "k0=2", "--set", "sigma_prior=hughes", "--set", "checkpoints=[5]"]) == 0
    config = json.loads(out.read_text())["config"]
    assert (config["k0"], config["sigma_prior"], config["checkpoints"], config["nu0_extra"]) == (2.0, "hughes", [5], service.nu0_extra)
    assert main([*base, "--set", "no_such_knob=1"]) == 2
    assert "no_such_knob" in capsys.readouterr().err
    assert main([*base, "--set", "k0"]) == 2
    assert "KEY=VALUE" in capsys.readouterr().err


def test_lfd_segment_scores_a_session_against_an_experiments_phases(tmp_path, capsys):
    import json

    from tools.cli import main

    session = _write_session(tmp_path, session_id="p", n_demos=2, seed=3)
    phases = {"demo-001": [{"skill": "reach", "start_ns": 0, "end_ns": 2_900_000_000},
                           {"skill": "return home", "start_ns": 2_900_000_000, "end_ns": 5_800_000_000}]}
    result = tmp_path / "result.json"
    result.write_text(json.dumps({"task": "pick-place", "phases": phases}))
    out = tmp_path / "r.json"
    base = ["segment", str(session), "--chains", "1", "--iters", "10", "--workers", "1", "--out", str(out)]
    assert main([*base, "--phases", str(result)]) == 0
    doc = json.loads(out.read_text())
    skills = doc["paper_skills"]
    assert skills["phases"] == 2 and [d["demo_id"] for d in skills["demos"]] == ["demo-001"]
    # each phase is judged by the segment that covers most of it, against the skill's frame
    segments = next(e["segments"] for e in doc["inputs"] if "demo-001/" in e["file"])
    for row, (lo, hi), expected in zip(skills["demos"][0]["phases"], [(0, 29), (29, 58)], ["red_block", "torso"]):
        overlap = [max(0, min(hi, s["end"]) - max(lo, s["start"])) for s in segments]
        dominant = segments[int(np.argmax(overlap))]
        assert (row["frame"], row["expected_frame"]) == (dominant["frame"], expected)
        assert row["recognised"] == (dominant["frame"] == expected)
    assert skills["recognised"] == sum(r["recognised"] for r in skills["demos"][0]["phases"])
    # bad phase files: a clear message and exit 2
    result.write_text(json.dumps({"task": "pick-place"}))
    assert main([*base, "--phases", str(result)]) == 2
    assert "no 'phases'" in capsys.readouterr().err
    result.write_text(json.dumps({"task": "pick-place", "phases": {"demo-009": phases["demo-001"]}}))
    assert main([*base, "--phases", str(result)]) == 2
    assert "none of these demonstrations" in capsys.readouterr().err
    result.write_text(json.dumps({"task": "pick-place", "phases": {"demo-001": [{"skill": "reach", "start_ns": 5, "end_ns": 1}]}}))
    assert main([*base, "--phases", str(result)]) == 2
    assert "ends before it starts" in capsys.readouterr().err
    assert main([*base, "--phases", str(tmp_path / "missing.json")]) == 2
    assert "cannot read" in capsys.readouterr().err
    matrix = tmp_path / "m.txt"
    np.savetxt(matrix, np.random.default_rng(0).normal(size=(20, 2)))
    assert main(["segment", str(matrix), "--phases", str(result), "--out", str(out)]) == 2
    assert "not matrix files" in capsys.readouterr().err
    assert main(["segment", str(matrix), "--preprocess", "orientation=quaternion", "--out", str(out)]) == 2
    assert "not matrix files" in capsys.readouterr().err


def test_lfd_segment_takes_preprocessing_settings_for_a_session(tmp_path, capsys):
    import json

    from services.segmenter.config import PreprocessConfig
    from tools.cli import main

    session = _write_session(tmp_path, session_id="q", n_demos=2, seed=3)
    out = tmp_path / "r.json"
    base = ["segment", str(session), "--chains", "1", "--iters", "5", "--workers", "1", "--out", str(out)]
    assert main(base) == 0
    assert json.loads(out.read_text())["preprocess"] == PreprocessConfig().model_dump(mode="json")
    assert main([*base, "--preprocess", "orientation=quaternion", "--preprocess", "idle_min_s=1.0"]) == 0
    doc = json.loads(out.read_text())["preprocess"]
    assert (doc["orientation"], doc["idle_min_s"]) == ("quaternion", 1.0)
    assert main([*base, "--preprocess", "orientation=euler"]) == 2
    assert "orientation" in capsys.readouterr().err
    assert main([*base, "--preprocess", "idle_min_s"]) == 2
    assert "--preprocess needs KEY=VALUE" in capsys.readouterr().err


def test_lfd_segment_takes_the_grasp_split_for_a_session(tmp_path, capsys):
    import json

    from tools.cli import main

    session = _write_session(tmp_path, session_id="g", n_demos=2, seed=3)
    out = tmp_path / "r.json"
    base = ["segment", str(session), "--chains", "1", "--iters", "5", "--workers", "1", "--out", str(out)]
    assert main(base) == 0
    assert json.loads(out.read_text())["frames"]["grasp_split_m"] == 0.0, "off unless asked for"
    assert main([*base, "--grasp-split", "0.05"]) == 0
    assert json.loads(out.read_text())["frames"]["grasp_split_m"] == 0.05
    assert main([*base, "--grasp-split", "-1"]) == 2
    assert "--grasp-split must be at least 0" in capsys.readouterr().err
