"""FSA construction and node splitting (paper 4.2.2) on hand-built segmentations: one case per
criterion, one where nothing may split, the iteration to a fixed point, the KS direction."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from schemas import messages as m
from services.planner.errors import FsaError
from services.planner.fsa.construction import END, START, fsa_from_segmentation
from services.planner.fsa.splitting import FRAMES, LENGTHS, SUCCESSORS, find_split, ks_critical_value, ks_two_sample, split_nodes


def segmentation(demos: dict[str, list[tuple]]) -> m.Segmentation:
    """demo_id -> its segments in time order, each ``(arm, label, frame, length)``."""
    entries: dict[tuple[str, str], m.DemoSegmentation] = {}
    for demo_id, segments in demos.items():
        t = 0
        for arm, label, frame, length in segments:
            entry = entries.setdefault((demo_id, arm), m.DemoSegmentation(demo_id=demo_id, arm=arm, labels=[], segments=[]))
            skill = f"{arm}/{label}" + (f"@{frame}" if frame else "")
            entry.segments.append(m.Segment(start=t, end=t + length, label=label, skill=skill, frame=frame))
            t += length
    return m.Segmentation(
        stamp_ns=0, request_id="hand", demos=list(entries.values()), seed=0, chains=1, iterations=1, log_probability=0.0,
        chain_log_probabilities=[0.0],
    )


def L(label: int, frame: str | None = "torso", length: int = 10) -> tuple:
    return ("left", label, frame, length)


def test_construction_orders_both_arms_in_time_and_counts_transitions():
    seg = segmentation({
        "d1": [L(0), ("right", 0, "torso", 8), L(1)],
        "d2": [L(0), L(1), L(2, length=2)],  # the 2-sample segment is too short to be a skill: dropped
    })
    g = fsa_from_segmentation(seg, min_segment_samples=3)
    assert g.node_order == ("left-0", "right-0", "left-1")
    assert g.edges == {(START, "left-0"): 2, ("left-0", "right-0"): 1, ("right-0", "left-1"): 1, ("left-1", END): 2, ("left-0", "left-1"): 1}
    assert [g.exemplars[k].arm for k in g.sequences[0]] == ["left", "right", "left"], "an arm switch is a segment break"
    k = g.members["left-1"][0]
    assert (g.prev(k), g.next(k)) == ("right-0", END)
    assert g.parents("left-1") == ("right-0", "left-0") and g.children("left-0") == ("right-0", "left-1")
    with pytest.raises(FsaError, match="no segment"):
        fsa_from_segmentation(segmentation({"d1": [L(0, length=2)]}))


def _only_x_differs(in_x: dict, out_x: dict, n: int = 4) -> m.Segmentation:
    """Node 1 (the one under test) follows node 0 in half the demonstrations and node 2 in the
    other half; ``in_x`` / ``out_x`` give its frame, successor label and lengths per half."""
    demos = {}
    for i in range(n):
        demos[f"a{i}"] = [L(0), L(1, in_x.get("frame", "torso"), in_x.get("lengths", [10] * n)[i]), L(in_x.get("next", 3))]
        demos[f"b{i}"] = [L(2), L(1, out_x.get("frame", "torso"), out_x.get("lengths", [10] * n)[i]), L(out_x.get("next", 3))]
    return segmentation(demos)


@pytest.mark.parametrize(
    ("in_x", "out_x", "criterion"),
    [
        ({"frame": "red_block"}, {"frame": "green_block"}, FRAMES),
        ({"next": 3}, {"next": 4}, SUCCESSORS),
        ({"lengths": [10, 11, 12, 13]}, {"lengths": [30, 31, 32, 33]}, LENGTHS),
    ],
    ids=["frames", "successors", "lengths"],
)
def test_each_criterion_alone_splits_the_node_into_its_parents_halves(in_x, out_x, criterion):
    g = fsa_from_segmentation(_only_x_differs(in_x, out_x))
    assert g.parents("left-1") == ("left-0", "left-2")
    split = find_split(g, "left-1", alpha=0.05)
    assert split is not None and split.criteria == (criterion,)
    assert (split.p_in, split.p_out, split.into) == (("left-0",), ("left-2",), ("left-1-A", "left-1-B"))
    final, splits = split_nodes(g, alpha=0.05)
    assert splits[0] == split
    # The paper's edge update, corrected: A keeps P_in and D_in, B keeps P_out and D_out.
    d_in, d_out = {final.next(k) for k in final.members["left-1-A"]}, {final.next(k) for k in final.members["left-1-B"]}
    assert final.parents("left-1-A") == ("left-0",) and set(final.children("left-1-A")) == d_in
    assert final.parents("left-1-B") == ("left-2",) and set(final.children("left-1-B")) == d_out
    assert "left-1" not in final.members
    lengths_a = [final.exemplars[k].length for k in final.members["left-1-A"]]
    lengths_b = [final.exemplars[k].length for k in final.members["left-1-B"]]
    expected = ks_two_sample(np.array(lengths_a), np.array(lengths_b), alpha=0.05)
    assert split.ks.statistic == pytest.approx(expected.statistic) and split.ks.z == pytest.approx(expected.z)
    assert sorted(final.members["left-1-A"] + final.members["left-1-B"]) == sorted(g.members["left-1"])


def test_nothing_splits_with_the_same_frames_successors_and_length_distribution():
    lengths = [10, 14, 18, 22]
    demos = {}
    for i in range(4):
        frame, nxt = ("red_block", 3) if i % 2 else ("green_block", 4)
        demos[f"a{i}"] = [L(0), L(1, frame, lengths[i]), L(nxt)]
        demos[f"b{i}"] = [L(2), L(1, frame, lengths[i]), L(nxt)]
    g = fsa_from_segmentation(segmentation(demos))
    assert len(g.parents("left-1")) == 2
    assert find_split(g, "left-1", alpha=0.05) is None
    final, splits = split_nodes(g)
    assert splits == () and final.node_of == g.node_of


def test_splitting_iterates_until_no_split_applies():
    """Label 1 is reached (frame red) then left (frame green) twice per demonstration, label 0
    in between: the first split of 1 by frames gives 0 parents that differ, and so on until
    the automaton is the chain of the demonstrations."""
    demo = [L(0, "torso", 5), L(1, "red_block"), L(0, "red_block", 30), L(1, "green_block"), L(0, "green_block", 30), L(1, "torso")]
    g = fsa_from_segmentation(segmentation({f"d{i}": demo for i in range(5)}))
    assert g.node_order == ("left-0", "left-1")
    final, splits = split_nodes(g, alpha=0.05)
    assert len(splits) >= 3
    assert len(final.node_order) == 6
    path = [START]
    while path[-1] != END:
        children = final.children(path[-1])
        assert len(children) == 1, f"{path[-1]} branches: {children}"
        path.append(children[0])
    assert len(path) == 8, "a linear chain start -> 6 nodes -> end"
    for node in final.node_order:
        assert find_split(final, node, alpha=0.05) is None, f"{node} could still split: not a fixed point"
    assert split_nodes(g, alpha=0.05) == (final, splits), "deterministic"


def test_ks_direction_and_statistic():
    clear = ks_two_sample(np.array([10, 11, 12, 13, 14]), np.array([30, 31, 32, 33, 34]), alpha=0.05)
    assert clear.statistic == 1.0 and clear.z == pytest.approx(np.sqrt(2.5)) and clear.rejects, "a clear length difference splits"
    same = ks_two_sample(np.array([10, 11, 12, 13, 14]), np.array([10, 11, 12, 13, 14]), alpha=0.05)
    assert same.statistic == 0.0 and not same.rejects, "identical lengths do not"
    assert ks_critical_value(0.05) == pytest.approx(1.3581, abs=1e-4)
    assert not ks_two_sample(np.array([1, 2, 3]), np.array([7, 8, 9]), alpha=0.05).rejects, "3 vs 3 is too few to tell"
    rng = np.random.default_rng(5)
    for _ in range(20):
        a, b = rng.integers(5, 40, rng.integers(2, 15)), rng.integers(5, 40, rng.integers(2, 15))
        assert ks_two_sample(a, b, alpha=0.05).statistic == pytest.approx(stats.ks_2samp(a, b).statistic)
    with pytest.raises(ValueError):
        ks_critical_value(1.5)


def test_demonstrations_with_an_unframed_segment_are_left_out_unless_none_is_framed():
    from services.planner.fsa.learned import learn_fsa

    seg = segmentation({"d1": [L(0), L(1, "red_block")], "d2": [L(0), L(1, None)], "d3": [L(0), L(2, "red_block")]})
    learned = learn_fsa(seg, None, split=True)
    assert learned.graph.demo_ids == ("d1", "d3") and learned.left_out == {"d2": "segment left/1 (left/1) has no frame"}
    assert learn_fsa(seg, None, split=True, require_framed=False).graph.demo_ids == ("d1", "d2", "d3")
    none_framed = segmentation({"d1": [L(0, None)], "d2": [L(1, None)]})
    assert learn_fsa(none_framed, None, split=False).graph.demo_ids == ("d1", "d2"), "all of them rather than nothing"
