"""`lfd dmp reproduce` round trip on temporary files, and clear errors on bad files."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from tools.cli import main
from tools.dmp_cmd import format_trajectory, parse_trajectory


def _write_demo(path: Path, n: int = 30) -> tuple[np.ndarray, np.ndarray]:
    t = np.linspace(0.0, 1.5, n) + 10.0                     # times need not start at 0
    u = (t - t[0]) / (t[-1] - t[0])
    blend = 10 * u**3 - 15 * u**4 + 6 * u**5
    x = np.stack([blend, 0.5 * np.sin(np.pi * u), -blend], 1)
    path.write_text("# t x y z\n" + format_trajectory(t, x))
    return t, x


def test_round_trip(tmp_path: Path) -> None:
    src, out = tmp_path / "in.txt", tmp_path / "out.txt"
    t, x = _write_demo(src)
    assert main(["dmp", "reproduce", str(src), "--out", str(out)]) == 0
    t2, y = parse_trajectory(out.read_text())
    assert np.allclose(t2, t)
    assert y.shape == x.shape
    assert np.max(np.abs(y - x)) < 1e-3


def test_round_trip_with_goal_and_bases(tmp_path: Path) -> None:
    src, out = tmp_path / "in.txt", tmp_path / "out.txt"
    _write_demo(src)
    assert main(["dmp", "reproduce", str(src), "--out", str(out), "--bases", "25",
                 "--goal", "2", "0", "-2"]) == 0
    _, y = parse_trajectory(out.read_text())
    assert np.allclose(y[0], [0.0, 0.0, 0.0])
    assert np.linalg.norm(y[-1] - [2.0, 0.0, -2.0]) < np.linalg.norm(y[-1] - [1.0, 0.0, -1.0])


@pytest.mark.parametrize("content, message", [
    ("0 1\n0 2\n1 3\n", "increase strictly"),
    ("0 1\n0.1 nan\n0.2 3\n", "NaN"),
    ("0 1\n0.1 2\n", "at least 3"),
    ("0 1 2\n0.1 2\n0.2 3 4\n", "columns"),
    ("0 a\n", "not a list of numbers"),
    ("# nothing\n", "no samples"),
])
def test_bad_files(tmp_path: Path, capsys, content: str, message: str) -> None:
    src = tmp_path / "bad.txt"
    src.write_text(content)
    assert main(["dmp", "reproduce", str(src), "--out", str(tmp_path / "o.txt")]) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err
    assert not (tmp_path / "o.txt").exists()


def test_wrong_goal_length(tmp_path: Path, capsys) -> None:
    src = tmp_path / "in.txt"
    _write_demo(src)
    assert main(["dmp", "reproduce", str(src), "--out", str(tmp_path / "o.txt"),
                 "--goal", "1", "2"]) == 2
    assert "--goal has 2 values" in capsys.readouterr().err


def test_missing_file(tmp_path: Path, capsys) -> None:
    assert main(["dmp", "reproduce", str(tmp_path / "none.txt"), "--out",
                 str(tmp_path / "o.txt")]) == 2
    assert "cannot read" in capsys.readouterr().err
