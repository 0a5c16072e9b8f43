"""Affine AR behaviours (SamplerConfig.intercept): y_t = A y_{t-1} + b + e.

Point-to-point motions relax towards their own goal; without an intercept every behaviour's
fixed point is the data mean, so motions that differ only in where they go look alike.
"""

import json

import numpy as np
import pytest

from services.segmenter.bparhmm import SamplerConfig, fit
from services.segmenter.bparhmm.sampler import build_ar_data, build_prior
from services.segmenter.errors import LibraryError
from services.segmenter.library import SkillLibrary, library_from_result, segment_with_library
from services.segmenter.metrics import hamming_distance

GOALS = np.array([[4.0, 0.0], [-2.0, 3.5], [-2.0, -3.5]])


def _goal_directed(rng, n_segments: int, seg_len: int, a: float = 0.8, noise: float = 0.3):
    """Segments that each relax towards one of GOALS (never the same goal twice in a row)."""
    y, z, k = [GOALS[0] + rng.standard_normal(2)], [0], 0
    for _ in range(n_segments):
        k = (k + 1 + int(rng.integers(len(GOALS) - 1))) % len(GOALS)
        for _ in range(seg_len):
            y.append(GOALS[k] + a * (y[-1] - GOALS[k]) + noise * rng.standard_normal(2))
            z.append(k)
    return np.array(y), np.array(z)


@pytest.fixture(scope="module")
def goal_data():
    rng = np.random.default_rng(0)
    pairs = [_goal_directed(rng, 8, 25) for _ in range(3)]
    return [p[0] for p in pairs], [p[1] for p in pairs]


def test_ar_data_and_prior_carry_the_constant_regressor():
    y = np.arange(12.0).reshape(6, 2)
    plain = build_ar_data([y], order=2)
    affine = build_ar_data([y], order=2, intercept=True)
    assert plain.X.shape == (4, 4) and affine.X.shape == (4, 5)
    np.testing.assert_array_equal(affine.X[:, :4], plain.X)
    np.testing.assert_array_equal(affine.X[:, 4], 1.0)
    prior = build_prior(SamplerConfig(order=2, intercept=True, k0=0.5, k0_intercept=0.01), affine)
    np.testing.assert_array_equal(np.diag(prior.K), [0.5, 0.5, 0.5, 0.5, 0.01])
    assert prior.M.shape == (2, 5)


def test_intercept_separates_motions_towards_different_goals(goal_data):
    seqs, labels = goal_data
    affine = fit(seqs, SamplerConfig(iterations=100, workers=1, intercept=True), seed=1, chains=2)
    plain = fit(seqs, SamplerConfig(iterations=100, workers=1), seed=1, chains=2)
    assert hamming_distance(labels, affine.labels) < 0.05
    assert hamming_distance(labels, plain.labels) > 0.3
    # every learned behaviour's fixed point (I - A) y* = b is one of the goals
    for f in affine.features:
        A, b = f.A[:, :2], f.A[:, 2]
        goal = np.linalg.solve(np.eye(2) - A, b)
        assert np.min(np.linalg.norm(GOALS - goal, axis=1)) < 0.5


def test_library_keeps_the_intercept_and_refuses_a_mismatched_config(goal_data, tmp_path):
    seqs, _ = goal_data
    res = fit(seqs[:2], SamplerConfig(iterations=60, workers=1, intercept=True), seed=2, chains=1)
    lib = library_from_result(res)
    assert lib.intercept and lib.regressors == 3
    path = tmp_path / "lib.json"
    lib.save(path)
    back = SkillLibrary.load(path)
    assert back.intercept and back.frozen().A.shape[1:] == (2, 3)
    again = segment_with_library([seqs[2]], back, seed=3, chains=1, iterations=30)
    assert again.config.intercept
    assert any(f.library_id is not None for f in again.features)
    with pytest.raises(LibraryError, match="intercept"):
        segment_with_library([seqs[2]], back, SamplerConfig(iterations=5), seed=3)
    doc = json.loads(path.read_text())
    doc["intercept"] = False  # skills with 3 columns no longer fit a 2-D order-1 library
    with pytest.raises(LibraryError, match="do not fit"):
        SkillLibrary.from_json(doc)
    doc["intercept"] = "yes"
    with pytest.raises(LibraryError, match="true or false"):
        SkillLibrary.from_json(doc)
    del doc["intercept"]  # libraries written before the option load as plain AR
    for s in doc["skills"]:
        s["A"] = [row[:2] for row in s["A"]]
    assert not SkillLibrary.from_json(doc).intercept
