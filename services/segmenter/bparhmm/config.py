"""Typed settings of the BP-AR-HMM sampler (docs/algorithms.md section 3).

Every prior setting and every move of the sampler can be changed here; the defaults are
the reference settings of Hughes, Fox and Sudderth (2012) unless a field says otherwise.
"""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator


class SamplerConfig(BaseModel):
    """All knobs of one BP-AR-HMM MCMC run (model priors, initialisation, moves)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    # ---- emission model ---------------------------------------------------------------
    order: int = Field(1, ge=1, le=10, description=(
        "AR order r (steps). The paper and the references use 1; the first r steps of every "
        "sequence are conditioned on and copy the label of step r."))
    sigma_prior: Literal["hughes", "fox", "niekum", "niekum_isotropic"] = Field("hughes", description=(
        "How S0 of the inverse-Wishart is set from the pooled first-difference covariance C "
        "of the data: hughes S0 = s0_scale*C (s0_scale default 0.5); fox S0 = (nu0-D-1)*0.75*C; "
        "niekum S0 = (nu0-D-1)*mean_sigma_scale*diag(C) (the robotics adaptation's meanSigma); "
        "niekum_isotropic S0 = (nu0-D-1)*mean_sigma_scale*mean(diag(C))*I: the same prior noise in "
        "every channel, so a channel the data's scaling keeps small stays below it instead of "
        "getting a prior of its own size (the same as niekum on data with unit diff variance)."))
    s0_scale: float = Field(0.5, gt=0, description="Scale of C in the 'hughes' S0 (unitless).")
    mean_sigma_scale: float = Field(5.0, gt=0, description=(
        "Scale of diag(C) in the 'niekum' S0: the prior mean of every Sigma is this times the "
        "per-dim first-difference variance (the robotics adaptation used 5)."))
    nu0_extra: float = Field(2.0, gt=0, description=(
        "nu0 = D + nu0_extra (degrees of freedom of the IW prior). Reference 2; the robotics "
        "adaptation suggests 6 when over-segmenting."))
    k0: float = Field(0.5, gt=0, description=(
        "Column precision of the matrix-normal prior on A: K0 = k0 * I (Hughes 0.5, Fox 0.1). "
        "Units: 1/(data units)^2; larger pulls A towards M0 = 0."))
    intercept: bool = Field(False, description=(
        "Affine AR: y_t = A x_t + b + e with the regressor x_t extended by a constant 1, so each "
        "behaviour has its own fixed point (a goal-directed motion's attractor) instead of all "
        "sharing the data mean. Off in the references (Fox, Hughes)."))
    k0_intercept: float = Field(0.05, gt=0, description=(
        "Prior precision of the intercept column of A when `intercept` is on: b | Sigma ~ "
        "N(0, Sigma / k0_intercept). Units: 1 (the regressor is the constant 1)."))
    # ---- transition model -------------------------------------------------------------
    alpha: float = Field(1.0, gt=0, description="Initial transition concentration alpha.")
    kappa: float = Field(25.0, ge=0, description="Initial sticky self-transition bonus kappa.")
    gamma: float = Field(5.0, gt=0, description="Initial IBP mass gamma (Hughes 5, Fox 0.1).")
    c: float = Field(1.0, gt=0, description="Initial IBP concentration c.")
    # Hyperpriors: the reference sampler's (NPBayesHMM defaultModelParams_BPHMM) vague
    # Gamma(0.01, 0.01) on alpha, kappa, gamma and c. On mocap6 (seed 0, 4 chains x 300
    # sweeps) they gave Hamming 0.312 against 0.339 with the informative Gamma(1, 1) /
    # Gamma(25, 1) priors used before.
    alpha_prior: tuple[float, float] = Field((0.01, 0.01), description="Gamma(shape, rate) prior on alpha.")
    kappa_prior: tuple[float, float] = Field((0.01, 0.01), description=(
        "Gamma(shape, rate) prior on kappa (vague, as the reference; kappa starts at `kappa`)."))
    gamma_prior: tuple[float, float] = Field((0.01, 0.01), description="Gamma(shape, rate) prior on gamma.")
    c_prior: tuple[float, float] = Field((0.01, 0.01), description="Gamma(shape, rate) prior on c.")
    # ---- initialisation ---------------------------------------------------------------
    init_features: int = Field(4, ge=1, description=(
        "Features shared by all sequences at the start; z starts as random contiguous blocks."))
    init_block_steps: int = Field(25, ge=1, description="Mean block length (steps) of the initial z.")
    # ---- moves ------------------------------------------------------------------------
    move_shared: bool = Field(True, description="MH flips of shared features (z summed out).")
    move_unique: bool = Field(True, description="Reversible-jump birth/death of unique features.")
    move_z: bool = Field(True, description="Blocked resampling of every state sequence.")
    move_split_merge: bool = Field(True, description="Split-merge with sequential allocation.")
    split_merge_tries: int = Field(4, ge=0, description="Split-merge proposals per sweep.")
    anchor_mode: Literal["data", "uniform"] = Field("data", description=(
        "How the second split-merge anchor is chosen. 'data' (Hughes et al. 2012): a merge partner "
        "in another feature with probability proportional to the similarity of its data window to "
        "the first anchor's, or a split partner in the same feature proportionally to the "
        "dissimilarity (1/2 each), its proposal probability in the MH ratio; 'uniform'."))
    anchor_window_half: int = Field(7, ge=1, description=(
        "Half width (steps) of the window whose ridge AR fit embeds a step for anchor similarity."))
    anchor_components: int = Field(16, ge=1, description=(
        "Principal components of the window embedding kept for the similarity kernel."))
    anchor_bandwidth: float = Field(0.1, gt=0, description=(
        "Similarity kernel exp(-d^2 / h^2) with h^2 = this fraction of the median squared distance."))
    anchor_uniform_mix: float = Field(0.1, ge=0, le=1, description=(
        "Probability of drawing the second anchor uniformly instead (keeps every pair reachable)."))
    move_eta: bool = Field(True, description="Gibbs update of the transition weights.")
    move_theta: bool = Field(True, description="Gibbs update of the AR parameters (MNIW posterior).")
    move_alpha_kappa: bool = Field(True, description="MH updates of alpha and kappa.")
    move_gamma: bool = Field(True, description="Gibbs update of gamma.")
    move_c: bool = Field(True, description="MH random-walk update of c.")
    birth_window_steps: tuple[int, int] = Field((15, 100), description=(
        "Range (steps, inclusive) of the random data window of a data-driven birth proposal."))
    birth_prior_mix: float = Field(0.5, ge=0, le=1, description=(
        "Weight of the prior in the birth proposal mixture (the rest is the window posterior)."))
    hyper_proposal_shape: float = Field(50.0, gt=0, description=(
        "Shape of the Gamma MH proposals of alpha/kappa (mean = current value); larger = smaller steps."))
    c_step: float = Field(0.3, gt=0, description="Std of the log-scale random walk on c.")
    # ---- run --------------------------------------------------------------------------
    iterations: int = Field(1000, ge=1, description="Sweeps per chain.")
    chains: int = Field(10, ge=1, description="Independent chains; the best joint log prob wins.")
    workers: int | None = Field(None, ge=1, description=(
        "Worker processes (None: min(chains, CPU count)). Results do not depend on it."))
    executor: Literal["local", "dask"] = Field("local", description=(
        "Where the chains run: 'local', in `workers` processes of this machine; 'dask', one task "
        "per chain on the Dask distributed cluster at `dask_scheduler` (bparhmm/dask_chains.py, "
        "docs/cluster.md). Results do not depend on it."))
    dask_scheduler: str | None = Field(None, description=(
        "Address of the Dask scheduler when executor = 'dask', e.g. 'tcp://host-c:8786'."))
    dask_connect_timeout_s: float = Field(10.0, gt=0, description=(
        "executor = 'dask': seconds to reach the scheduler and find a worker before failing."))
    trace_every: int = Field(1, ge=1, description="Record the joint log prob every this many sweeps.")
    keep: Literal["best", "last"] = Field("best", description=(
        "Which sample of a chain represents it: the one with the highest joint log prob seen "
        "after burn_in sweeps, or the last one."))
    burn_in: int = Field(0, ge=0, description="Sweeps ignored when keep = 'best'.")
    checkpoints: tuple[int, ...] = Field((), description=(
        "Sweeps at which every chain records its kept sample (labels and joint log prob) for "
        "convergence studies; see ChainTrace.checkpoints."))


    @model_validator(mode="after")
    def _scheduler_given(self) -> SamplerConfig:
        if self.executor == "dask" and not self.dask_scheduler:
            raise ValueError("executor 'dask' needs dask_scheduler, the scheduler's address (e.g. tcp://host:8786)")
        return self


def ar_regressors(dim: int, order: int, intercept: bool) -> int:
    """Columns of a behaviour's A: D * r lagged values, plus the constant 1 with an intercept."""
    return dim * order + int(intercept)
