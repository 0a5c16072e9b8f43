"""`lfd bench segment`: segmentation accuracy against peers, and sampler speed (JSON on stdout).

Accuracy: normalised Hamming distance after Hungarian matching (unmatched estimated labels
count as errors) on mocap6 (real, 12-D, AR(1)), fox-synth (the stored Fox-protocol set) and a
freshly generated Hughes-style SynthAR set. Our BP-AR-HMM is not told the number of
behaviours (default SamplerConfig, the chain with the highest joint log prob is kept); the
peers are (dynamax's EM-fitted LinearAutoregressiveHMM, hmmlearn's GaussianHMM, ruptures
change points + k-means). Peers are optional imports: a missing one is reported, not fatal.
Every set also reports the Hamming distance of the kept sample against sweeps and chains
(``convergence``: iterations -> chains -> Hamming), from one run with checkpoints.

With ``--posterior-check``, one more chain starts from the true labels (see _posterior_check).

Speed: the paper's workload (10 chains x 1000 sweeps, 7 sequences x 300 steps x 8 dims, 2
workers) wall time; the kernel load/compile time reported separately (workers load the
compiled kernels in their initializer, before any chain starts); single-chain seconds per
sweep against sequence length and count; and the per-move breakdown of one sweep. Load
averages (`os.getloadavg`) are recorded next to every timing: the machine is shared.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

logger = logging.getLogger(__name__)

#: mocap6 and fox-synth (small public sets, with their READMEs) ship in the repository
DATA = Path(os.environ.get("LFD_BENCH_DATA", Path(__file__).resolve().parent.parent / "tests" / "data"))
_CHECKPOINTS = (25, 50, 100, 200, 300, 500, 1000, 2000, 5000)


def register(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--quick", action="store_true", help="few chains and sweeps (minutes, not tens)")
    parser.add_argument("--chains", type=int, default=None, help="chains per accuracy run")
    parser.add_argument("--iters", type=int, default=None, help="sweeps per chain for accuracy runs")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--sets", default="mocap6,fox-synth,synthar", help="comma list of data sets")
    parser.add_argument("--no-peers", action="store_true", help="skip the peer methods")
    parser.add_argument("--no-speed", action="store_true", help="skip the speed section")
    parser.add_argument("--posterior-check", action="store_true",
                        help="also run one chain started from the true labels: is the labelled "
                        "segmentation near a mode the kept chain's log probability beats?")
    parser.add_argument("--compile-time", action="store_true",
                        help="also time a from-scratch numba compile in a fresh process (slow)")


def _load() -> list[float]:
    return [round(v, 2) for v in os.getloadavg()]


def _load_set(name: str, seed: int):
    from services.segmenter.bparhmm.synthetic import synth_ar
    from services.segmenter.matrix_io import load_label_rows, load_matrix

    if name == "synthar":
        seqs, labels = synth_ar(seed + 1000)
        return seqs, labels
    folder = DATA / name
    names = (folder / "SeqNames.txt").read_text().split()
    seqs = [load_matrix(folder / f"{n}.dat") for n in names]
    labels = load_label_rows(folder / "zTrue.dat")
    return seqs, labels


def _ours(seqs, labels, *, chains, iters, seed):
    from services.segmenter.bparhmm import SamplerConfig, fit
    from services.segmenter.metrics import hamming_distance

    marks = tuple(m for m in _CHECKPOINTS if m < iters) + (iters,)
    load0 = _load()
    t0 = time.perf_counter()
    res = fit(seqs, SamplerConfig(iterations=iters, chains=chains, checkpoints=marks), seed)
    wall = time.perf_counter() - t0
    grid: dict[str, dict[str, float]] = {}
    counts = sorted({c for c in (1, 2, 5, 10, chains) if c <= chains})
    for m_i, n in enumerate(marks):
        row = {}
        for c in counts:
            best = max(range(c), key=lambda j: (res.traces[j].checkpoints[m_i][1], -j))
            row[str(c)] = round(hamming_distance(labels, res.traces[best].checkpoints[m_i][2]), 4)
        grid[str(n)] = row
    return {
        "hamming": round(hamming_distance(labels, res.labels), 4), "n_labels": len(res.features),
        "chains": chains, "iters": iters, "wall_s": round(wall, 2), "load_before_after": [load0, _load()],
        "chosen_chain": res.chosen_chain,
        "chain_log_probs": [round(t.log_prob, 2) for t in res.traces],
        "chain_hammings": [round(hamming_distance(labels, t.checkpoints[-1][2]), 4) for t in res.traces],
        "convergence_iters_chains_hamming": grid,
        "acceptance_chosen_chain": res.traces[res.chosen_chain].acceptance,
    }


def _posterior_check(seqs, labels, *, iters: int, seed: int, kept_log_prob: float) -> dict:
    """One chain started from the true labelling (default config): the joint log prob of the
    labelling itself, the best one the chain reaches from there and that sample's Hamming
    distance. When the kept chain's log prob is higher, the model prefers a segmentation that
    differs from the labels by more than sampling noise: more or longer chains cannot close
    the gap, only a different model can."""
    from services.segmenter.bparhmm import SamplerConfig
    from services.segmenter.bparhmm.sampler import Sampler, build_ar_data
    from services.segmenter.metrics import hamming_distance

    cfg = SamplerConfig()
    data = build_ar_data(seqs, cfg.order, cfg.intercept)
    sampler = Sampler(data, cfg, np.random.default_rng(seed))
    sampler.start_from_labels(np.concatenate([np.asarray(l)[cfg.order:] for l in labels]).astype(np.int64))
    start_lp = sampler.joint_log_prob()
    best_lp, best_z = -np.inf, sampler.z.copy()
    for _ in range(iters):
        sampler.sweep()
        lp = sampler.joint_log_prob()
        if lp > best_lp:
            best_lp, best_z = lp, sampler.z.copy()
    est = [np.concatenate([best_z[a:b][:1].repeat(cfg.order), best_z[a:b]])
           for a, b in zip(data.starts[:-1], data.starts[1:])]
    return {"labels_log_prob": round(start_lp, 2), "iters": iters,
            "best_log_prob_from_labels": round(float(best_lp), 2),
            "hamming_of_that_sample": round(hamming_distance(labels, est), 4),
            "kept_chain_log_prob": round(kept_log_prob, 2),
            "kept_chain_more_probable": bool(kept_log_prob > best_lp)}


def _peer_hmmlearn(seqs, labels, K, seed):
    from hmmlearn.hmm import GaussianHMM

    from services.segmenter.metrics import hamming_distance

    X = np.vstack(seqs)
    lengths = [s.shape[0] for s in seqs]
    m = GaussianHMM(n_components=K, covariance_type="full", n_iter=100, random_state=seed, min_covar=1e-3)
    m.fit(X, lengths)
    pred = m.predict(X, lengths)
    return hamming_distance(np.concatenate(labels), pred)


def _peer_dynamax(seqs, labels, K, seed):
    import jax.numpy as jnp
    import jax.random as jr
    from dynamax.hidden_markov_model import LinearAutoregressiveHMM

    from services.segmenter.metrics import hamming_distance

    D = seqs[0].shape[1]
    hmm = LinearAutoregressiveHMM(K, D, num_lags=1)
    # one concatenated series: dynamax batches need equal lengths; boundaries are few
    y = jnp.asarray(np.vstack(seqs))
    inputs = hmm.compute_inputs(y)
    params, props = hmm.initialize(key=jr.PRNGKey(seed), method="kmeans", emissions=y)
    params, _ = hmm.fit_em(params, props, y, inputs=inputs, num_iters=100, verbose=False)
    preds = np.asarray(hmm.most_likely_states(params, y, inputs=inputs))
    return hamming_distance(np.concatenate(labels), preds)


def _peer_ruptures(seqs, labels, K, seed):
    import ruptures as rpt
    from sklearn.cluster import KMeans

    from services.segmenter.metrics import hamming_distance

    feats, spans = [], []
    for i, y in enumerate(seqs):
        z = (y - y.mean(0)) / np.maximum(y.std(0), 1e-9)
        bkps = rpt.Pelt(model="rbf", min_size=5).fit(z).predict(pen=10)
        start = 0
        for end in bkps:
            seg = y[start:end]
            d = np.diff(seg, axis=0) if seg.shape[0] > 1 else np.zeros((1, y.shape[1]))
            feats.append(np.concatenate([seg.mean(0), seg.std(0), d.std(0)]))
            spans.append((i, start, end))
            start = end
    F = np.asarray(feats)
    F = (F - F.mean(0)) / np.maximum(F.std(0), 1e-9)
    k = min(K, F.shape[0])
    lab = KMeans(n_clusters=k, n_init=10, random_state=seed).fit_predict(F)
    est = [np.zeros(s.shape[0], np.int64) for s in seqs]
    for (i, s0, e0), l in zip(spans, lab):
        est[i][s0:e0] = l
    return hamming_distance(labels, est)


PEERS = {"dynamax_arhmm_trueK": _peer_dynamax, "hmmlearn_gaussian_trueK": _peer_hmmlearn,
         "ruptures_pelt_kmeans_trueK": _peer_ruptures}

_WARM_SNIPPET = ("import time; t = time.perf_counter(); "
                 "from services.segmenter.bparhmm.sampler import warmup; t1 = time.perf_counter(); warmup(); "
                 "print(t1 - t, time.perf_counter() - t1)")


def _kernel_times(compile_from_scratch: bool) -> dict:
    """Import and kernel load (numba on-disk cache) time in a fresh process; optionally a
    from-scratch compile with an empty cache directory."""
    out: dict = {}
    env = dict(os.environ)
    runs = [("cached", env)]
    tmp = None
    if compile_from_scratch:
        tmp = tempfile.TemporaryDirectory(prefix="lfd-numba-")
        runs.append(("from_scratch", {**env, "NUMBA_CACHE_DIR": tmp.name}))
    for name, e in runs:
        load0 = _load()
        r = subprocess.run([sys.executable, "-c", _WARM_SNIPPET], env=e, capture_output=True, text=True,
                           check=False)
        if r.returncode != 0:
            out[name] = {"error": r.stderr.strip()[-400:]}
            continue
        imp, warm = (float(v) for v in r.stdout.split())
        out[name] = {"import_s": round(imp, 2), "kernels_s": round(warm, 2), "load": load0}
    if tmp is not None:
        tmp.cleanup()
    return out


def _sweep_breakdown(seqs, seed: int, sweeps: int) -> dict:
    """Milliseconds per sweep spent in each move of one chain (after 30 warm-up sweeps)."""
    from services.segmenter.bparhmm import SamplerConfig
    from services.segmenter.bparhmm.sampler import Sampler, build_ar_data

    data = build_ar_data(seqs, 1)
    s = Sampler(data, SamplerConfig(), np.random.default_rng(seed))
    for _ in range(30):
        s.sweep()
    parts = {"shared": s._sample_shared, "unique": s._unique, "z": s._sample_z, "split_merge": s._split_merge,
             "eta": s._sample_eta, "theta": s._theta, "hyper": s._sample_hyper, "compact": s._compact,
             "joint_log_prob": s.joint_log_prob}
    spent = dict.fromkeys(parts, 0.0)
    for _ in range(sweeps):
        s._begin_sweep()
        for name, fn in parts.items():
            t = time.perf_counter()
            fn()
            spent[name] += time.perf_counter() - t
    out = {k: round(v / sweeps * 1e3, 4) for k, v in spent.items()}
    out["total"] = round(sum(spent.values()) / sweeps * 1e3, 4)
    out["K"] = s.K
    return out


def _speed(quick: bool, seed: int, compile_from_scratch: bool) -> dict:
    from services.segmenter.bparhmm import SamplerConfig, fit
    from services.segmenter.bparhmm.sampler import warmup
    from services.segmenter.bparhmm.synthetic import ar_switching_set

    out: dict = {"kernel_load": _kernel_times(compile_from_scratch)}
    seqs, _ = ar_switching_set(seed, n_seq=7, T=300, D=8)
    chains, iters = (10, 1000) if not quick else (4, 200)
    warmup()  # this process; the workers warm up in their initializer
    workers = min(2, os.cpu_count() or 1)
    load0 = _load()
    t0 = time.perf_counter()
    fit(seqs, SamplerConfig(iterations=iters, chains=chains, workers=workers), seed)
    out["paper_workload"] = {"chains": chains, "iters": iters, "n_seq": 7, "T": 300, "D": 8,
                             "workers": workers, "wall_s": round(time.perf_counter() - t0, 2),
                             "load_before_after": [load0, _load()], "target_wall_s_for_10x1000": 20.0,
                             "note": "wall includes process start and kernel load in the workers"}
    n_it = 30 if quick else 100

    def per_sweep(n_seq: int, T: int) -> float:
        s, _ = ar_switching_set(seed, n_seq=n_seq, T=T, D=8)
        t = time.perf_counter()
        fit(s, SamplerConfig(iterations=n_it, chains=1, workers=1), seed)
        return round((time.perf_counter() - t) / n_it, 6)

    load0 = _load()
    out["s_per_sweep_vs_length"] = {str(T): per_sweep(7, T) for T in (100, 300, 1000)}
    out["s_per_sweep_vs_count"] = {str(n): per_sweep(n, 300) for n in (2, 7, 20)}
    out["per_sweep_load"] = [load0, _load()]
    load0 = _load()
    out["sweep_breakdown_ms_7x300x8"] = _sweep_breakdown(seqs, seed, 50 if quick else 300)
    out["sweep_breakdown_load"] = [load0, _load()]
    return out


def run(args: argparse.Namespace) -> int:
    chains = args.chains or (4 if args.quick else 10)
    iters = args.iters or (150 if args.quick else 1000)
    report: dict = {"accuracy": {}, "metric": "normalised Hamming distance after Hungarian matching"}
    for name in [s for s in args.sets.split(",") if s]:
        print(f"bench segment: {name}", file=sys.stderr)
        try:
            seqs, labels = _load_set(name, args.seed)
        except Exception as exc:  # a missing data folder is reported, not fatal
            report["accuracy"][name] = {"error": f"cannot load: {exc}"}
            continue
        K = len(np.unique(np.concatenate(labels)))
        entry = {"n_seq": len(seqs), "D": int(seqs[0].shape[1]), "true_K": int(K),
                 "bparhmm": _ours(seqs, labels, chains=chains, iters=iters, seed=args.seed)}
        if args.posterior_check:
            kept = max(entry["bparhmm"]["chain_log_probs"])
            entry["posterior_check"] = _posterior_check(seqs, labels, iters=iters, seed=args.seed, kept_log_prob=kept)
        if not args.no_peers:
            for peer, fn in PEERS.items():
                t0 = time.perf_counter()
                try:
                    entry[peer] = {"hamming": round(fn(seqs, labels, K, args.seed), 4),
                                   "wall_s": round(time.perf_counter() - t0, 2)}
                except ImportError as exc:
                    entry[peer] = {"error": f"not installed: {exc}"}
                except Exception as exc:  # a peer failing must not hide our numbers
                    entry[peer] = {"error": f"{type(exc).__name__}: {exc}"}
            ours = entry["bparhmm"]["hamming"]
            peers = [v["hamming"] for k, v in entry.items() if k in PEERS and "hamming" in v]
            entry["better_than_every_peer"] = bool(peers) and all(ours < p for p in peers)
        report["accuracy"][name] = entry
    if not args.no_speed:
        print("bench segment: speed", file=sys.stderr)
        report["speed"] = _speed(args.quick, args.seed, args.compile_time)
    print(json.dumps(report, indent=1))
    return 0
