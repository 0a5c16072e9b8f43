"""Invariants of the compiled sweep: incremental likelihoods, anchor proposal, joint log prob."""

import math

import numpy as np
import pytest
from scipy.special import gammaln

from services.segmenter.bparhmm import SamplerConfig, anchors, fit, joint, linalg_jit, mniw
from services.segmenter.bparhmm.sampler import Sampler, build_ar_data
from services.segmenter.bparhmm.synthetic import ar_switching_set
from tests.segmenter.reference_hmm import ar_loglik


@pytest.fixture(scope="module")
def data():
    seqs, _ = ar_switching_set(3, n_seq=3, T=120, D=2, n_states=3, per_seq=2)
    return build_ar_data(seqs, 1)


def test_incremental_loglik_and_caches_stay_exact(data):
    s = Sampler(data, SamplerConfig(), np.random.default_rng(0))
    for _ in range(25):
        s.sweep()
        st = s.state
        K = s.K
        L = np.linalg.cholesky(st.Sigma)
        L_inv = np.linalg.inv(L)
        logdet = 2 * np.log(np.diagonal(L, axis1=1, axis2=2)).sum(1)
        np.testing.assert_allclose(s.buffers.L_inv[:K], L_inv, rtol=1e-7, atol=1e-9)
        np.testing.assert_allclose(s.buffers.logdet_sigma[:K], logdet, rtol=1e-9, atol=1e-9)
        ref = ar_loglik(data.Y, data.X, st.A, L_inv, logdet)
        np.testing.assert_allclose(s.ll, ref, rtol=1e-7, atol=1e-7)
        # z only uses owned features, every sequence owns one, unused slots are clear
        for i in range(data.n_seq):
            assert st.F[i].any()
            assert np.all(st.F[i, np.unique(st.z[data.seq(i)])])
        assert not s.buffers.F[:, K:].any()
        assert np.all(st.F.any(axis=0) | st.frozen)


def test_joint_log_prob_matches_numpy_reference(data):
    s = Sampler(data, SamplerConfig(), np.random.default_rng(1))
    for _ in range(10):
        s.sweep()
    st, cfg, p = s.state, s.cfg, s.prior
    N = s.n_all
    m = st.F.sum(0) + st.lib_counts
    H = np.sum(st.c / (st.c + np.arange(N)))
    ref = (np.sum(m > 0) * math.log(st.gamma * st.c) - st.gamma * H
           + np.sum(gammaln(m[m > 0]) + gammaln(N - m[m > 0] + st.c) - gammaln(N + st.c)))
    for i in range(data.n_seq):
        ref += joint.seq_log_pz(st.z[data.seq(i)], int(st.F[i].sum()), st.alpha, st.kappa)
    for k in range(s.K):
        sel = st.z == k
        if sel.any():
            ref += mniw.log_marginal(p, mniw.suff_stats(data.Y[sel], data.X[sel]))

    def lg(x, a, b):
        return a * math.log(b) - math.lgamma(a) + (a - 1) * math.log(x) - b * x

    ref += (lg(st.alpha, *cfg.alpha_prior) + lg(st.kappa, *cfg.kappa_prior) + lg(st.gamma, *cfg.gamma_prior)
            + lg(st.c, *cfg.c_prior))
    assert s.joint_log_prob() == pytest.approx(ref, rel=1e-9)
    s._stats_fresh = False  # the recomputing path must agree with the cached statistics
    assert s.joint_log_prob() == pytest.approx(ref, rel=1e-9)


def test_anchor_proposal_is_normalised_and_matches_draws():
    rng = np.random.default_rng(2)
    T = 12
    z = np.array([0, 0, 0, 1, 1, 2, 2, 2, 0, 0, 1, 1])
    emb = rng.standard_normal((T, 3))
    w, u = np.empty(T), np.empty(T)
    t1 = 4
    anchors.anchor_similarity(t1, emb, 2.0, w, u)
    q = np.array([0.0 if t == t1 else math.exp(anchors.anchor_log_q(t, t1, z, w, u, 0.1)) for t in range(T)])
    assert q.sum() == pytest.approx(1.0, rel=1e-12)
    linalg_jit.seed(3)
    n = 40000
    draws = np.bincount([anchors.draw_anchor_partner(t1, z, w, u, 0.1) for _ in range(n)], minlength=T) / n
    assert draws[t1] == 0.0
    assert np.max(np.abs(draws - q)) < 0.01


def test_anchor_embedding_is_deterministic(data):
    a, h = anchors.anchor_embedding(data.Y, data.X, data.starts, half=7, ridge=0.5, components=4, bandwidth_frac=0.1)
    b, g = anchors.anchor_embedding(data.Y, data.X, data.starts, half=7, ridge=0.5, components=4, bandwidth_frac=0.1)
    assert a.shape == (data.Y.shape[0], 4) and h > 0
    assert np.array_equal(a, b) and h == g


def test_uniform_anchor_mode_and_checkpoints(data):
    seqs, labels = ar_switching_set(3, n_seq=3, T=120, D=2, n_states=3, per_seq=2)
    cfg = SamplerConfig(iterations=20, workers=1, anchor_mode="uniform", checkpoints=(5, 20))
    res = fit(seqs, cfg, seed=4, chains=2)
    for tr in res.traces:
        assert [c[0] for c in tr.checkpoints] == [5, 20]
        assert tr.checkpoints[-1][1] == tr.log_prob
        assert [l.shape[0] for l in tr.checkpoints[-1][2]] == [s.shape[0] for s in seqs]
    assert res.traces[res.chosen_chain].acceptance["split"][1] + res.traces[res.chosen_chain].acceptance["merge"][1] > 0
