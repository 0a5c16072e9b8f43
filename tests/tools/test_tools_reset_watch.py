"""ResetWatch: when a reset took effect and when perception caught up with it (pure, no bus)."""

from __future__ import annotations

from schemas import messages as m
from tools.teach_cmd import ResetWatch

S = 1_000_000_000


def _truth(stamp_ns: int, *, task: str = "pick-place", config: str = "demo-2") -> m.GroundTruthPoses:
    return m.GroundTruthPoses(stamp_ns=stamp_ns, task=task, config=config, objects=[])


def _poses(stamp_ns: int) -> m.ObjectPoses:
    return m.ObjectPoses(stamp_ns=stamp_ns, objects=[])


def _watch(settle_s: float = 1.5) -> ResetWatch:
    return ResetWatch(task="pick-place", config="demo-2", settle_s=settle_s)


def test_reset_counts_from_the_first_ground_truth_of_the_new_configuration():
    watch = _watch()
    watch.feed(_truth(1 * S, config="demo-1"))  # still the previous scene
    watch.feed(_truth(2 * S, task="whiteboard"))  # another task's configuration of that name
    assert watch.reset_ns is None and not watch.settled(10 * S)
    watch.feed(_truth(3 * S))
    watch.feed(_truth(4 * S))
    assert watch.reset_ns == 3 * S


def test_object_poses_before_the_reset_or_too_early_do_not_count():
    watch = _watch(1.5)
    watch.feed(_poses(9 * S))  # before the reset is seen: ignored even though its stamp is late
    watch.feed(_truth(3 * S))
    assert not watch.perceived
    watch.feed(_poses(3 * S + int(1.5 * S) - 1))
    assert not watch.perceived and watch.perceived_ns is None


def test_perception_catches_up_at_the_first_image_taken_settle_s_after_the_reset():
    watch = _watch(1.5)
    watch.feed(_truth(3 * S))
    watch.feed(_poses(int(4.5 * S)))
    watch.feed(_poses(5 * S))
    assert watch.perceived and watch.perceived_ns == int(4.5 * S)


def test_settled_compares_a_stamp_with_the_reset_plus_settle_time():
    watch = _watch(1.0)
    assert not watch.settled(100 * S)  # no reset yet
    watch.feed(_truth(2 * S))
    assert not watch.settled(3 * S - 1)
    assert watch.settled(3 * S)


def test_other_messages_are_ignored():
    watch = _watch()
    watch.feed(m.SimControl(stamp_ns=7 * S, command="reset", task="pick-place", config="demo-2"))
    assert watch.reset_ns is None and watch.perceived_ns is None
