"""One chain of the BP-AR-HMM MCMC sampler (Fox et al. 2009; Hughes, Fox, Sudderth 2012).

A sweep runs, in Hughes' order: shared-feature MH (z summed out), unique-feature
reversible-jump birth/death with data-driven proposals, blocked z sampling, split-merge with
sequential allocation and data-driven anchors (collapsed over eta and theta), eta, theta,
alpha/kappa, gamma, c, and finally compacts the feature ids. Frozen features (a skill
library) keep their theta and are never split, merged or removed.

Every move is one compiled call working in place on capacity buffers: the live features are
slots 0..K-1 of arrays sized Kc >= K, grown by doubling when a sweep could need more, so a
sweep allocates nothing in Python. The moves take their inputs as the typed bundles of
``bundles.py`` (data, prior, state, hyperparameters, scratch, settings) and live by topic:

- ``feature_moves.py``: shared-feature flips, unique-feature birth/death (F, z summed out);
- ``gibbs_moves.py``: z, eta and theta from their conditionals;
- ``split_merge.py``: split-merge with sequential allocation; anchors in ``anchors.py``;
- ``joint.py``: the collapsed joint log p(F, z, y) the chain keeps its best sample by;
- ``hmm.py``: the HMM passes they share (AR likelihoods, forward filtering, backward sampling).

The per-step log-likelihood matrix ``ll`` (T, Kc) is updated incrementally: a birth computes
one new column, a split copies one, compaction moves columns, and the theta move recomputes
only the columns of the features it resampled. The alpha/kappa, gamma and c moves run here,
in Python.

Randomness: the chain's numpy Generator is the only seed. Before each sweep it draws the
seed of numba's internal generator, which the compiled moves use, so a chain is a pure
function of its seed whatever process runs it.

Array conventions: N sequences, T = total AR steps (each sequence loses its first r steps),
D output dims, P = D * r regressors, K features. ``z`` (T,) holds global feature ids.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field

import numpy as np

from services.segmenter.bparhmm import (
    anchors,
    entry,
    hmm,
    linalg_jit,
    mniw,
    split_merge,
)
from services.segmenter.bparhmm.bundles import (
    ARSteps,
    BirthSettings,
    ChainBuffers,
    EmissionPrior,
    SplitMergeSettings,
    SweepScratch,
)
from services.segmenter.bparhmm.config import SamplerConfig
from services.segmenter.errors import ConfigError, InputDataError

logger = logging.getLogger(__name__)


# ----------------------------------------------------------------------------- data
@dataclass(frozen=True)
class ARData:
    """All sequences as AR pairs: Y (T, D) targets, X (T, P) lagged regressors.

    ``starts`` (N + 1,) offsets of each sequence's AR steps; ``raw_lengths`` (N,) the input
    lengths; ``is_first`` (T,) marks each sequence's first AR step; ``order`` = r;
    ``intercept``: X ends with a constant-1 column (P = D * r + 1), else P = D * r.
    """

    Y: np.ndarray
    X: np.ndarray
    starts: np.ndarray
    raw_lengths: np.ndarray
    is_first: np.ndarray
    order: int
    diff_cov: np.ndarray
    intercept: bool = False

    @property
    def n_seq(self) -> int:
        return int(self.starts.shape[0] - 1)

    def seq(self, i: int) -> slice:
        return slice(int(self.starts[i]), int(self.starts[i + 1]))


def build_ar_data(sequences: list[np.ndarray], order: int, intercept: bool = False) -> ARData:
    """AR pairs of order r: x_t = [y_{t-1}, ..., y_{t-r}] (then 1 if ``intercept``) for
    t = r .. T_i - 1."""
    Ys, Xs, starts, firsts, diffs = [], [], [0], [], []
    for i, y in enumerate(sequences):
        T = y.shape[0]
        if T <= order:
            raise InputDataError(
                f"sequence {i} has {T} steps, not more than the AR order {order}")
        Ys.append(y[order:])
        lags = [y[order - lag: T - lag] for lag in range(1, order + 1)]
        if intercept:
            lags.append(np.ones((T - order, 1)))
        Xs.append(np.hstack(lags))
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
        is_first=np.concatenate(firsts), order=order, diff_cov=diff_cov, intercept=bool(intercept),
    )


def build_prior(config: SamplerConfig, data: ARData) -> mniw.MNIW:
    """The MNIW emission prior of docs/algorithms.md section 3 from the pooled diff covariance."""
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
    elif config.sigma_prior == "niekum_isotropic":
        S0 = (nu0 - D - 1) * config.mean_sigma_scale * float(np.mean(np.diag(C))) * np.eye(D)
    else:
        S0 = (nu0 - D - 1) * config.mean_sigma_scale * np.diag(np.diag(C))
    if not np.all(np.linalg.eigvalsh(S0) > 0):
        raise ConfigError("the IW scale S0 is not positive definite for these settings")
    k0_diag = np.full(P, config.k0)
    if data.intercept:
        k0_diag[-1] = config.k0_intercept
    return mniw.MNIW(M=np.zeros((D, P)), K=np.diag(k0_diag), S=S0, nu=float(nu0))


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


_SEED_SPAN = 2 ** 32


def build_emission_prior(prior: mniw.MNIW, *, n_steps: int) -> EmissionPrior:
    """The prior in the forms the compiled moves use; the predictive table covers n_steps + 2
    allocated steps."""
    D = prior.dim
    LK0 = np.ascontiguousarray(mniw.chol(prior.K))
    LS0 = np.ascontiguousarray(mniw.chol(prior.S))
    ldK0 = float(2.0 * np.log(np.diag(LK0)).sum())
    ldS0 = float(2.0 * np.log(np.diag(LS0)).sum())
    nu0 = float(prior.nu)
    return EmissionPrior(
        M0=np.ascontiguousarray(prior.M, dtype=np.float64),
        K0=np.ascontiguousarray(prior.K, dtype=np.float64),
        M0K0=np.ascontiguousarray(prior.M @ prior.K),
        M0K0M0=np.ascontiguousarray(prior.M @ prior.K @ prior.M.T),
        S0=np.ascontiguousarray(prior.S, dtype=np.float64),
        nu0=nu0, chol_K0=LK0, logdet_K0=ldK0, chol_S0=LS0, logdet_S0=ldS0,
        K0_inv=np.ascontiguousarray(np.linalg.inv(prior.K)),
        S0_inv=np.ascontiguousarray(np.linalg.inv(prior.S)),
        logml_const=0.5 * D * ldK0 + 0.5 * prior.nu * ldS0 - mniw.multigammaln(0.5 * prior.nu, D),
        predictive_lgamma=split_merge.predictive_table(nu0, D, n_steps + 2))


class Sampler:
    """One MCMC chain. Call `sweep()` repeatedly; read `state` and `joint_log_prob()`."""

    def __init__(self, data: ARData, config: SamplerConfig, rng: np.random.Generator,
                 *, prior: mniw.MNIW | None = None, library: FrozenSkills | None = None) -> None:
        self.data = data
        self.cfg = config
        self.rng = rng
        self.prior = prior if prior is not None else build_prior(config, data)
        self.n_lib = 0 if library is None else int(library.n_sequences)
        self._D, self._P = self.prior.dim, self.prior.regressors
        self._emission_prior = build_emission_prior(self.prior, n_steps=int(data.Y.shape[0]))
        lengths = np.diff(data.starts)
        self._steps = ARSteps(Y=data.Y, X=data.X, starts=data.starts, is_first=data.is_first,
                              seq_of=np.repeat(np.arange(data.n_seq, dtype=np.int64), lengths))
        if config.anchor_mode == "data" and data.Y.shape[0] > 2:
            emb, bw2 = anchors.anchor_embedding(
                data.Y, data.X, data.starts, half=config.anchor_window_half, ridge=config.k0,
                components=config.anchor_components, bandwidth_frac=config.anchor_bandwidth)
        else:
            emb, bw2 = np.zeros((data.Y.shape[0], 1)), 0.0
        self._split_merge_settings = SplitMergeSettings(
            tries=int(config.split_merge_tries), data_anchors=bw2 > 0.0, anchor_embedding=emb,
            anchor_bandwidth2=float(bw2), anchor_uniform_mix=float(config.anchor_uniform_mix))
        lo, hi = config.birth_window_steps
        self._birth_settings = BirthSettings(window_min_steps=int(lo), window_max_steps=int(hi),
                                             prior_mix=float(config.birth_prior_mix))
        self._seq_loglik = np.full(data.n_seq, np.nan)
        self._stats_fresh = False
        # the fixed bundles as plain tuples too: what the compiled moves are called with (entry.py)
        self._steps_t, self._prior_t = tuple(self._steps), tuple(self._emission_prior)
        self._birth_t, self._split_merge_t = tuple(self._birth_settings), tuple(self._split_merge_settings)
        self.moves = MoveStats()
        self._init_state(library)

    # ------------------------------------------------------------------ buffers
    def _allocate(self, cap: int, z: np.ndarray) -> None:
        """New capacity buffers of ``cap`` feature slots (``buffers``, the statistics in the
        scratch); z (T,) int64 is kept as it is."""
        N, T = self.data.n_seq, self.data.Y.shape[0]
        D, P = self._D, self._P
        self._cap = cap
        #: the chain's state as capacity buffers (live slots 0..K-1), what the moves edit
        self.buffers = ChainBuffers(
            F=np.zeros((N, cap), bool), eta=np.ones((N, cap, cap)), A=np.zeros((cap, D, P)),
            Sigma=np.zeros((cap, D, D)), L_inv=np.zeros((cap, D, D)), logdet_sigma=np.zeros(cap),
            frozen=np.zeros(cap, bool), lib_counts=np.zeros(cap), lib_index=np.full(cap, -1, np.int64),
            ll=np.zeros((T, cap)), z=z)
        self._scratch = SweepScratch(
            seq_loglik=self._seq_loglik, Sxx=np.zeros((cap, P, P)), Syx=np.zeros((cap, D, P)),
            Syy=np.zeros((cap, D, D)), count=np.zeros(cap))
        self._buffers_t, self._scratch_t = tuple(self.buffers), tuple(self._scratch)  # see entry.py

    def _ensure_capacity(self, need: int) -> None:
        """Grow every per-feature buffer (doubling) so that at least ``need`` slots exist."""
        if need <= self._cap:
            return
        cap = max(need, 2 * self._cap)
        K = self.K
        old = self.buffers
        self._allocate(cap, old.z)
        new = self.buffers
        new.F[:, :K] = old.F[:, :K]
        new.eta[:, :K, :K] = old.eta[:, :K, :K]
        for name in ("A", "Sigma", "L_inv", "logdet_sigma", "frozen", "lib_counts", "lib_index"):
            getattr(new, name)[:K] = getattr(old, name)[:K]
        new.ll[:, :K] = old.ll[:, :K]

    @property
    def z(self) -> np.ndarray:
        """(T,) int64 feature id of every AR step (the buffer itself)."""
        return self.buffers.z

    @property
    def state(self) -> ChainState:
        """The live state as views into the buffers (use ``.copy()`` to keep it)."""
        K, b = self.K, self.buffers
        return ChainState(
            F=b.F[:, :K], eta=b.eta[:, :K, :K], A=b.A[:K], Sigma=b.Sigma[:K],
            frozen=b.frozen[:K], lib_counts=b.lib_counts[:K], lib_index=b.lib_index[:K],
            z=b.z, alpha=self.alpha, kappa=self.kappa, gamma=self.gamma, c=self.c)

    @property
    def n_all(self) -> int:
        return self.data.n_seq + self.n_lib

    @property
    def ll(self) -> np.ndarray:
        """(T, K) per-step AR log-likelihood of every live feature."""
        return self.buffers.ll[:, : self.K]

    def _hyper_t(self, *, c: float | None = None) -> tuple[float, float, float, float, float]:
        """The hyperparameters in :class:`bundles.Hyperparameters` order, as the plain tuple the
        compiled moves are called with (entry.py); ``c`` replaces the current c."""
        return (float(self.alpha), float(self.kappa), float(self.gamma), float(self.c if c is None else c), float(self.n_all))

    def _seed_numba(self) -> None:
        linalg_jit.seed(int(self.rng.integers(_SEED_SPAN)))

    # ------------------------------------------------------------------ initial state
    def _init_state(self, library: FrozenSkills | None) -> None:
        cfg, rng, data = self.cfg, self.rng, self.data
        N = data.n_seq
        L = 0 if library is None else len(library.ids)
        K = L + cfg.init_features
        self._allocate(max(16, 2 * (K + N + cfg.split_merge_tries)), np.empty(data.Y.shape[0], np.int64))
        b = self.buffers
        z = b.z
        for i in range(N):
            sl = data.seq(i)
            n = sl.stop - sl.start
            t = 0
            while t < n:
                length = int(rng.geometric(1.0 / cfg.init_block_steps))
                z[sl.start + t: sl.start + t + length] = L + int(rng.integers(cfg.init_features))
                t += length
        self.K = K
        self.alpha, self.kappa, self.gamma, self.c = cfg.alpha, cfg.kappa, cfg.gamma, cfg.c
        b.F[:, :K] = True
        if L:
            b.A[:L] = library.A
            b.Sigma[:L] = library.Sigma
            for k in range(L):
                Lk = mniw.chol(library.Sigma[k])
                b.L_inv[k] = np.linalg.inv(Lk)
                b.logdet_sigma[k] = 2.0 * np.log(np.diag(Lk)).sum()
            b.frozen[:L] = True
            b.lib_counts[:L] = library.usage
            b.lib_index[:L] = np.arange(L)
            hmm.refresh_loglik(data.Y, data.X, b.A, b.L_inv, b.logdet_sigma, b.ll,
                               k_lo=0, k_hi=L, t_lo=0, t_hi=data.Y.shape[0])
        self._seed_numba()
        self._theta()
        self._sample_eta()

    def start_from_labels(self, z: np.ndarray) -> None:
        """Replace the state by a given labelling of the AR steps (for posterior checks).

        z (T,) non-negative integer labels of ``data.Y``'s rows (the first ``order`` samples of
        each sequence have no AR step and no label here). Labels are renumbered densely;
        every sequence owns exactly the features it uses; theta and eta are drawn from their
        conditionals; hyperparameters keep their current values. Only without a library.
        """
        z = np.asarray(z)
        T = self.data.Y.shape[0]
        if z.shape != (T,) or z.dtype.kind not in "iu" or (T and z.min() < 0):
            raise ConfigError(f"labels must be {T} non-negative integers, one per AR step")
        if self.buffers.frozen[: self.K].any():
            raise ConfigError("start_from_labels does not combine with frozen library skills")
        _, dense = np.unique(z, return_inverse=True)
        K = int(dense.max()) + 1 if T else 0
        self._ensure_sweep_capacity(K)
        b = self.buffers
        b.z[:] = dense
        self.K = K
        b.F[:] = False
        for i in range(self.data.n_seq):
            b.F[i, np.unique(b.z[self.data.seq(i)])] = True
        b.frozen[:] = False
        b.lib_counts[:] = 0.0
        b.lib_index[:] = -1
        self._seq_loglik[:] = np.nan
        self._seed_numba()
        self._theta()
        self._sample_eta()

    # ------------------------------------------------------------------ one sweep
    def sweep(self) -> None:
        """One full MCMC sweep (all enabled moves, then compaction)."""
        cfg = self.cfg
        self._begin_sweep()
        if cfg.move_shared:
            self._sample_shared()
        if cfg.move_unique:
            self._unique()
        if cfg.move_z:
            self._sample_z()
        if cfg.move_split_merge and cfg.split_merge_tries > 0:
            self._split_merge()
        if cfg.move_eta:
            self._sample_eta()
        if cfg.move_theta:
            self._theta()
        self._sample_hyper()
        self._compact()

    def _begin_sweep(self) -> None:
        """Seed numba's generator from the chain's, make room for new features, reset caches."""
        self._seed_numba()
        self._stats_fresh = False
        self._ensure_sweep_capacity(self.K)
        self._seq_loglik[:] = np.nan

    def _ensure_sweep_capacity(self, K: int) -> None:
        """Room for one sweep from K features: a birth per sequence and a split per try."""
        self._ensure_capacity(K + self.data.n_seq + self.cfg.split_merge_tries + 1)

    def _sample_shared(self) -> None:
        acc, prop = entry.shared_moves(self._steps_t, self._buffers_t, self.K, self._hyper_t(), self._scratch_t)
        self.moves.add("shared", acc, prop)

    def _sample_z(self) -> None:
        entry.z_moves(self._steps_t, self._buffers_t, self.K)

    def _sample_eta(self) -> None:
        entry.eta_moves(self._steps_t, self._buffers_t, self.K, self._hyper_t())

    def _sample_hyper(self) -> None:
        cfg = self.cfg
        if cfg.move_alpha_kappa:
            self._sample_alpha_kappa()
        if cfg.move_gamma:
            self._sample_gamma()
        if cfg.move_c:
            self._sample_c()

    def _unique(self) -> None:
        K, ba, bp, da, dp = entry.unique_moves(
            self._steps_t, self._prior_t, self._buffers_t, self.K, self._hyper_t(), self._scratch_t, self._birth_t)
        self.K = int(K)
        self.moves.add("birth", ba, bp)
        self.moves.add("death", da, dp)

    def _split_merge(self) -> None:
        K, sa, sp, ma, mp = entry.split_merge_moves(
            self._steps_t, self._prior_t, self._buffers_t, self.K, self._hyper_t(), self._split_merge_t)
        self.K = int(K)
        self.moves.add("split", sa, sp)
        self.moves.add("merge", ma, mp)

    def _theta(self) -> None:
        entry.theta_moves(self._steps_t, self._prior_t, self._buffers_t, self.K, self._scratch_t)
        self._stats_fresh = True  # the statistics buffers now describe the current z

    # ------------------------------------------------------------------ hyperparameters
    def log_p_features(self, *, c: float | None = None) -> float:
        """log p(F) of the unordered feature set under the two-parameter IBP (library rows included)."""
        return float(entry.log_p_features(self._buffers_t, self.K, self._hyper_t(c=c)))

    def _sample_alpha_kappa(self) -> None:
        cfg, rng = self.cfg, self.rng
        sd, nd, so, no = entry.eta_log_sums(self._buffers_t, self.K)

        def log_target(alpha: float, kappa: float) -> float:
            return ((alpha + kappa - 1) * sd - nd * math.lgamma(alpha + kappa)
                    + (alpha - 1) * so - no * math.lgamma(alpha)
                    + _log_gamma_pdf(alpha, *cfg.alpha_prior)
                    + (_log_gamma_pdf(kappa, *cfg.kappa_prior) if kappa > 0 else 0.0))  # kappa = 0: fixed

        shape = cfg.hyper_proposal_shape
        for which in ("alpha", "kappa"):
            cur = getattr(self, which)
            if cur <= 0:
                continue
            prop = float(rng.gamma(shape, cur / shape))
            if prop <= 0:
                continue
            a_new, k_new = (prop, self.kappa) if which == "alpha" else (self.alpha, prop)
            log_r = (log_target(a_new, k_new) - log_target(self.alpha, self.kappa)
                     + _log_gamma_pdf(cur, shape, shape / prop) - _log_gamma_pdf(prop, shape, shape / cur))
            ok = math.log(rng.random()) < log_r
            self.moves.add(which, ok)
            if ok:
                setattr(self, which, prop)

    def _k_plus(self) -> int:
        m = self.buffers.F[:, : self.K].sum(axis=0) + self.buffers.lib_counts[: self.K]
        return int(np.sum(m > 0))

    def _sample_gamma(self) -> None:
        a, b = self.cfg.gamma_prior
        H = float(np.sum(self.c / (self.c + np.arange(self.n_all))))
        self.gamma = float(self.rng.gamma(a + self._k_plus(), 1.0 / (b + H)))

    def _sample_c(self) -> None:
        cfg, rng = self.cfg, self.rng
        prop = self.c * math.exp(cfg.c_step * rng.standard_normal())
        log_r = (self.log_p_features(c=prop) + _log_gamma_pdf(prop, *cfg.c_prior) + math.log(prop)
                 - self.log_p_features() - _log_gamma_pdf(self.c, *cfg.c_prior) - math.log(self.c))
        ok = math.log(rng.random()) < log_r
        self.moves.add("c", ok)
        if ok:
            self.c = prop

    # ------------------------------------------------------------------ bookkeeping
    def _compact(self) -> None:
        """Drop features nobody owns (frozen ones stay) and renumber the ids densely."""
        K, b, s = self.K, self.buffers, self._scratch
        keep = b.F[:, :K].any(axis=0) | b.frozen[:K]
        if keep.all():
            return
        idx = np.flatnonzero(keep)
        n = idx.shape[0]
        remap = np.full(K, -1, np.int64)
        remap[idx] = np.arange(n)
        b.z[:] = remap[b.z]
        b.F[:, :n] = b.F[:, idx]
        b.F[:, n:K] = False
        b.eta[:, :n, :n] = b.eta[:, idx][:, :, idx]
        for buf in (b.A, b.Sigma, b.L_inv, b.logdet_sigma, b.frozen, b.lib_counts, b.lib_index,
                    s.Sxx, s.Syx, s.Syy, s.count):
            buf[:n] = buf[idx]
        b.ll[:, :n] = b.ll[:, idx]
        self.K = n

    def joint_log_prob(self) -> float:
        """Collapsed log p(F, z, y, alpha, kappa, gamma, c): eta and theta integrated out,
        frozen features scored with their fixed theta; hyperparameters held fixed contribute
        no prior term. Label-permutation invariant."""
        cfg = self.cfg
        total = float(entry.collapsed_log_prob(
            self._steps_t, self._prior_t, self._buffers_t, self.K, self._hyper_t(), self._scratch_t,
            self._stats_fresh))
        # a hyperparameter held fixed (its move off, or 0, where its MH never moves) is a
        # constant, not a random variable: no prior term (kappa = 0 has no Gamma density).
        # One sum, in this order, so that results stay bit-identical with earlier recordings.
        terms = [_log_gamma_pdf(value, *prior) if random and value > 0 else 0.0
                 for value, prior, random in ((self.alpha, cfg.alpha_prior, cfg.move_alpha_kappa),
                                              (self.kappa, cfg.kappa_prior, cfg.move_alpha_kappa),
                                              (self.gamma, cfg.gamma_prior, cfg.move_gamma),
                                              (self.c, cfg.c_prior, cfg.move_c))]
        total += terms[0] + terms[1] + terms[2] + terms[3]
        return total if math.isfinite(total) else -math.inf


def warmup() -> None:
    """Run every compiled move once on a tiny problem so that numba has compiled (or loaded
    from its on-disk cache) all kernels before real chains start; worker processes call this
    from their initializer so no chain pays for it."""
    rng = np.random.default_rng(0)
    seqs = []
    for _ in range(2):
        y = np.cumsum(rng.standard_normal((40, 2)), axis=0) * 0.1
        seqs.append(y)
    data = build_ar_data(seqs, 1)
    cfg = SamplerConfig(iterations=2, chains=1, init_features=2, split_merge_tries=4,
                        birth_window_steps=(5, 10))
    sampler = Sampler(data, cfg, rng)
    for _ in range(2):
        sampler.sweep()
        sampler.joint_log_prob()
    lib = FrozenSkills(A=sampler.state.A[:1].copy(), Sigma=sampler.state.Sigma[:1].copy(),
                       usage=np.ones(1), n_sequences=1, ids=("warmup",))
    frozen = Sampler(data, cfg, rng, library=lib)
    frozen.sweep()
    frozen.joint_log_prob()
