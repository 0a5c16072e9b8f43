"""`lfd segment FILE...`: offline BP-AR-HMM segmentation of numeric matrix files.

Each FILE is a whitespace-separated numeric matrix, one time step per line (a demonstration
MCAP will be accepted once the recorder exists). Writes result.json with, per input, the
label of every step and the segments [start, end) (end exclusive), plus the chosen chain's
joint log probability, the seed and the full sampler config.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from pathlib import Path

import numpy as np

logger = logging.getLogger(__name__)


def load_sequences(path: str | Path) -> list[np.ndarray]:
    """Sequences held in one input file, dispatched on the suffix.

    .mcap: demonstration recordings (not yet supported; wired after the recorder exists);
    anything else: one whitespace-separated numeric matrix = one (T, D) sequence.
    """
    from services.segmenter.errors import InputDataError
    from services.segmenter.matrix_io import load_matrix

    p = Path(path)
    if p.suffix.lower() == ".mcap":
        raise InputDataError(f"{p}: demonstration MCAP input is not yet supported; export a numeric matrix")
    return [load_matrix(p)]


def register(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("files", nargs="+", metavar="FILE", help="numeric matrix files (one step per line)")
    parser.add_argument("--chains", type=int, default=10, help="independent chains (default 10)")
    parser.add_argument("--iters", type=int, default=1000, help="sweeps per chain (default 1000)")
    parser.add_argument("--seed", type=int, default=0, help="run seed (default 0)")
    parser.add_argument("--order", type=int, default=1, help="AR order r (default 1)")
    parser.add_argument("--workers", type=int, default=None, help="worker processes (default: CPU count)")
    parser.add_argument("--out", default="result.json", help="output JSON path (default result.json)")


def run(args: argparse.Namespace) -> int:
    from services.segmenter.bparhmm import SamplerConfig, fit
    from services.segmenter.errors import SegmenterError

    try:
        sequences, names = [], []
        for f in args.files:
            for j, seq in enumerate(load_sequences(f)):
                sequences.append(seq)
                names.append(f if j == 0 else f"{f}#{j}")
        config = SamplerConfig(order=args.order, iterations=args.iters, chains=args.chains,
                               workers=args.workers)
    except SegmenterError as exc:
        print(f"lfd segment: {exc}", file=sys.stderr)
        return 2
    except ValueError as exc:  # pydantic validation of the flags
        print(f"lfd segment: invalid setting: {exc}", file=sys.stderr)
        return 2
    bar = None
    progress = None
    if sys.stderr.isatty():
        from tqdm import tqdm

        bar = tqdm(total=config.chains * config.iterations, unit="sweep", file=sys.stderr, desc="segment")
        done = [0] * config.chains

        def progress(chain: int, sweeps: int, _total: int) -> None:
            bar.update(sweeps - done[chain])
            done[chain] = sweeps
    try:
        result = fit(sequences, config, args.seed, progress=progress)
    except SegmenterError as exc:
        print(f"lfd segment: {exc}", file=sys.stderr)
        return 2
    finally:
        if bar is not None:
            bar.close()
    doc = {
        "seed": result.seed,
        "log_prob": result.log_prob,
        "chosen_chain": result.chosen_chain,
        "chain_log_probs": [t.log_prob for t in result.traces],
        "n_labels": len(result.features),
        "dropped_dims": list(result.dropped_dims),
        "hyperparameters": result.hyperparameters,
        "config": result.config.model_dump(mode="json"),
        "inputs": [
            {"file": name, "labels": lab.tolist(),
             "segments": [{"start": s.start, "end": s.end, "label": s.label} for s in segs]}
            for name, lab, segs in zip(names, result.labels, result.segments)
        ],
    }
    try:
        Path(args.out).write_text(json.dumps(doc, indent=1))
    except OSError as exc:
        print(f"lfd segment: cannot write {args.out}: {exc}", file=sys.stderr)
        return 2
    logger.info("wrote %s: %d labels, log prob %.1f (chain %d)", args.out, len(result.features),
                result.log_prob, result.chosen_chain)
    return 0
