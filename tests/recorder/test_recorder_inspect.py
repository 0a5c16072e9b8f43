"""`lfd inspect` on finished, unfinished (killed) and damaged files."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

from mcap.reader import make_reader

from schemas import topics as T
from schemas.messages import Clock
from services.recording import LogTimeAssigner, SessionWriter, channel_specs, read_recording
from tools.cli import main as lfd
from tools.inspect_cmd import summarise


def _session(tmp_path: Path, *, finish: bool = True) -> Path:
    """100 clocks at 100 Hz of sim time starting at 2 s, flushed in small chunks."""
    times = LogTimeAssigner(lambda: 1_700_000_000_000_000_000)
    w = SessionWriter(
        directory=tmp_path / "rec", session_id="s", channels=channel_specs(with_foxglove=False),
        rotate_size_bytes=10**9, chunk_size_bytes=4096,
    )
    w.open()
    for i in range(100):
        stamp = 2_000_000_000 + i * 10_000_000
        data = Clock(stamp_ns=stamp, seq=i, control_period_ns=10_000_000).model_dump_json().encode()
        w.write(T.CLOCK.key, data, log_time_ns=times.assign(), publish_time_ns=stamp, sequence=i)
    w.flush()
    path = w.paths[0]
    if finish:
        w.close()
        return path
    killed = tmp_path / "killed.mcap"
    shutil.copyfile(path, killed)  # as a SIGKILL leaves it
    w.close()
    return killed


def test_summary_counts_rates_and_sim_time_range(tmp_path):
    (clock,) = [t for t in summarise(read_recording(_session(tmp_path))) if t.count]
    assert clock.topic == T.CLOCK.key and clock.count == 100 and clock.schema == "lfd.v1.Clock"
    assert clock.first_stamp_ns == 2_000_000_000 and clock.last_stamp_ns == 2_990_000_000
    assert abs(clock.rate_hz - 100.0) < 1e-9


def test_inspect_finished_file(tmp_path, capsys):
    assert lfd(["inspect", str(_session(tmp_path))]) == 0
    out = capsys.readouterr().out
    assert "finished" in out and T.CLOCK.key in out and "100.00" in out and "2.000" in out


def test_inspect_json(tmp_path, capsys):
    assert lfd(["inspect", "--json", str(_session(tmp_path))]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["messages"] == 100 and doc["files"][0]["finished"] is True
    assert doc["sim_time_ns"] == [2_000_000_000, 2_990_000_000]


def test_inspect_unfinished_file_says_so(tmp_path, capsys):
    assert lfd(["inspect", str(_session(tmp_path, finish=False))]) == 0
    captured = capsys.readouterr()
    assert "unfinished" in captured.out and "   100  " in captured.out
    assert "unfinished" in captured.err


def test_inspect_damaged_file_salvages_and_fails(tmp_path, capsys):
    path = _session(tmp_path)
    with open(path, "rb") as fh:
        chunk = make_reader(fh).get_summary().chunk_indexes[1]
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(path.read_bytes()[: chunk.chunk_start_offset + chunk.chunk_length - 10])
    assert lfd(["inspect", str(cut)]) == 1
    captured = capsys.readouterr()
    assert "damaged" in captured.out and "error: damaged file" in captured.err
    assert "partial record" in captured.err


def test_inspect_not_an_mcap_file(tmp_path, capsys):
    (tmp_path / "x.mcap").write_bytes(b"nope")
    assert lfd(["inspect", str(tmp_path / "x.mcap")]) == 1
    assert "not an MCAP file" in capsys.readouterr().err
