"""Split-merge with sequential allocation (Hughes, Fox, Sudderth 2012), compiled (numba,
``cache=True``): the proposal loop, the sequential allocation of one feature's steps into
two, and the paired MNIW posterior whose exact predictives drive the allocation.

A proposal picks two anchor steps (the second from anchors.draw_anchor_partner when the
anchors are data-driven). Anchors in one feature propose to split it: its sequences (the
anchors' first, then the others in random order) each choose to own a, b or both, and the
steps of a sequence owning both go to a or b in time order, each drawn from the candidates'
predictives times the sticky transition counts so far. Anchors in two features propose to
merge them, scored with the probability of the reverse split (the same allocation, forced
to the current labels). Both are accepted on the collapsed joint (joint.py) with eta and
theta integrated out; frozen features are never split or merged.

Paired posterior: both candidates' MNIW posteriors sit side by side in one
:class:`PairedPosterior` so that every inner loop runs over 2P or 2D entries (better
vectorised than two P-loops), updated by rank-one (Sherman-Morrison) steps after every
allocated step; the predictive of one pair is a matrix-variate t.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from services.segmenter.bparhmm.anchors import anchor_log_q, anchor_similarity, draw_anchor_partner
from services.segmenter.bparhmm.gibbs_moves import draw_eta_feature
from services.segmenter.bparhmm.hmm import NEG_INF, draw_index
from services.segmenter.bparhmm.joint import ibp_feature_term, seq_log_pz
from services.segmenter.bparhmm.linalg_jit import (
    FAST,
    add_point,
    add_step_to_slot,
    chol_jitter,
    logml_stats,
    posterior_into,
    range_stats,
    shuffle_prefix,
    tril_inv,
)

LOG_PI = math.log(math.pi)
LOG_HALF = math.log(0.5)


# ----------------------------------------------------------------------------- bundles
class PairedPosterior(NamedTuple):
    """The MNIW posteriors of the two candidate features c = 0 (a), 1 (b) side by side."""

    #: (P, 2P): K_inv[j, c P + i] = K_N^-1[j, i] of candidate c
    K_inv: np.ndarray
    #: (P, 2D): M_T[i, c D + d] = M_N[d, i]
    M_T: np.ndarray
    #: (D, 2D): S_inv[f, c D + d] = S_N^-1[f, d]
    S_inv: np.ndarray
    #: (2, 4): per candidate (log|S_N|, nu_N, lgamma((nu_N + 1) / 2) - lgamma((nu_N + 1 - D) / 2), n)
    scal: np.ndarray
    #: (2P,) K^-1 x, (2D,) e = y - M x and (2D,) S^-1 e of both candidates, as the last
    #: pair_predictive left them for the matching pair_update
    v: np.ndarray
    e: np.ndarray
    w: np.ndarray


class PosteriorWork(NamedTuple):
    """Scratch of one posterior recomputed from statistics (pair_from_stats)."""

    #: (P, P) K_N, its Cholesky factor and that factor's inverse
    KN: np.ndarray
    LK: np.ndarray
    LK_inv: np.ndarray
    #: (D, P) M_N
    MN: np.ndarray
    #: (D, D) S_N, its Cholesky factor and that factor's inverse
    SN: np.ndarray
    LS: np.ndarray
    LS_inv: np.ndarray


class AllocationPlan(NamedTuple):
    """What one sequential allocation allocates (S sequences, n steps)."""

    #: (n,) int64 AR step indices (global, anchors excluded), grouped by sequence in
    #: visiting order, sequence s owning steps[seq_ptr[s]:seq_ptr[s + 1]] in time order
    steps: np.ndarray
    #: (S + 1,) int64
    seq_ptr: np.ndarray
    #: (S, 3) bool allowed ownership options per sequence (0 a only, 1 b only, 2 both)
    option_mask: np.ndarray
    #: (T,) bool: every step of the feature(s) (anchors included)
    in_set: np.ndarray
    #: (T,) int8: 0 / 1 for the two anchors on entry; filled with 0 (a) / 1 (b) on exit; in
    #: forced mode it already holds the labels to score
    labels: np.ndarray
    #: score labels and forced_options (the reverse split of a merge) instead of drawing
    forced: bool
    #: (S,) int64 options to score in forced mode
    forced_options: np.ndarray
    #: the anchor steps that seed a and b
    anchor_a: int
    anchor_b: int
    #: (S + n,) uniforms, one per option and one per step
    uniforms: np.ndarray


# ----------------------------------------------------------------------------- paired posterior
@njit(cache=True)
def predictive_table(nu0, D, n_max):
    """lgd[n] = lgamma((nu0 + n + 1) / 2) - lgamma((nu0 + n + 1 - D) / 2), n = 0..n_max."""
    out = np.empty(n_max + 1)
    for n in range(n_max + 1):
        nu = nu0 + n
        out[n] = math.lgamma(0.5 * (nu + 1.0)) - math.lgamma(0.5 * (nu + 1.0 - D))
    return out


@njit(cache=True)
def pair_init(pair, prior):
    """Both candidates at the prior (bundles.EmissionPrior)."""
    KK = pair.K_inv
    MM = pair.M_T
    SS = pair.S_inv
    scal = pair.scal
    K0inv = prior.K0_inv
    M0 = prior.M0
    S0inv = prior.S0_inv
    logdetS0 = prior.logdet_S0
    nu0 = prior.nu0
    lgd = prior.predictive_lgamma
    D = M0.shape[0]
    P = M0.shape[1]
    for c in range(2):
        for j in range(P):
            for i in range(P):
                KK[j, c * P + i] = K0inv[j, i]
            for d in range(D):
                MM[j, c * D + d] = M0[d, j]
        for f in range(D):
            for d in range(D):
                SS[f, c * D + d] = S0inv[f, d]
        scal[c, 0] = logdetS0
        scal[c, 1] = nu0
        scal[c, 2] = lgd[0]
        scal[c, 3] = 0.0


@njit(cache=True, fastmath=FAST, inline="always")
def pair_predictive(Y, X, t, pair):
    """Log predictives of (Y[t], X[t]) under both candidates, filling pair.v = K^-1 x,
    pair.e = y - M x, pair.w = S^-1 e for both. Returns (lp0, lp1, 1 + cc0, 1 + cc1, q0, q1)."""
    KK = pair.K_inv
    MM = pair.M_T
    SS = pair.S_inv
    scal = pair.scal
    v2 = pair.v
    e2 = pair.e
    w2 = pair.w
    D = Y.shape[1]
    P = X.shape[1]
    P2 = 2 * P
    D2 = 2 * D
    for i in range(P2):
        v2[i] = 0.0
    for j in range(P):
        xj = X[t, j]
        for i in range(P2):
            v2[i] += KK[j, i] * xj
    for d in range(D):
        e2[d] = Y[t, d]
        e2[D + d] = Y[t, d]
    for i in range(P):
        xi = X[t, i]
        for q in range(D2):
            e2[q] -= MM[i, q] * xi
    for q in range(D2):
        w2[q] = 0.0
    for f in range(D):
        e0 = e2[f]
        e1 = e2[D + f]
        for d in range(D):
            w2[d] += SS[f, d] * e0
        for d in range(D):
            w2[D + d] += SS[f, D + d] * e1
    c0 = 1.0
    c1 = 1.0
    for i in range(P):
        xi = X[t, i]
        c0 += v2[i] * xi
        c1 += v2[P + i] * xi
    q0 = 0.0
    q1 = 0.0
    for d in range(D):
        q0 += w2[d] * e2[d]
        q1 += w2[D + d] * e2[D + d]
    k = -0.5 * D * LOG_PI
    lp0 = (k - 0.5 * D * math.log(c0) - 0.5 * scal[0, 0]
           - 0.5 * (scal[0, 1] + 1.0) * math.log1p(q0 / c0) + scal[0, 2])
    lp1 = (k - 0.5 * D * math.log(c1) - 0.5 * scal[1, 0]
           - 0.5 * (scal[1, 1] + 1.0) * math.log1p(q1 / c1) + scal[1, 2])
    return lp0, lp1, c0, c1, q0, q1


@njit(cache=True, fastmath=FAST, inline="always")
def pair_update(c, pair, one_c, q, lgd):
    """Rank-one update of candidate c with the pair whose pair_predictive filled pair.v, e, w;
    one_c and q are that candidate's 1 + x^T K^-1 x and e^T S^-1 e, lgd the predictive table."""
    KK = pair.K_inv
    MM = pair.M_T
    SS = pair.S_inv
    scal = pair.scal
    v2 = pair.v
    e2 = pair.e
    w2 = pair.w
    D = SS.shape[0]
    P = KK.shape[0]
    oP = c * P
    oD = c * D
    inv_c = 1.0 / one_c
    for i in range(P):
        vi = v2[oP + i] * inv_c
        for j in range(P):
            KK[i, oP + j] -= vi * v2[oP + j]
    for i in range(P):
        vi = v2[oP + i] * inv_c
        for d in range(D):
            MM[i, oD + d] += vi * e2[oD + d]
    inv_den = 1.0 / (one_c + q)
    for f in range(D):
        wf = w2[oD + f] * inv_den
        for d in range(D):
            SS[f, oD + d] -= wf * w2[oD + d]
    scal[c, 0] += math.log1p(q / one_c)
    scal[c, 1] += 1.0
    n = scal[c, 3] + 1.0
    scal[c, 3] = n
    scal[c, 2] = lgd[int(n)]


@njit(cache=True)
def pair_from_stats(c, Sxx, Syx, Syy, n, prior, pair, work):
    """Candidate c recomputed exactly from its statistics slot c of Sxx (C, P, P), Syx
    (C, D, P), Syy (C, D, D) and its count n."""
    KK = pair.K_inv
    MM = pair.M_T
    SS = pair.S_inv
    scal = pair.scal
    lgd = prior.predictive_lgamma
    wKN = work.KN
    wLK = work.LK
    wMN = work.MN
    wSN = work.SN
    wLi = work.LK_inv
    wLs = work.LS
    wLsi = work.LS_inv
    D = prior.S0.shape[0]
    P = prior.K0.shape[0]
    nu = posterior_into(Sxx[c], Syx[c], Syy[c], n, prior.K0, prior.M0K0, prior.M0K0M0, prior.S0,
                        prior.nu0, wKN, wLK, wMN, wSN)
    tril_inv(wLK, wLi)  # K_N^-1 = LK^-T LK^-1
    for i in range(P):
        for j in range(P):
            acc = 0.0
            for q in range(max(i, j), P):
                acc += wLi[q, i] * wLi[q, j]
            KK[i, c * P + j] = acc
        for d in range(D):
            MM[i, c * D + d] = wMN[d, i]
    ld = chol_jitter(wSN, wLs)
    tril_inv(wLs, wLsi)
    for f in range(D):
        for d in range(D):
            acc = 0.0
            for q in range(max(f, d), D):
                acc += wLsi[q, f] * wLsi[q, d]
            SS[f, c * D + d] = acc
    scal[c, 0] = ld
    scal[c, 1] = nu
    scal[c, 3] = n
    scal[c, 2] = lgd[int(n)]


@njit(cache=True, fastmath=FAST)
def pair_add(c, Y, X, t, pair, lgd):
    """Add (Y[t], X[t]) to candidate c; returns its log predictive."""
    lp0, lp1, c0, c1, q0, q1 = pair_predictive(Y, X, t, pair)
    if c == 0:
        pair_update(0, pair, c0, q0, lgd)
        return lp0
    pair_update(1, pair, c1, q1, lgd)
    return lp1


# ----------------------------------------------------------------------------- sequential allocation
@njit(cache=True)
def sequential_allocation(data, prior, hyper, plan):
    """Sequential allocation of the steps of one feature into two (Hughes et al. 2012).

    data (bundles.ARSteps), prior (bundles.EmissionPrior), hyper (bundles.Hyperparameters:
    alpha and kappa weigh the sticky transition counts), plan (AllocationPlan: the steps,
    options and anchors; plan.labels receives the allocation). The proposal uses exact MNIW predictives,
    updated by rank-one steps after every step.
    Returns (log q, options (S,), logml a, logml b, logml merged).
    """
    Y = data.Y
    X = data.X
    is_first = data.is_first
    steps = plan.steps
    seq_ptr = plan.seq_ptr
    opt_mask = plan.option_mask
    in_set = plan.in_set
    alloc = plan.labels
    forced = plan.forced
    forced_opt = plan.forced_options
    anchor_a = plan.anchor_a
    anchor_b = plan.anchor_b
    u = plan.uniforms
    alpha = hyper.alpha
    kappa = hyper.kappa
    lgd = prior.predictive_lgamma
    D = Y.shape[1]
    P = X.shape[1]
    pair = PairedPosterior(np.empty((P, 2 * P)), np.empty((P, 2 * D)), np.empty((D, 2 * D)), np.empty((2, 4)),
                           np.empty(2 * P), np.empty(2 * D), np.empty(2 * D))
    Sxx = np.zeros((3, P, P))
    Syx = np.zeros((3, D, P))
    Syy = np.zeros((3, D, D))
    nn = np.zeros(3)
    pair_init(pair, prior)
    pair_add(0, Y, X, anchor_a, pair, lgd)
    add_step_to_slot(Sxx, Syx, Syy, 0, Y, X, anchor_a)
    nn[0] += 1
    pair_add(1, Y, X, anchor_b, pair, lgd)
    add_step_to_slot(Sxx, Syx, Syy, 1, Y, X, anchor_b)
    nn[1] += 1
    work = PosteriorWork(np.empty((P, P)), np.empty((P, P)), np.empty((P, P)), np.empty((D, P)),
                         np.empty((D, D)), np.empty((D, D)), np.empty((D, D)))
    S = seq_ptr.shape[0] - 1
    options = np.empty(S, np.int64)
    logq = 0.0
    ui = 0
    score = np.zeros(3)
    prob = np.zeros(3)
    cnt = np.zeros((3, 2))
    for s in range(S):
        lo = seq_ptr[s]
        hi = seq_ptr[s + 1]
        # ---- ownership option, scored with the statistics before this sequence
        score[:] = 0.0
        n_opt = 0
        for o in range(3):
            if opt_mask[s, o]:
                n_opt += 1
        for j in range(lo, hi if n_opt > 1 else lo):
            t = steps[j]
            pa, pb, _c0, _c1, _q0, _q1 = pair_predictive(Y, X, t, pair)
            score[0] += pa
            score[1] += pb
            score[2] += max(pa, pb) + LOG_HALF + math.log1p(math.exp(-abs(pa - pb)))
        n_allowed = 0
        mx = NEG_INF
        for o in range(3):
            if opt_mask[s, o]:
                n_allowed += 1
                if score[o] > mx:
                    mx = score[o]
        tot = 0.0
        for o in range(3):
            prob[o] = math.exp(score[o] - mx) if opt_mask[s, o] else 0.0
            tot += prob[o]
        for o in range(3):
            if opt_mask[s, o]:
                prob[o] = 0.9 * prob[o] / tot + 0.1 / n_allowed
        if forced:
            opt = forced_opt[s]
        else:
            opt = draw_index(prob, 3, u[ui])
        ui += 1
        options[s] = opt
        logq += math.log(prob[opt])
        # ---- allocation of the steps of this sequence
        cnt[:, :] = 0.0
        for j in range(lo, hi):
            t = steps[j]
            if opt == 2:
                if is_first[t] or not in_set[t - 1]:
                    prev = 2
                else:
                    prev = alloc[t - 1]
                p0, p1, c0, c1, q0, q1 = pair_predictive(Y, X, t, pair)
                w0 = p0 + math.log(alpha + cnt[prev, 0] + (kappa if prev == 0 else 0.0))
                w1 = p1 + math.log(alpha + cnt[prev, 1] + (kappa if prev == 1 else 0.0))
                # p(a) = 1 / (1 + exp(w1 - w0)) and both log-probabilities, overflow-free
                dw = w1 - w0
                ex = math.exp(-abs(dw))
                l1p = math.log1p(ex)
                if dw > 0.0:
                    pa = ex / (1.0 + ex)
                    log_pa = -dw - l1p
                    log_pb = -l1p
                else:
                    pa = 1.0 / (1.0 + ex)
                    log_pa = -l1p
                    log_pb = dw - l1p
                if forced:
                    lab = alloc[t]
                else:
                    lab = 0 if u[ui] < pa else 1
                ui += 1
                logq += log_pa if lab == 0 else log_pb
                cnt[prev, lab] += 1.0
                if lab == 0:
                    pair_update(0, pair, c0, q0, lgd)
                else:
                    pair_update(1, pair, c1, q1, lgd)
            else:
                lab = opt
            alloc[t] = lab
            add_step_to_slot(Sxx, Syx, Syy, lab, Y, X, t)
            nn[lab] += 1
        if opt != 2 and hi > lo:
            # a whole sequence went to one side: refresh that posterior from its statistics
            # in one block instead of one rank-one step per pair
            pair_from_stats(opt, Sxx, Syx, Syy, nn[opt], prior, pair, work)
    wP = np.empty((P, P))
    wV = np.empty((P, D))
    wD = np.empty((D, D))
    Sxx[2] = Sxx[0] + Sxx[1]
    Syx[2] = Syx[0] + Syx[1]
    Syy[2] = Syy[0] + Syy[1]
    nn[2] = nn[0] + nn[1]
    out = np.empty(3)
    for c in range(3):
        out[c] = logml_stats(Sxx[c], Syx[c], Syy[c], nn[c], prior.K0, prior.M0K0, prior.M0K0M0, prior.S0,
                             prior.nu0, prior.logml_const, wP, wV, wD)
    return logq, options, out[0], out[1], out[2]


# ----------------------------------------------------------------------------- the move
@njit(cache=True)
def split_merge_moves(data, prior, state, K, hyper, settings):
    """Split-merge with sequential allocation (Hughes et al. 2012), ``settings.tries``
    proposals, editing state (bundles.ChainBuffers) in place.

    Anchors: t1 uniform; t2 from draw_anchor_partner when settings.data_anchors (its proposal
    probability, which depends on z, enters the ratio for both directions), else uniform
    (cancels). Equal features -> split proposal by sequential allocation of the feature's
    steps (sequences in random order, steps in time order, exact MNIW predictives);
    different -> merge, scored with the reverse split's allocation probability. Accepted on
    the collapsed log p(F, z, y) (eta, theta integrated out). Frozen features are never split
    or merged. A split's new feature copies theta of the split one (the eta and theta moves
    that follow redraw it). Needs Kc >= K + tries.
    Returns (K, splits accepted, splits proposed, merges accepted, merges proposed).
    """
    Y = data.Y
    X = data.X
    starts = data.starts
    seq_of = data.seq_of
    z = state.z
    F = state.F
    frozen = state.frozen
    lib_counts = state.lib_counts
    lib_index = state.lib_index
    A = state.A
    Sigma = state.Sigma
    L_inv = state.L_inv
    logdet = state.logdet_sigma
    ll = state.ll
    eta = state.eta
    n_all = hyper.ibp_rows
    alpha = hyper.alpha
    kappa = hyper.kappa
    gamma = hyper.gamma
    c = hyper.c
    tries = settings.tries
    data_anchors = settings.data_anchors
    emb = settings.anchor_embedding
    bandwidth2 = settings.anchor_bandwidth2
    uniform_mix = settings.anchor_uniform_mix
    K0 = prior.K0
    M0K0 = prior.M0K0
    M0K0M0 = prior.M0K0M0
    S0 = prior.S0
    nu0 = prior.nu0
    const0 = prior.logml_const
    N = F.shape[0]
    T = Y.shape[0]
    D = Y.shape[1]
    P = X.shape[1]
    wP = np.empty((P, P))
    wV = np.empty((P, D))
    wD = np.empty((D, D))
    w = np.ones(T)
    uw = np.ones(T)
    order = np.empty(N, np.int64)
    others = np.empty(N, np.int64)
    opt_mask = np.ones((N, 3), np.bool_)
    forced_opt = np.zeros(N, np.int64)
    in_set = np.zeros(T, np.bool_)
    alloc = np.full(T, -1, np.int8)
    z_new = np.empty(T, np.int64)
    steps = np.empty(T, np.int64)
    ptr = np.empty(N + 1, np.int64)
    own_old = np.empty(N, np.int64)
    own_new = np.empty(N, np.int64)
    S1xx = np.empty((P, P))
    S1yx = np.empty((D, P))
    S1yy = np.empty((D, D))
    S2xx = np.empty((P, P))
    S2yx = np.empty((D, P))
    S2yy = np.empty((D, D))
    log_gc = math.log(gamma * c)
    s_acc = s_prop = m_acc = m_prop = 0
    if T < 2:
        tries = 0  # a move needs two anchor steps
    for _ in range(tries):
        t1 = np.random.randint(0, T)
        if data_anchors:
            anchor_similarity(t1, emb, bandwidth2, w, uw)
            t2 = draw_anchor_partner(t1, z, w, uw, uniform_mix)
            if t2 < 0:
                continue
        else:
            t2 = np.random.randint(0, T - 1)
            if t2 >= t1:
                t2 += 1
        k1 = z[t1]
        k2 = z[t2]
        if frozen[k1] or frozen[k2] or (k1 == k2 and K >= eta.shape[1]):
            continue  # (the capacity guard never fires when the caller sized the buffers)
        i1 = seq_of[t1]
        i2 = seq_of[t2]
        split = k1 == k2
        n_ord = 1
        order[0] = i1
        if i2 != i1:
            order[1] = i2
            n_ord = 2
        n_oth = 0
        for i in range(N):
            if (F[i, k1] or F[i, k2]) and i != i1 and i != i2:
                others[n_oth] = i
                n_oth += 1
        shuffle_prefix(others, n_oth)
        for r in range(n_oth):
            order[n_ord] = others[r]
            n_ord += 1
        for r in range(n_ord):
            i = order[r]
            opt_mask[r, 0] = i != i2
            opt_mask[r, 1] = i != i1
            opt_mask[r, 2] = True
            cnt_own = 0
            for k in range(K):
                if F[i, k]:
                    cnt_own += 1
            own_old[r] = cnt_own
        m1 = 0.0
        m2 = 0.0
        for i in range(N):
            if F[i, k1]:
                m1 += 1.0
            if F[i, k2]:
                m2 += 1.0
        for t in range(T):
            in_set[t] = z[t] == k1 or z[t] == k2
            z_new[t] = z[t]
        log_u = 0.0
        bound = 0.0
        if not split:
            # the merged state is deterministic: score it first and skip the reverse
            # allocation when even q_rev = 1 could not make the move acceptable (exact)
            range_stats(Y, X, 0, 0, S1xx, S1yx, S1yy)
            range_stats(Y, X, 0, 0, S2xx, S2yx, S2yy)
            n1 = 0.0
            n2 = 0.0
            for t in range(T):
                if z[t] == k1:
                    add_point(S1xx, S1yx, S1yy, Y[t], X[t], 1.0)
                    n1 += 1.0
                elif z[t] == k2:
                    add_point(S2xx, S2yx, S2yy, Y[t], X[t], 1.0)
                    n2 += 1.0
                    z_new[t] = k1
            l1 = logml_stats(S1xx, S1yx, S1yy, n1, K0, M0K0, M0K0M0, S0, nu0, const0, wP, wV, wD)
            l2 = logml_stats(S2xx, S2yx, S2yy, n2, K0, M0K0, M0K0M0, S0, nu0, const0, wP, wV, wD)
            S1xx += S2xx
            S1yx += S2yx
            S1yy += S2yy
            l12 = logml_stats(S1xx, S1yx, S1yy, n1 + n2, K0, M0K0, M0K0M0, S0, nu0, const0, wP, wV, wD)
            delta = (ibp_feature_term(float(n_ord), n_all, c) - ibp_feature_term(m1, n_all, c)
                     - ibp_feature_term(m2, n_all, c) - log_gc)
            for r in range(n_ord):
                i = order[r]
                own_new[r] = own_old[r] + (0 if F[i, k1] else 1) - (1 if F[i, k2] else 0)
                lo = starts[i]
                hi = starts[i + 1]
                delta += seq_log_pz(z_new[lo:hi], own_new[r], alpha, kappa)
                delta -= seq_log_pz(z[lo:hi], own_old[r], alpha, kappa)
            bound = l12 - l1 - l2 + delta
            if data_anchors:
                bound += anchor_log_q(t2, t1, z_new, w, uw, uniform_mix) - anchor_log_q(t2, t1, z, w, uw, uniform_mix)
            log_u = math.log(np.random.random())
            m_prop += 1
            if log_u >= bound:
                continue
        # steps of the feature(s), grouped by sequence in visiting order, anchors excluded
        n_steps = 0
        ptr[0] = 0
        for r in range(n_ord):
            i = order[r]
            for t in range(starts[i], starts[i + 1]):
                if in_set[t] and t != t1 and t != t2:
                    steps[n_steps] = t
                    n_steps += 1
            ptr[r + 1] = n_steps
        for t in range(T):
            alloc[t] = -1
        if not split:
            for t in range(T):
                if in_set[t]:
                    alloc[t] = 1 if z[t] == k2 else 0
            for r in range(n_ord):
                i = order[r]
                fa = F[i, k1]
                fb = F[i, k2]
                forced_opt[r] = 2 if (fa and fb) else (0 if fa else 1)
        alloc[t1] = 0
        alloc[t2] = 1
        u = np.empty(n_ord + n_steps)
        for q in range(n_ord + n_steps):
            u[q] = np.random.random()
        plan = AllocationPlan(steps[:n_steps], ptr[: n_ord + 1], opt_mask[:n_ord], in_set, alloc, not split,
                              forced_opt[:n_ord], t1, t2, u)
        logq, options, lml_a, lml_b, lml_ab = sequential_allocation(data, prior, hyper, plan)
        if split:
            s_prop += 1
            knew = K
            ma = 0.0
            mb = 0.0
            for r in range(n_ord):
                o = options[r]
                if o == 0 or o == 2:
                    ma += 1.0
                if o == 1 or o == 2:
                    mb += 1.0
            delta = (ibp_feature_term(ma, n_all, c) + ibp_feature_term(mb, n_all, c) + log_gc
                     - ibp_feature_term(m1, n_all, c))
            for t in range(T):
                if in_set[t] and alloc[t] == 1:
                    z_new[t] = knew
            for r in range(n_ord):
                i = order[r]
                o = options[r]
                own_new[r] = own_old[r] - (0 if (o == 0 or o == 2) else 1) + (1 if (o == 1 or o == 2) else 0)
                lo = starts[i]
                hi = starts[i + 1]
                delta += seq_log_pz(z_new[lo:hi], own_new[r], alpha, kappa)
                delta -= seq_log_pz(z[lo:hi], own_old[r], alpha, kappa)
            log_r = lml_a + lml_b - lml_ab - logq + delta
            if data_anchors:
                log_r += anchor_log_q(t2, t1, z_new, w, uw, uniform_mix) - anchor_log_q(t2, t1, z, w, uw, uniform_mix)
            if math.log(np.random.random()) < log_r:
                s_acc += 1
                for r in range(n_ord):
                    i = order[r]
                    o = options[r]
                    F[i, k1] = o == 0 or o == 2
                    F[i, knew] = o == 1 or o == 2
                for t in range(T):
                    z[t] = z_new[t]
                # theta/eta of the new feature are redrawn by the eta and theta moves that follow
                A[knew] = A[k1]
                Sigma[knew] = Sigma[k1]
                L_inv[knew] = L_inv[k1]
                logdet[knew] = logdet[k1]
                frozen[knew] = False
                lib_counts[knew] = 0.0
                lib_index[knew] = -1
                for t in range(T):
                    ll[t, knew] = ll[t, k1]
                for j in range(N):
                    draw_eta_feature(eta, j, knew, alpha, kappa)
                K += 1
        else:
            if log_u < bound + logq:
                m_acc += 1
                for r in range(n_ord):
                    i = order[r]
                    F[i, k1] = True
                    F[i, k2] = False
                for t in range(T):
                    z[t] = z_new[t]
    return K, s_acc, s_prop, m_acc, m_prop
