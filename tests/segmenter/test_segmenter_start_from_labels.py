"""Sampler.start_from_labels: a chain started from a given labelling (the bench's posterior check)."""

import numpy as np
import pytest

from services.segmenter.bparhmm import SamplerConfig
from services.segmenter.bparhmm.sampler import Sampler, build_ar_data
from services.segmenter.bparhmm.synthetic import ar_switching_set
from services.segmenter.errors import ConfigError


@pytest.fixture(scope="module")
def labelled():
    seqs, labels = ar_switching_set(5, n_seq=3, T=150, D=2, n_states=3, per_seq=2)
    return build_ar_data(seqs, 1), labels


def _ar_labels(labels):
    return np.concatenate([np.asarray(l)[1:] for l in labels]).astype(np.int64)


def test_state_is_the_labelling_with_dense_ids_and_usage_ownership(labelled):
    data, labels = labelled
    z = _ar_labels(labels) * 7 + 3  # sparse ids: renumbered densely
    s = Sampler(data, SamplerConfig(), np.random.default_rng(0))
    s.start_from_labels(z)
    st = s.state
    _, dense = np.unique(z, return_inverse=True)
    np.testing.assert_array_equal(st.z, dense)
    assert s.K == len(np.unique(z))
    for i in range(data.n_seq):
        used = set(np.unique(dense[data.seq(i)]).tolist())
        assert set(np.flatnonzero(st.F[i]).tolist()) == used
    assert np.isfinite(s.joint_log_prob())


def test_ar_parameters_are_drawn_for_the_given_labels(labelled):
    data, labels = labelled
    z = _ar_labels(labels)
    s = Sampler(data, SamplerConfig(), np.random.default_rng(1))
    s.start_from_labels(z)
    for k in range(s.K):
        X, Y = data.X[z == k], data.Y[z == k]
        A_ls = np.linalg.lstsq(X, Y, rcond=None)[0].T
        assert np.abs(s.state.A[k] - A_ls).max() < 0.25, k
    s.sweep()  # and the chain goes on from there
    assert np.isfinite(s.joint_log_prob())


def test_bad_labels_are_refused(labelled):
    data, labels = labelled
    s = Sampler(data, SamplerConfig(), np.random.default_rng(0))
    z = _ar_labels(labels)
    with pytest.raises(ConfigError):
        s.start_from_labels(z[:-1])
    with pytest.raises(ConfigError):
        s.start_from_labels(z.astype(float))
    bad = z.copy()
    bad[0] = -1
    with pytest.raises(ConfigError):
        s.start_from_labels(bad)
