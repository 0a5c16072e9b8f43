"""Bad input gives a clear SegmenterError (or a documented treatment), never a crash."""

import numpy as np
import pytest

from services.segmenter.bparhmm import SamplerConfig, fit
from services.segmenter.errors import InputDataError, SegmenterError
from services.segmenter.matrix_io import load_matrix, parse_matrix
from services.segmenter.metrics import hamming_distance

CFG = SamplerConfig(iterations=3, workers=1)


def _seq(T=40, D=2, seed=0):
    return np.cumsum(np.random.default_rng(seed).standard_normal((T, D)), axis=0)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_rejected(bad):
    y = _seq()
    y[7, 1] = bad
    with pytest.raises(InputDataError, match="step 7, dim 1"):
        fit([y], CFG, chains=1)


def test_shorter_than_order():
    with pytest.raises(InputDataError, match="AR order 2"):
        fit([_seq(), _seq(T=2)], CFG.model_copy(update={"order": 2}), chains=1)


def test_mismatched_dims():
    with pytest.raises(InputDataError, match="different numbers of dims"):
        fit([_seq(D=2), _seq(D=3)], CFG, chains=1)


def test_empty_and_wrong_shapes():
    with pytest.raises(InputDataError):
        fit([], CFG, chains=1)
    with pytest.raises(InputDataError):
        fit(np.zeros((10, 2)), CFG, chains=1)
    with pytest.raises(InputDataError):
        fit([np.zeros((3, 2, 2))], CFG, chains=1)


def test_constant_dims_are_dropped_and_reported():
    y = _seq(D=3)
    y[:, 1] = 4.2
    res = fit([y], CFG, chains=1)
    assert res.dropped_dims == (1,)
    assert res.kept_dims == (0, 2)
    assert res.labels[0].shape == (40,)
    assert np.isfinite(res.log_prob)
    z = np.zeros((20, 2))
    with pytest.raises(InputDataError, match="constant"):
        fit([z], CFG, chains=1)


def test_one_dimensional_input_is_a_column():
    res = fit([_seq(D=1)[:, 0]], CFG, chains=1)
    assert res.features[0].A.shape == (1, 1)


def test_matrix_io_errors(tmp_path):
    with pytest.raises(InputDataError, match="no such file"):
        load_matrix(tmp_path / "missing.txt")
    with pytest.raises(InputDataError, match=":2: 'abc' is not a number"):
        parse_matrix("1 2\n3 abc\n")
    with pytest.raises(InputDataError, match="3 columns, expected 2"):
        parse_matrix("1 2\n3 4 5\n")
    with pytest.raises(InputDataError, match="NaN/inf"):
        parse_matrix("1 nan\n")
    with pytest.raises(InputDataError, match="no numeric rows"):
        parse_matrix("# only a comment\n\n")
    p = tmp_path / "ok.txt"
    p.write_text("# header\n1 2\n\n3 4\n")
    assert load_matrix(p).shape == (2, 2)


def test_metrics():
    t = [np.array([0, 0, 1, 1]), np.array([2, 2])]
    assert hamming_distance(t, [np.array([5, 5, 7, 7]), np.array([9, 9])]) == 0.0
    # an extra estimated label that has no partner counts as an error
    assert hamming_distance(np.array([0, 0, 0, 0]), np.array([1, 1, 1, 2])) == pytest.approx(0.25)
    with pytest.raises(SegmenterError):
        hamming_distance(np.array([0, 1]), np.array([0]))


def test_cli_bad_file_exits_cleanly(tmp_path, capsys):
    import argparse

    from tools import segment_cmd

    parser = argparse.ArgumentParser()
    segment_cmd.register(parser)
    bad = tmp_path / "bad.txt"
    bad.write_text("1 2\n3 x\n")
    assert segment_cmd.run(parser.parse_args([str(bad), "--out", str(tmp_path / "r.json")])) == 2
    assert "not a number" in capsys.readouterr().err
    mcap = tmp_path / "demo.mcap"
    mcap.write_bytes(b"")
    assert segment_cmd.run(parser.parse_args([str(mcap)])) == 2
    assert "not an MCAP file" in capsys.readouterr().err


def test_cli_writes_result(tmp_path):
    import argparse
    import json

    from tools import segment_cmd

    f = tmp_path / "a.txt"
    np.savetxt(f, _seq(T=30))
    parser = argparse.ArgumentParser()
    segment_cmd.register(parser)
    out = tmp_path / "r.json"
    args = parser.parse_args([str(f), str(f), "--chains", "1", "--iters", "3", "--seed", "4", "--out", str(out)])
    assert segment_cmd.run(args) == 0
    doc = json.loads(out.read_text())
    assert doc["seed"] == 4 and len(doc["inputs"]) == 2
    assert len(doc["inputs"][0]["labels"]) == 30
    assert doc["inputs"][0]["segments"][-1]["end"] == 30
    assert doc["config"]["iterations"] == 3


def test_transition_weights_that_underflow_do_not_break_the_sampler():
    """With alpha and kappa near 0 (the vague hyperpriors let them drift there on little
    data: seen at alpha 1e-8, kappa 4e-3 after 14,824 sweeps on two short demonstrations)
    Gamma draws of eta underflow to exactly 0; a row of zeros used to raise ZeroDivisionError
    in the compiled transition normalisation and failed the whole segmentation."""
    seqs = [_seq(60, 2, seed=s) for s in range(2)]
    config = SamplerConfig(alpha=1e-12, kappa=0.0, move_alpha_kappa=False, iterations=40, workers=1)
    res = fit(seqs, config, seed=0, chains=2)
    assert np.isfinite(res.log_prob)
    assert all(np.isfinite(t.log_probs).all() for t in res.traces)


def test_a_non_sticky_model_kappa_zero_runs_with_every_move():
    """kappa = 0 (no self-transition bonus) is allowed; its MH never moves it, and it must not
    enter the hyperprior terms (no Gamma density at 0): the alpha move and the joint log
    probability used to fail with a math domain error."""
    seqs = [_seq(50, 2, seed=s) for s in range(2)]
    res = fit(seqs, SamplerConfig(kappa=0.0, iterations=20, workers=1), seed=1, chains=1)
    assert np.isfinite(res.log_prob) and res.hyperparameters["kappa"] == 0.0


def test_a_single_ar_step_is_segmented():
    """One sequence of order + 1 samples has one AR step: split-merge has no second anchor
    (it raised 'empty range for randrange()'); the step gets one label."""
    res = fit([_seq(4, 3)], SamplerConfig(order=3, iterations=10, workers=1), seed=2, chains=1)
    assert [len(l) for l in res.labels] == [4] and len(set(res.labels[0].tolist())) == 1
