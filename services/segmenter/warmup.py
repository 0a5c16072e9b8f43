"""Compile the BP-AR-HMM sampler once, so that the first segmentation does not wait for it.

The sampler's kernels are numba functions compiled with ``cache=True``: the first process that
runs them compiles them (1-2 minutes on a laptop core) and leaves the machine code in
``services/segmenter/bparhmm/__pycache__``; every later process loads it in a second or two.
``deploy/setup.sh`` (and so the Docker image) runs this module once after installing:

    python -m services.segmenter.warmup

It fits a tiny synthetic data set through the public :func:`~services.segmenter.bparhmm.fit`
API, in a chain worker process as the service does, so the same kernels are compiled. Run
again, it only loads the cache. Exit 0 on success.
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from services.segmenter.bparhmm import SamplerConfig, fit
from services.segmenter.config import SegmenterConfig


def warm_up(*, iterations: int = 20, seed: int = 0) -> float:
    """Run a tiny fit with the segmenter service's sampler settings; returns the wall seconds."""
    rng = np.random.default_rng(seed)
    sequences = []
    for _ in range(2):  # two 2-D sequences, each two AR regimes (a slow drift, then a fast one)
        a = np.cumsum(rng.normal(0.0, 0.01, (40, 2)), axis=0)
        b = a[-1] + np.cumsum(rng.normal(0.05, 0.03, (40, 2)), axis=0)
        sequences.append(np.vstack([a, b]))
    config: SamplerConfig = SegmenterConfig().sampler.model_copy(update={"chains": 1, "iterations": iterations})
    started = time.monotonic()
    fit(sequences, config, seed=seed)
    return time.monotonic() - started


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m services.segmenter.warmup", description=__doc__.splitlines()[0])
    parser.add_argument("--iterations", type=int, default=20, help="sweeps of the tiny fit")
    args = parser.parse_args(argv)
    seconds = warm_up(iterations=args.iterations)
    print(f"sampler ready ({seconds:.1f} s; compiled kernels are cached for every later run)", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
