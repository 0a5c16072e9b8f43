"""`lfd bench segment`: segmentation accuracy against peers, and sampler speed (JSON on stdout).

Accuracy: normalised Hamming distance after Hungarian matching on mocap6 (real, 12-D, AR(1)),
fox-synth (the stored Fox-protocol set) and a freshly generated Hughes-style SynthAR set; our
BP-AR-HMM is not told the number of behaviours, the peers are (dynamax's EM-fitted
LinearAutoregressiveHMM, hmmlearn's GaussianHMM, ruptures change points + k-means).
Peers are optional imports: a missing one is reported, not fatal.
Speed: the paper's workload (10 chains x 1000 sweeps, 7 sequences x 300 steps x 8 dims) wall
time, and seconds per sweep against sequence length and count.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import sys
import time
from pathlib import Path

import numpy as np

logger = logging.getLogger(__name__)

DATA = Path(os.environ.get("LFD_SHARED_DATA", "/work/shared/data"))


def register(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--quick", action="store_true", help="few chains and sweeps (minutes, not tens)")
    parser.add_argument("--chains", type=int, default=None, help="chains per accuracy run")
    parser.add_argument("--iters", type=int, default=None, help="sweeps per chain for accuracy runs")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--sets", default="mocap6,fox-synth,synthar", help="comma list of data sets")
    parser.add_argument("--no-peers", action="store_true", help="skip the peer methods")
    parser.add_argument("--no-speed", action="store_true", help="skip the speed section")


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

    t0 = time.perf_counter()
    res = fit(seqs, SamplerConfig(iterations=iters, chains=chains), seed)
    wall = time.perf_counter() - t0
    return {
        "hamming": hamming_distance(labels, res.labels), "n_labels": len(res.features),
        "chains": chains, "iters": iters, "wall_s": wall, "chosen_chain": res.chosen_chain,
        "chain_log_probs": [t.log_prob for t in res.traces],
    }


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
    preds = []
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


def _speed(quick: bool, seed: int) -> dict:
    from services.segmenter.bparhmm import SamplerConfig, fit
    from services.segmenter.bparhmm.synthetic import ar_switching_set

    out: dict = {}
    seqs, _ = ar_switching_set(seed, n_seq=7, T=300, D=8)
    chains, iters = (10, 1000) if not quick else (4, 200)
    fit(seqs, SamplerConfig(iterations=2, chains=1), seed)  # warm numba cache in this process
    t0 = time.perf_counter()
    fit(seqs, SamplerConfig(iterations=iters, chains=chains), seed)
    out["paper_workload"] = {"chains": chains, "iters": iters, "n_seq": 7, "T": 300, "D": 8,
                             "workers": min(chains, os.cpu_count() or 1),
                             "wall_s": time.perf_counter() - t0, "target_wall_s_for_10x1000": 20.0}
    n_it = 30 if quick else 100

    def per_sweep(n_seq: int, T: int) -> float:
        s, _ = ar_switching_set(seed, n_seq=n_seq, T=T, D=8)
        t = time.perf_counter()
        fit(s, SamplerConfig(iterations=n_it, chains=1), seed)
        return (time.perf_counter() - t) / n_it

    out["s_per_sweep_vs_length"] = {str(T): per_sweep(7, T) for T in (100, 300, 1000)}
    out["s_per_sweep_vs_count"] = {str(n): per_sweep(n, 300) for n in (2, 7, 20)}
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
        if not args.no_peers:
            for peer, fn in PEERS.items():
                t0 = time.perf_counter()
                try:
                    entry[peer] = {"hamming": fn(seqs, labels, K, args.seed), "wall_s": time.perf_counter() - t0}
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
        report["speed"] = _speed(args.quick, args.seed)
    print(json.dumps(report, indent=1))
    return 0
