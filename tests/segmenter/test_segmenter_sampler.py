"""End-to-end sampler behaviour on small synthetic sets: recovery and reproducibility."""

import numpy as np
import pytest

from services.segmenter.bparhmm import SamplerConfig, fit, segments_from_labels
from services.segmenter.bparhmm.synthetic import ar_switching_set
from services.segmenter.metrics import hamming_distance


@pytest.fixture(scope="module")
def small_set():
    return ar_switching_set(5, n_seq=3, T=150, D=2, n_states=3, per_seq=2, self_p=0.97)


def test_recovers_known_segmentation(small_set):
    seqs, labels = small_set
    res = fit(seqs, SamplerConfig(iterations=60, workers=1), seed=1, chains=2)
    assert hamming_distance(labels, res.labels) < 0.1
    assert [l.shape[0] for l in res.labels] == [s.shape[0] for s in seqs]
    assert len(res.traces) == 2 and all(t.log_probs.shape == (60,) for t in res.traces)
    assert res.log_prob == max(t.log_prob for t in res.traces)
    for lab, segs in zip(res.labels, res.segments):
        assert segs[0].start == 0 and segs[-1].end == lab.shape[0]
        for s in segs:
            assert np.all(lab[s.start:s.end] == s.label)


def test_every_move_switch_off_still_runs(small_set):
    seqs, _ = small_set
    cfg = SamplerConfig(iterations=3, move_shared=False, move_unique=False, move_split_merge=False,
                        move_alpha_kappa=False, move_gamma=False, move_c=False, workers=1)
    res = fit(seqs, cfg, seed=0, chains=1)
    assert np.isfinite(res.log_prob)


def test_same_seed_same_result_bit_for_bit(small_set):
    seqs, _ = small_set
    cfg = SamplerConfig(iterations=15, workers=1)
    a = fit(seqs, cfg, seed=11, chains=2)
    b = fit(seqs, cfg, seed=11, chains=2)
    c = fit(seqs, cfg, seed=12, chains=2)
    assert all(np.array_equal(x, y) for x, y in zip(a.labels, b.labels))
    assert a.log_prob == b.log_prob
    assert all(np.array_equal(x.log_probs, y.log_probs) for x, y in zip(a.traces, b.traces))
    assert not all(np.array_equal(x.log_probs, y.log_probs) for x, y in zip(a.traces, c.traces))


def test_result_independent_of_worker_count(small_set):
    seqs, _ = small_set
    reports: dict[int, list] = {1: [], 2: []}
    one = fit(seqs, SamplerConfig(iterations=8, workers=1), seed=5, chains=2, progress=lambda *r: reports[1].append(r))
    two = fit(seqs, SamplerConfig(iterations=8, workers=2), seed=5, chains=2, progress=lambda *r: reports[2].append(r))
    assert all(np.array_equal(x, y) for x, y in zip(one.labels, two.labels))
    assert [t.log_prob for t in one.traces] == [t.log_prob for t in two.traces]
    # every chain's end is reported, however late a worker's last report reaches its queue
    for calls in reports.values():
        assert {(chain, done) for chain, done, _total in calls if done == 8} == {(0, 8), (1, 8)}


def test_single_sequence_and_order_two(small_set):
    seqs, labels = small_set
    res = fit(seqs[:1], SamplerConfig(iterations=20, order=2, workers=1), seed=2, chains=1)
    assert res.labels[0].shape == (seqs[0].shape[0],)
    assert res.labels[0][0] == res.labels[0][2] and res.labels[0][1] == res.labels[0][2]
    assert res.features[0].A.shape == (2, 4)


def test_segments_from_labels():
    segs = segments_from_labels(np.array([3, 3, 1, 1, 1, 3]))
    assert [(s.start, s.end, s.label) for s in segs] == [(0, 2, 3), (2, 5, 1), (5, 6, 3)]
