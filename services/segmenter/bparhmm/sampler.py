"""One chain of the BP-AR-HMM MCMC sampler (Fox et al. 2009; Hughes, Fox, Sudderth 2012).

A sweep runs, in Hughes' order: shared-feature MH (z summed out), unique-feature
reversible-jump birth/death with data-driven proposals, blocked z sampling, split-merge with
sequential allocation (collapsed over eta and theta), eta, theta, alpha/kappa, gamma, c, and
finally compacts the feature ids. Frozen features (a skill library) keep their theta and are
never split, merged or removed.

Array conventions: N sequences, T = total AR steps (each sequence loses its first r steps),
D output dims, P = D * r regressors, K features. ``z`` (T,) holds global feature ids.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field

import numpy as np
from scipy.special import gammaln

from services.segmenter.bparhmm import kernels, mniw
from services.segmenter.bparhmm.config import SamplerConfig
from services.segmenter.errors import ConfigError, InputDataError

logger = logging.getLogger(__name__)


# ----------------------------------------------------------------------------- data
@dataclass(frozen=True)
class ARData:
    """All sequences as AR pairs: Y (T, D) targets, X (T, P) lagged regressors.

    ``starts`` (N + 1,) offsets of each sequence's AR steps; ``raw_lengths`` (N,) the input
    lengths; ``is_first`` (T,) marks each sequence's first AR step; ``order`` = r.
    """

    Y: np.ndarray
    X: np.ndarray
    starts: np.ndarray
    raw_lengths: np.ndarray
    is_first: np.ndarray
    order: int
    diff_cov: np.ndarray

    @property
    def n_seq(self) -> int:
        return int(self.starts.shape[0] - 1)

    def seq(self, i: int) -> slice:
        return slice(int(self.starts[i]), int(self.starts[i + 1]))


def build_ar_data(sequences: list[np.ndarray], order: int) -> ARData:
    """AR pairs of order r: x_t = [y_{t-1}, ..., y_{t-r}] for t = r .. T_i - 1."""
    Ys, Xs, starts, firsts, diffs = [], [], [0], [], []
    for i, y in enumerate(sequences):
        T = y.shape[0]
        if T <= order:
            raise InputDataError(
                f"sequence {i} has {T} steps, not more than the AR order {order}")
        Ys.append(y[order:])
        Xs.append(np.hstack([y[order - lag: T - lag] for lag in range(1, order + 1)]))
        starts.append(starts[-1] + T - order)
        first = np.zeros(T - order, bool)
        first[0] = True
        firsts.append(first)
        diffs.append(np.diff(y, axis=0))
    dd = np.vstack(diffs)
    diff_cov = np.atleast_2d(np.cov(dd, rowvar=False)) if dd.shape[0] > 1 else np.eye(sequences[0].shape[1])
    return ARData(
        Y=np.ascontiguousarray(np.vstack(Ys)), X=np.ascontiguousarray(np.vstack(Xs)),
        starts=np.asarray(starts, np.int64), raw_lengths=np.asarray([s.shape[0] for s in sequences]),
        is_first=np.concatenate(firsts), order=order, diff_cov=diff_cov,
    )


def build_prior(config: SamplerConfig, data: ARData) -> mniw.MNIW:
    """The MNIW emission prior of ALGORITHMS.md section 2 from the pooled diff covariance."""
    D = data.Y.shape[1]
    P = data.X.shape[1]
    C = 0.5 * (data.diff_cov + data.diff_cov.T)
    floor = 1e-6 * max(float(np.trace(C)) / D, 1e-12)
    C = C + floor * np.eye(D)
    nu0 = D + config.nu0_extra
    if config.sigma_prior == "hughes":
        S0 = config.s0_scale * C
    elif config.sigma_prior == "fox":
        S0 = (nu0 - D - 1) * 0.75 * C
    else:
        S0 = (nu0 - D - 1) * 5.0 * np.diag(np.diag(C))
    if not np.all(np.linalg.eigvalsh(S0) > 0):
        raise ConfigError("the IW scale S0 is not positive definite for these settings")
    return mniw.MNIW(M=np.zeros((D, P)), K=config.k0 * np.eye(P), S=S0, nu=float(nu0))


@dataclass(frozen=True)
class FrozenSkills:
    """Known skills held fixed: A (L, D, P), Sigma (L, D, D), usage (L,) = how many library
    sequences own each skill, n_sequences = number of library sequences, ids (L,)."""

    A: np.ndarray
    Sigma: np.ndarray
    usage: np.ndarray
    n_sequences: int
    ids: tuple[str, ...]


# ----------------------------------------------------------------------------- state
@dataclass
class ChainState:
    """The sampler's full state (see the module docstring for shapes)."""

    F: np.ndarray          # (N, K) bool feature ownership
    eta: np.ndarray        # (N, K, K) transition weights
    A: np.ndarray          # (K, D, P)
    Sigma: np.ndarray      # (K, D, D)
    frozen: np.ndarray     # (K,) bool
    lib_counts: np.ndarray  # (K,) library pseudo-owners
    lib_index: np.ndarray  # (K,) index into the library, -1 for new features
    z: np.ndarray          # (T,) int64
    alpha: float
    kappa: float
    gamma: float
    c: float

    @property
    def K(self) -> int:
        return int(self.F.shape[1])

    def copy(self) -> "ChainState":
        return ChainState(
            F=self.F.copy(), eta=self.eta.copy(), A=self.A.copy(), Sigma=self.Sigma.copy(),
            frozen=self.frozen.copy(), lib_counts=self.lib_counts.copy(),
            lib_index=self.lib_index.copy(), z=self.z.copy(), alpha=self.alpha,
            kappa=self.kappa, gamma=self.gamma, c=self.c)


@dataclass
class MoveStats:
    """Accepted / proposed counts per move, for diagnostics."""

    proposed: dict[str, int] = field(default_factory=dict)
    accepted: dict[str, int] = field(default_factory=dict)

    def add(self, name: str, accepted: bool | int, proposed: int = 1) -> None:
        self.proposed[name] = self.proposed.get(name, 0) + proposed
        self.accepted[name] = self.accepted.get(name, 0) + int(accepted)


def _log_gamma_pdf(x: float, shape: float, rate: float) -> float:
    return shape * math.log(rate) - math.lgamma(shape) + (shape - 1) * math.log(x) - rate * x


class Sampler:
    """One MCMC chain. Call `sweep()` repeatedly; read `state` and `joint_log_prob()`."""

    def __init__(self, data: ARData, config: SamplerConfig, rng: np.random.Generator,
                 *, prior: mniw.MNIW | None = None, library: FrozenSkills | None = None) -> None:
        self.data = data
        self.cfg = config
        self.rng = rng
        self.prior = prior if prior is not None else build_prior(config, data)
        self.n_lib = 0 if library is None else int(library.n_sequences)
        p = self.prior
        self._M0K0 = np.ascontiguousarray(p.M @ p.K)
        self._M0K0M0 = np.ascontiguousarray(p.M @ p.K @ p.M.T)
        D = p.dim
        self._const0 = (0.5 * D * mniw.logdet_pd(p.K) + 0.5 * p.nu * mniw.logdet_pd(p.S)
                        - float(kernels.lmvgamma(0.5 * p.nu, D)))
        self._K0inv = np.ascontiguousarray(np.linalg.inv(p.K))
        self._S0inv = np.ascontiguousarray(np.linalg.inv(p.S))
        self._logdetS0 = mniw.logdet_pd(p.S)
        self.moves = MoveStats()
        self.state = self._initial_state(library)
        self._refresh_theta_cache()

    # ------------------------------------------------------------------ helpers
    @property
    def n_all(self) -> int:
        return self.data.n_seq + self.n_lib

    def _logml(self, Sxx, Syx, Syy, n) -> float:
        P, D = self.prior.regressors, self.prior.dim
        return float(kernels.logml(Sxx, Syx, Syy, float(n), self.prior.K, self._M0K0, self._M0K0M0,
                                   self.prior.S, self.prior.nu, self._const0,
                                   np.empty((P, P)), np.empty((P, D)), np.empty((D, D))))

    def _refresh_theta_cache(self) -> None:
        s = self.state
        L = np.linalg.cholesky(s.Sigma)
        self._L_inv = np.ascontiguousarray(np.linalg.inv(L))
        self._logdet = 2.0 * np.log(np.diagonal(L, axis1=1, axis2=2)).sum(axis=1)
        self.ll = kernels.ar_loglik(self.data.Y, self.data.X, s.A, self._L_inv, self._logdet)

    def _column_ll(self, A: np.ndarray, Sigma: np.ndarray, rows: slice | None = None) -> np.ndarray:
        L = mniw.chol(Sigma)
        L_inv = np.linalg.inv(L)[None]
        logdet = np.array([2.0 * np.log(np.diag(L)).sum()])
        Y = self.data.Y if rows is None else self.data.Y[rows]
        X = self.data.X if rows is None else self.data.X[rows]
        return kernels.ar_loglik(Y, X, A[None], np.ascontiguousarray(L_inv), logdet)[:, 0]

    def _own(self, i: int) -> np.ndarray:
        return np.flatnonzero(self.state.F[i]).astype(np.int64)

    def _seq_loglik(self, i: int) -> float:
        sl = self.data.seq(i)
        return float(kernels.forward_logml(self.ll[sl], self.state.eta[i], self._own(i)))

    # ------------------------------------------------------------------ initial state
    def _initial_state(self, library: FrozenSkills | None) -> ChainState:
        cfg, rng, data = self.cfg, self.rng, self.data
        N, D, P = data.n_seq, self.prior.dim, self.prior.regressors
        L = 0 if library is None else len(library.ids)
        K = L + cfg.init_features
        z = np.empty(data.Y.shape[0], np.int64)
        for i in range(N):
            sl = data.seq(i)
            n = sl.stop - sl.start
            t = 0
            while t < n:
                length = int(rng.geometric(1.0 / cfg.init_block_steps))
                z[sl.start + t: sl.start + t + length] = L + int(rng.integers(cfg.init_features))
                t += length
        A = np.zeros((K, D, P))
        Sigma = np.zeros((K, D, D))
        if library is not None and L:
            A[:L] = library.A
            Sigma[:L] = library.Sigma
        Sxx, Syx, Syy, cnt = kernels.feature_stats(data.Y, data.X, z, K)
        for k in range(L, K):
            post = mniw.posterior(self.prior, mniw.SuffStats(Sxx[k], Syx[k], Syy[k], int(cnt[k])))
            A[k], Sigma[k] = mniw.sample(post, rng)
        frozen = np.zeros(K, bool)
        frozen[:L] = True
        lib_counts = np.zeros(K)
        lib_index = np.full(K, -1, np.int64)
        if library is not None and L:
            lib_counts[:L] = library.usage
            lib_index[:L] = np.arange(L)
        state = ChainState(
            F=np.ones((N, K), bool), eta=rng.gamma(cfg.alpha, size=(N, K, K)), A=A, Sigma=Sigma,
            frozen=frozen, lib_counts=lib_counts, lib_index=lib_index, z=z,
            alpha=cfg.alpha, kappa=cfg.kappa, gamma=cfg.gamma, c=cfg.c)
        self.state = state
        self._sample_eta()
        return state

    # ------------------------------------------------------------------ one sweep
    def sweep(self) -> None:
        """One full MCMC sweep (all enabled moves, then compaction)."""
        cfg = self.cfg
        seq_ll = None
        if cfg.move_shared:
            seq_ll = self._sample_shared_features()
        if cfg.move_unique:
            self._sample_unique_features(seq_ll)
        if cfg.move_z:
            self._sample_z()
        if cfg.move_split_merge:
            for _ in range(cfg.split_merge_tries):
                self._split_merge()
        if cfg.move_eta:
            self._sample_eta()
        if cfg.move_theta:
            self._sample_theta()
        if cfg.move_alpha_kappa:
            self._sample_alpha_kappa()
        if cfg.move_gamma:
            self._sample_gamma()
        if cfg.move_c:
            self._sample_c()
        self._compact()

    # ------------------------------------------------------------------ shared features
    def _sample_shared_features(self) -> np.ndarray:
        s, data, rng = self.state, self.data, self.rng
        N = data.n_seq
        denom = self.n_all + s.c - 1.0
        m = s.F.sum(axis=0).astype(float) + s.lib_counts
        out = np.empty(N)
        for i in range(N):
            sl = data.seq(i)
            own_mask = s.F[i].copy()
            m_other = m - own_mask
            cand = np.flatnonzero(m_other > 0)
            cand = rng.permutation(cand).astype(np.int64)
            log_u = np.log(rng.random(cand.shape[0]))
            ll_i = self.ll[sl]
            cur = float(kernels.forward_logml(ll_i, s.eta[i], np.flatnonzero(own_mask).astype(np.int64)))
            cur, acc = kernels.shared_feature_flips(ll_i, s.eta[i], own_mask, m_other, denom, cand, log_u, cur)
            self.moves.add("shared", acc, int(cand.shape[0]))
            m += own_mask.astype(float) - s.F[i]
            s.F[i] = own_mask
            out[i] = cur
        return out

    # ------------------------------------------------------------------ unique features
    def _window_posterior(self, i: int) -> mniw.MNIW:
        lo, hi = self.cfg.birth_window_steps
        sl = self.data.seq(i)
        n = sl.stop - sl.start
        length = int(min(n, self.rng.integers(lo, hi + 1)))
        start = sl.start + int(self.rng.integers(0, n - length + 1))
        w = slice(start, start + length)
        return mniw.posterior(self.prior, mniw.suff_stats(self.data.Y[w], self.data.X[w]))

    def _log_q_birth(self, post: mniw.MNIW, A: np.ndarray, Sigma: np.ndarray) -> tuple[float, float]:
        mix = self.cfg.birth_prior_mix
        lp0 = mniw.log_density(self.prior, A, Sigma)
        terms = []
        if mix > 0:
            terms.append(math.log(mix) + lp0)
        if mix < 1:
            terms.append(math.log(1.0 - mix) + mniw.log_density(post, A, Sigma))
        return float(np.logaddexp.reduce(terms)), lp0

    def _sample_unique_features(self, seq_ll: np.ndarray | None) -> None:
        s, data, rng, cfg = self.state, self.data, self.rng, self.cfg
        for i in range(data.n_seq):
            m = s.F.sum(axis=0)
            uniq = np.flatnonzero(s.F[i] & (m == 1) & ~s.frozen & (s.lib_counts == 0))
            n_u = uniq.shape[0]
            lam = s.gamma * s.c / (s.c + self.n_all - 1.0)
            cur = self._seq_loglik(i) if seq_ll is None else float(seq_ll[i])
            sl = data.seq(i)
            own = self._own(i)
            birth = rng.random() < 0.5
            post = self._window_posterior(i)
            if birth:
                if rng.random() < cfg.birth_prior_mix:
                    A, Sigma = mniw.sample(self.prior, rng)
                else:
                    A, Sigma = mniw.sample(post, rng)
                log_q, lp0 = self._log_q_birth(post, A, Sigma)
                col_i = self._column_ll(A, Sigma, sl)
                K = s.K
                # augmented eta for the new feature, drawn from its prior
                new_row = rng.gamma(s.alpha, size=K + 1)
                new_row[K] = rng.gamma(s.alpha + s.kappa)
                new_col = rng.gamma(s.alpha, size=K)
                eta_i = np.empty((K + 1, K + 1))
                eta_i[:K, :K] = s.eta[i]
                eta_i[K, :] = new_row
                eta_i[:K, K] = new_col
                ll_i = np.empty((sl.stop - sl.start, K + 1))
                ll_i[:, :K] = self.ll[sl]
                ll_i[:, K] = col_i
                new = float(kernels.forward_logml(ll_i, eta_i, np.append(own, K).astype(np.int64)))
                log_r = new - cur + math.log(lam) - math.log(n_u + 1) + lp0 - log_q
                ok = math.log(rng.random()) < log_r
                self.moves.add("birth", ok)
                if ok:
                    self._append_feature(A, Sigma, self._column_ll(A, Sigma), owner=i,
                                         eta_row=new_row, eta_col=new_col)
            else:
                if n_u == 0 or own.shape[0] <= 1:
                    continue
                k = int(uniq[rng.integers(n_u)])
                log_q, lp0 = self._log_q_birth(post, s.A[k], s.Sigma[k])
                new = float(kernels.forward_logml(self.ll[sl], s.eta[i], own[own != k]))
                log_r = new - cur - math.log(lam) + math.log(n_u) - lp0 + log_q
                ok = math.log(rng.random()) < log_r
                self.moves.add("death", ok)
                if ok:
                    s.F[i, k] = False

    def _append_feature(self, A, Sigma, col, *, owner: int, eta_row=None, eta_col=None) -> int:
        """Add a new (unfrozen) feature owned by `owner`; returns its id."""
        s = self.state
        N, K = s.F.shape
        F = np.zeros((N, K + 1), bool)
        F[:, :K] = s.F
        F[owner, K] = True
        eta = np.empty((N, K + 1, K + 1))
        eta[:, :K, :K] = s.eta
        eta[:, K, :] = self.rng.gamma(s.alpha, size=(N, K + 1))
        eta[:, :K, K] = self.rng.gamma(s.alpha, size=(N, K))
        eta[:, K, K] = self.rng.gamma(s.alpha + s.kappa, size=N)
        if eta_row is not None:
            eta[owner, K, :] = eta_row
            eta[owner, :K, K] = eta_col
        s.F = F
        s.eta = eta
        s.A = np.concatenate([s.A, A[None]])
        s.Sigma = np.concatenate([s.Sigma, Sigma[None]])
        s.frozen = np.append(s.frozen, False)
        s.lib_counts = np.append(s.lib_counts, 0.0)
        s.lib_index = np.append(s.lib_index, -1)
        self.ll = np.ascontiguousarray(np.column_stack([self.ll, col]))
        L = mniw.chol(Sigma)
        self._L_inv = np.concatenate([self._L_inv, np.linalg.inv(L)[None]])
        self._logdet = np.append(self._logdet, 2.0 * np.log(np.diag(L)).sum())
        return K

    # ------------------------------------------------------------------ z
    def _sample_z(self) -> None:
        s, data = self.state, self.data
        for i in range(data.n_seq):
            sl = data.seq(i)
            u = self.rng.random(sl.stop - sl.start)
            s.z[sl] = kernels.backward_sample(self.ll[sl], s.eta[i], self._own(i), u)

    # ------------------------------------------------------------------ split-merge
    def log_p_features(self, *, c: float | None = None) -> float:
        """log p(F) of the unordered feature set under the two-parameter IBP (library rows included)."""
        return self._log_pf_with(self.state.F, self.state.lib_counts, c=c)

    def _split_merge(self) -> None:
        s, data, rng = self.state, self.data, self.rng
        T = data.Y.shape[0]
        t1, t2 = (int(v) for v in rng.choice(T, size=2, replace=False))
        k1, k2 = int(s.z[t1]), int(s.z[t2])
        if s.frozen[k1] or s.frozen[k2]:
            return
        seq_of = np.searchsorted(data.starts, [t1, t2], side="right") - 1
        i1, i2 = int(seq_of[0]), int(seq_of[1])
        split = k1 == k2
        owners_mask = s.F[:, k1] | s.F[:, k2]
        others = [i for i in rng.permutation(np.flatnonzero(owners_mask)) if i not in (i1, i2)]
        order = [i1] + ([i2] if i2 != i1 else []) + others
        # option masks: 0 a only, 1 b only, 2 both
        opt_mask = np.ones((len(order), 3), bool)
        for row, i in enumerate(order):
            if i == i1:
                opt_mask[row, 1] = False
            if i == i2:
                opt_mask[row, 0] = False
        in_set = (s.z == k1) | (s.z == k2)
        owners = np.asarray(order, np.int64)
        z_new = s.z.copy()
        if not split:
            # the merged state is deterministic: score it first, and skip the reverse
            # allocation when even q_rev = 1 could not make the move acceptable (exact)
            F_new = s.F.copy()
            F_new[owners, k1] = True
            F_new[:, k2] = False
            z_new[in_set] = k1
            m1, m2 = s.z == k1, s.z == k2
            a1 = mniw.suff_stats(data.Y[m1], data.X[m1])
            a2 = mniw.suff_stats(data.Y[m2], data.X[m2])
            l1 = self._logml(a1.Sxx, a1.Syx, a1.Syy, a1.n)
            l2 = self._logml(a2.Sxx, a2.Syx, a2.Syy, a2.n)
            l12 = self._logml(a1.Sxx + a2.Sxx, a1.Syx + a2.Syx, a1.Syy + a2.Syy, a1.n + a2.n)
            bound = (l12 - l1 - l2 + self._delta_fz(F_new, s.lib_counts, z_new, order))
            log_u = math.log(rng.random())
            if log_u >= bound:
                self.moves.add("merge", False)
                return
        steps, ptr = [], [0]
        for i in order:
            sl = data.seq(i)
            idx = sl.start + np.flatnonzero(in_set[sl])
            idx = idx[(idx != t1) & (idx != t2)]
            steps.append(idx)
            ptr.append(ptr[-1] + idx.shape[0])
        steps_arr = np.concatenate(steps).astype(np.int64) if steps else np.empty(0, np.int64)
        alloc = np.full(T, -1, np.int8)
        alloc[t1], alloc[t2] = 0, 1
        forced_opt = np.zeros(len(order), np.int64)
        if not split:
            alloc[in_set] = np.where(s.z[in_set] == k2, 1, 0)
            for row, i in enumerate(order):
                fa, fb = s.F[i, k1], s.F[i, k2]
                forced_opt[row] = 2 if (fa and fb) else (0 if fa else 1)
        u = rng.random(len(order) + steps_arr.shape[0])
        logq, options, lml_a, lml_b, lml_ab = kernels.sequential_allocation(
            data.Y, data.X, steps_arr, np.asarray(ptr, np.int64), opt_mask, in_set, data.is_first,
            alloc, not split, forced_opt, t1, t2, s.alpha, s.kappa, u,
            self.prior.K, self._M0K0, self._M0K0M0, self.prior.S, self.prior.nu, self._const0,
            self._K0inv, self.prior.M, self._S0inv, self._logdetS0)
        if split:
            knew = s.K
            F_new = np.zeros((s.F.shape[0], s.K + 1), bool)
            F_new[:, : s.K] = s.F
            F_new[owners, k1] = (options == 0) | (options == 2)
            F_new[owners, knew] = (options == 1) | (options == 2)
            z_new[in_set & (alloc == 1)] = knew
            log_r = (lml_a + lml_b - lml_ab - logq
                     + self._delta_fz(F_new, np.append(s.lib_counts, 0.0), z_new, order))
            ok = math.log(rng.random()) < log_r
        else:
            ok = log_u < bound + logq
        self.moves.add("split" if split else "merge", ok)
        if not ok:
            return
        if split:
            # theta/eta of the new feature are redrawn by the eta and theta moves that follow
            self._append_feature(s.A[k1].copy(), s.Sigma[k1].copy(), self.ll[:, k1].copy(), owner=int(order[0]))
        s.F = F_new
        s.z = z_new

    def _delta_fz(self, F_new: np.ndarray, lib_new: np.ndarray, z_new: np.ndarray, order: list[int]) -> float:
        """log p(F', z') - log p(F, z) (z collapsed over eta) for the sequences in ``order``."""
        s, data = self.state, self.data
        delta = self._log_pf_with(F_new, lib_new) - self._log_pf_with(s.F, s.lib_counts)
        for i in order:
            sl = data.seq(i)
            delta += kernels.seq_log_pz(z_new[sl], int(F_new[i].sum()), s.alpha, s.kappa)
            delta -= kernels.seq_log_pz(s.z[sl], int(s.F[i].sum()), s.alpha, s.kappa)
        return delta

    def _log_pf_with(self, F: np.ndarray, lib_counts: np.ndarray, *, c: float | None = None) -> float:
        s = self.state
        c = s.c if c is None else c
        N = self.n_all
        m = F.sum(axis=0) + lib_counts
        m = m[m > 0]
        H = float(np.sum(c / (c + np.arange(N))))
        return float(m.shape[0] * math.log(s.gamma * c) - s.gamma * H
                     + np.sum(gammaln(m) + gammaln(N - m + c) - gammaln(N + c)))

    # ------------------------------------------------------------------ eta
    def _sample_eta(self) -> None:
        s, data, rng = self.state, self.data, self.rng
        K = s.K
        base = np.full((K, K), s.alpha) + s.kappa * np.eye(K)
        eta = rng.gamma(base[None].repeat(data.n_seq, 0))
        for i in range(data.n_seq):
            own = self._own(i)
            n_i = own.shape[0]
            zi = s.z[data.seq(i)]
            counts = np.zeros((K, K))
            np.add.at(counts, (zi[:-1], zi[1:]), 1.0)
            sub = counts[np.ix_(own, own)] + base[np.ix_(own, own)]
            g = rng.gamma(sub)
            pi = g / g.sum(axis=1, keepdims=True)
            scale = rng.gamma(n_i * s.alpha + s.kappa, size=n_i)
            eta[i][np.ix_(own, own)] = np.maximum(scale[:, None] * pi, 1e-300)
        s.eta = eta

    # ------------------------------------------------------------------ theta
    def _sample_theta(self) -> None:
        s, data = self.state, self.data
        Sxx, Syx, Syy, cnt = kernels.feature_stats(data.Y, data.X, s.z, s.K)
        for k in range(s.K):
            if s.frozen[k]:
                continue
            post = mniw.posterior(self.prior, mniw.SuffStats(Sxx[k], Syx[k], Syy[k], int(cnt[k])))
            s.A[k], s.Sigma[k] = mniw.sample(post, self.rng)
        self._refresh_theta_cache()

    # ------------------------------------------------------------------ hyperparameters
    def _eta_log_sums(self) -> tuple[float, int, float, int]:
        s = self.state
        sd = so = 0.0
        nd = no = 0
        for i in range(self.data.n_seq):
            own = self._own(i)
            E = np.log(s.eta[i][np.ix_(own, own)])
            d = np.trace(E)
            sd += d
            so += E.sum() - d
            nd += own.shape[0]
            no += own.shape[0] * (own.shape[0] - 1)
        return sd, nd, so, no

    def _sample_alpha_kappa(self) -> None:
        s, cfg, rng = self.state, self.cfg, self.rng
        sd, nd, so, no = self._eta_log_sums()

        def log_target(alpha: float, kappa: float) -> float:
            return ((alpha + kappa - 1) * sd - nd * math.lgamma(alpha + kappa)
                    + (alpha - 1) * so - no * math.lgamma(alpha)
                    + _log_gamma_pdf(alpha, *cfg.alpha_prior) + _log_gamma_pdf(kappa, *cfg.kappa_prior))

        shape = cfg.hyper_proposal_shape
        for which in ("alpha", "kappa"):
            cur = getattr(s, which)
            if cur <= 0:
                continue
            prop = float(rng.gamma(shape, cur / shape))
            if prop <= 0:
                continue
            a_new, k_new = (prop, s.kappa) if which == "alpha" else (s.alpha, prop)
            log_r = (log_target(a_new, k_new) - log_target(s.alpha, s.kappa)
                     + _log_gamma_pdf(cur, shape, shape / prop) - _log_gamma_pdf(prop, shape, shape / cur))
            ok = math.log(rng.random()) < log_r
            self.moves.add(which, ok)
            if ok:
                setattr(s, which, prop)

    def _sample_gamma(self) -> None:
        s, cfg = self.state, self.cfg
        a, b = cfg.gamma_prior
        m = s.F.sum(axis=0) + s.lib_counts
        k_plus = int(np.sum(m > 0))
        H = float(np.sum(s.c / (s.c + np.arange(self.n_all))))
        s.gamma = float(self.rng.gamma(a + k_plus, 1.0 / (b + H)))

    def _sample_c(self) -> None:
        s, cfg, rng = self.state, self.cfg, self.rng
        prop = s.c * math.exp(cfg.c_step * rng.standard_normal())
        log_r = (self.log_p_features(c=prop) + _log_gamma_pdf(prop, *cfg.c_prior) + math.log(prop)
                 - self.log_p_features() - _log_gamma_pdf(s.c, *cfg.c_prior) - math.log(s.c))
        ok = math.log(rng.random()) < log_r
        self.moves.add("c", ok)
        if ok:
            s.c = prop

    # ------------------------------------------------------------------ bookkeeping
    def _compact(self) -> None:
        """Drop features nobody owns (frozen ones stay) and renumber the ids densely."""
        s = self.state
        keep = s.F.any(axis=0) | s.frozen
        if keep.all():
            return
        idx = np.flatnonzero(keep)
        remap = np.full(s.K, -1, np.int64)
        remap[idx] = np.arange(idx.shape[0])
        s.z = remap[s.z]
        s.F = s.F[:, idx]
        s.eta = np.ascontiguousarray(s.eta[:, idx][:, :, idx])
        s.A, s.Sigma = s.A[idx], s.Sigma[idx]
        s.frozen, s.lib_counts, s.lib_index = s.frozen[idx], s.lib_counts[idx], s.lib_index[idx]
        self.ll = np.ascontiguousarray(self.ll[:, idx])
        self._L_inv, self._logdet = self._L_inv[idx], self._logdet[idx]

    def joint_log_prob(self) -> float:
        """Collapsed log p(F, z, y, alpha, kappa, gamma, c): eta and theta integrated out,
        frozen features scored with their fixed theta. Label-permutation invariant."""
        s, data, cfg = self.state, self.data, self.cfg
        total = self.log_p_features()
        for i in range(data.n_seq):
            total += kernels.seq_log_pz(s.z[data.seq(i)], int(s.F[i].sum()), s.alpha, s.kappa)
        Sxx, Syx, Syy, cnt = kernels.feature_stats(data.Y, data.X, s.z, s.K)
        for k in range(s.K):
            if s.frozen[k]:
                total += float(self.ll[s.z == k, k].sum())
            elif cnt[k] > 0:
                total += self._logml(Sxx[k], Syx[k], Syy[k], cnt[k])
        total += (_log_gamma_pdf(s.alpha, *cfg.alpha_prior) + _log_gamma_pdf(s.kappa, *cfg.kappa_prior)
                  + _log_gamma_pdf(s.gamma, *cfg.gamma_prior) + _log_gamma_pdf(s.c, *cfg.c_prior))
        return float(total) if math.isfinite(total) else -math.inf
