"""Skill library: JSON round trip and frozen-skill recognition (paper experiment 2)."""

import json

import numpy as np
import pytest

from services.segmenter.bparhmm import SamplerConfig, fit
from services.segmenter.bparhmm.synthetic import _simulate
from services.segmenter.errors import LibraryError
from services.segmenter.library import SkillLibrary, library_from_result, segment_with_library
from services.segmenter.metrics import hamming_distance


def _behaviours():
    ang = [0.0, 1.2, 2.4]
    A = np.stack([0.95 * np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]]) for a in ang])
    Sigma = np.stack([np.eye(2) * v for v in (0.3, 0.6, 1.0)])
    return A, Sigma


@pytest.fixture(scope="module")
def learned():
    A, Sigma = _behaviours()
    rng = np.random.default_rng(0)
    seqs, labels = zip(*[_simulate(A, Sigma, np.array([0, 1]), 200, 0.97, rng) for _ in range(3)])
    res = fit(list(seqs), SamplerConfig(iterations=50, workers=1), seed=3, chains=2)
    assert hamming_distance(list(labels), res.labels) < 0.1
    return res, library_from_result(res)


def test_json_round_trip(tmp_path, learned):
    _, lib = learned
    path = tmp_path / "lib.json"
    lib.save(path)
    back = SkillLibrary.load(path)
    assert [s.skill_id for s in back.skills] == [s.skill_id for s in lib.skills]
    for a, b in zip(back.skills, lib.skills):
        np.testing.assert_array_equal(a.A, b.A)
    assert back.n_sequences == 3
    doc = json.loads(path.read_text())
    doc["skills"][0]["Sigma"] = [[1.0, 2.0], [2.0, 1.0]]
    with pytest.raises(LibraryError, match="positive definite"):
        SkillLibrary.from_json(doc)
    with pytest.raises(LibraryError):
        SkillLibrary.from_json({"version": "1.0"})


def test_frozen_skills_recognised_and_new_skill_born(learned):
    _, lib = learned
    A, Sigma = _behaviours()
    rng = np.random.default_rng(9)
    y, z = _simulate(A, Sigma, np.array([0, 1, 2]), 300, 0.98, rng)  # behaviour 2 is new
    res = segment_with_library([y], lib, SamplerConfig(iterations=40, workers=1), seed=4, chains=2)
    assert hamming_distance([z], res.labels) < 0.15
    lab = res.labels[0]
    ids = {f.label: f.library_id for f in res.features}
    known = {s.skill_id: s for s in lib.skills}
    # steps of the known behaviours carry library skills with untouched parameters
    for true_k in (0, 1):
        mask = z == true_k
        vals, counts = np.unique(lab[mask], return_counts=True)
        lid = ids[int(vals[np.argmax(counts)])]
        assert lid is not None
        f = next(f for f in res.features if f.library_id == lid)
        np.testing.assert_array_equal(f.A, known[lid].A)
    vals, counts = np.unique(lab[z == 2], return_counts=True)
    assert ids[int(vals[np.argmax(counts)])] is None
    grown = library_from_result(res, previous=lib)
    assert grown.n_sequences == 4
    assert len(grown.skills) == len(lib.skills) + sum(f.library_id is None for f in res.features)
