"""The output layer under failure (issue 11): all-or-nothing multi-file outputs, disk-full
errors naming the output, SIGINT/SIGTERM leaving no temporary file, the umask's mode,
concurrent writers, sanitised terminal output, and the files a report finds beside a log."""

from __future__ import annotations

import errno
import os
import shutil
import signal
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest
import test_bad_inputs
from conftest import REPO
from test_bad_inputs import _mcap, _snapshot, check_one_line_error, runner
from typer.testing import CliRunner

from auvlog.errors import OutputError, ScenarioError
from auvlog.io import atomic_path, atomic_write_text, transaction
from auvlog.table import read_table, write_table
from auvlog_cli.app import app
from auvlog_cli.common import sanitize

ws = test_bad_inputs.ws  # the catalogue's folder of good inputs (a module fixture)
AUVLOG = [sys.executable, "-c", "from auvlog_cli.app import main; main()"]
DISK_FULL = OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))


def _no_space(*_args: object, **_kwargs: object) -> None:
    raise DISK_FULL


# ----------------------------------------------------------------------------- partial
def test_replay_write_vehicle_and_table_both_or_neither(ws: Path, monkeypatch) -> None:
    """The table fails after the vehicle was written: neither appears (was: the vehicle)."""
    out, veh = ws / "est-partial.parquet", ws / "fitted-partial.toml"
    before = _snapshot(ws)
    monkeypatch.setattr(pq.ParquetWriter, "write_table", _no_space)
    res = runner.invoke(app, ["replay", str(ws / "log.parquet"), "--vehicle",
                              str(ws / "vehicle.toml"), "--no-smoother", "--out", str(out),
                              "--write-vehicle", str(veh)])
    line = check_one_line_error(res, "est-partial.parquet", "--out")
    assert "No space left" in line
    assert _snapshot(ws) == before


def test_fit_plot_and_vehicle_both_or_neither(ws: Path, monkeypatch) -> None:
    """The vehicle fails after the figure was written: neither appears."""
    real_write_text = Path.write_text

    def write_text(self: Path, *args: object, **kwargs: object) -> int:
        if self.name.endswith(".tmp"):
            raise DISK_FULL
        return real_write_text(self, *args, **kwargs)

    before = _snapshot(ws)
    monkeypatch.setattr(Path, "write_text", write_text)
    res = runner.invoke(app, ["fit", "thrust-curve", str(ws / "tank.csv"),
                              "--plot", str(ws / "fit.png"),
                              "--write-vehicle", str(ws / "fit.toml")])
    check_one_line_error(res, "fit.toml", "--write-vehicle")
    assert _snapshot(ws) == before


def test_synth_failure_writes_no_file(tmp_path: Path, monkeypatch) -> None:
    """The first simulation fails after true-vehicle.toml was written: the folder stays empty."""
    def fail(*_args: object, **_kwargs: object) -> None:
        raise ScenarioError("simulated failure", field="duration_s")

    monkeypatch.setattr("auvlog.synth.simulate", fail)
    res = runner.invoke(app, ["synth", str(tmp_path / "set")])
    check_one_line_error(res, None, "simulated failure")
    assert list((tmp_path / "set").iterdir()) == []


def test_disk_full_names_the_output_not_the_temp_file(ws: Path, monkeypatch) -> None:
    before = _snapshot(ws)
    monkeypatch.setattr(pd.DataFrame, "to_csv", _no_space)
    res = runner.invoke(app, ["export", str(ws / "log.parquet"), "--to", "csv", "--out",
                              str(ws / "existing.parquet")])
    line = check_one_line_error(res, "existing.parquet", "--out")
    assert "No space left" in line
    assert _snapshot(ws) == before  # the existing output is kept


def test_transaction_commits_all_or_none(tmp_path: Path) -> None:
    (tmp_path / "a.txt").write_text("old a")
    with pytest.raises(RuntimeError), transaction():
        atomic_write_text(tmp_path / "a.txt", "new a")
        atomic_write_text(tmp_path / "b.txt", "new b")
        raise RuntimeError
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.txt"]
    assert (tmp_path / "a.txt").read_text() == "old a"
    with transaction():
        atomic_write_text(tmp_path / "a.txt", "new a")
        atomic_write_text(tmp_path / "b.txt", "new b")
        assert (tmp_path / "a.txt").read_text() == "old a"  # nothing renamed before the end
    assert (tmp_path / "a.txt").read_text() == "new a" and (tmp_path / "b.txt").exists()
    with pytest.raises(OutputError, match="written twice"), transaction():
        atomic_write_text(tmp_path / "c.txt", "1")
        atomic_write_text(tmp_path / "c.txt", "2")
    assert not (tmp_path / "c.txt").exists()


def test_a_failed_rename_puts_back_the_files_already_replaced(tmp_path: Path,
                                                              monkeypatch) -> None:
    (tmp_path / "a.txt").write_text("old a")
    real = os.replace
    calls = []

    def replace(src: str | Path, dst: str | Path) -> None:
        calls.append(dst)
        if Path(dst).name == "b.txt":
            raise DISK_FULL
        real(src, dst)

    monkeypatch.setattr(os, "replace", replace)
    with pytest.raises(OutputError, match=r"b\.txt: cannot write: No space left"), transaction():
        atomic_write_text(tmp_path / "a.txt", "new a")
        atomic_write_text(tmp_path / "b.txt", "new b")
        atomic_write_text(tmp_path / "c.txt", "new c")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.txt"]
    assert (tmp_path / "a.txt").read_text() == "old a"


# ----------------------------------------------------------------------------- signals
def _interruptible() -> None:
    """SIGINT as at a terminal: a test run started in the background of a shell without job
    control inherits SIGINT ignored, and Python then never raises KeyboardInterrupt."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _wait_for_temp(folder: Path, proc: subprocess.Popen, limit_s: float = 120.0) -> None:
    t0 = time.monotonic()
    while not any(p.name.endswith(".tmp") for p in folder.iterdir()):
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() - t0 < limit_s, "no temporary file appeared"
        time.sleep(0.05)


def test_sigint_and_sigterm_during_synth_leave_nothing(tmp_path: Path) -> None:
    """Both runs are interrupted while their first output is a temporary file: no sample
    set, half or whole, and no temporary file remains; SIGTERM still terminates."""
    runs = {}
    for sig in (signal.SIGINT, signal.SIGTERM):
        d = tmp_path / sig.name
        d.mkdir()
        runs[sig] = (d, subprocess.Popen([*AUVLOG, "synth", str(d)], stdout=subprocess.PIPE,
                                         stderr=subprocess.PIPE, preexec_fn=_interruptible))
    for sig, (d, proc) in runs.items():
        _wait_for_temp(d, proc)
        proc.send_signal(sig)
    for sig, (d, proc) in runs.items():
        _, err = proc.communicate(timeout=120)
        assert list(d.iterdir()) == [], sig
        assert b"Traceback" not in err, err
        assert proc.returncode == (-signal.SIGTERM if sig == signal.SIGTERM else 130), \
            (sig, proc.returncode, err)


def _big_table(path: Path, rows: int = 200_000) -> Path:
    t = np.arange(rows) * 0.01
    return write_table(pd.DataFrame({"t": t, "u": np.sin(t), "psi": np.cos(t)}), path)


def test_sigint_and_sigterm_during_export_leave_no_temp_file(tmp_path: Path) -> None:
    big = _big_table(tmp_path / "big.parquet")
    procs = {}
    for sig in (signal.SIGINT, signal.SIGTERM):
        d = tmp_path / sig.name
        d.mkdir()
        procs[sig] = (d, subprocess.Popen([*AUVLOG, "export", str(big), "--to", "mcap", "--out",
                                           str(d / "big.mcap")], stderr=subprocess.PIPE,
                                          preexec_fn=_interruptible))
    for sig, (d, proc) in procs.items():
        _wait_for_temp(d, proc)
        proc.send_signal(sig)
    for sig, (d, proc) in procs.items():
        _, err = proc.communicate(timeout=120)
        assert proc.returncode != 0 and list(d.iterdir()) == [], (sig, err)
        assert b"Traceback" not in err, err


def test_two_concurrent_ingests_to_one_out(ws: Path, tmp_path: Path) -> None:
    """Each writer has its own temporary file; the last rename wins with a whole table."""
    from concurrent.futures import ThreadPoolExecutor

    from auvlog.ingest import ingest_to_parquet

    out = tmp_path / "same.parquet"
    with ThreadPoolExecutor(2) as pool:
        runs = [pool.submit(ingest_to_parquet, ws / "log.csv", out,
                            mapping=ws / "log.map.toml") for _ in range(2)]
        rows = {len(r.result().frame) for r in runs}
    frame, meta = read_table(out)
    assert rows == {len(frame)} and len(frame) > 300 and meta["source"] == "log.csv"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["same.parquet"]


# ----------------------------------------------------------------------------- modes
@pytest.mark.parametrize("umask", [0o022, 0o002, 0o077])
def test_outputs_get_the_umask_mode(tmp_path: Path, umask: int) -> None:
    """Was 0600 whatever the umask (mkstemp): teammates and web servers could not read."""
    old = os.umask(umask)
    try:
        (tmp_path / "old.txt").write_text("x")
        os.chmod(tmp_path / "old.txt", 0o600)
        atomic_write_text(tmp_path / "new.txt", "x")
        atomic_write_text(tmp_path / "old.txt", "y")
        with transaction(), atomic_path(tmp_path / "t.txt") as tmp:
            tmp.write_text("z")
    finally:
        os.umask(old)
    for name in ("new.txt", "old.txt", "t.txt"):
        assert (tmp_path / name).stat().st_mode & 0o777 == 0o666 & ~umask, name


def test_report_output_mode(ws: Path, tmp_path: Path) -> None:
    old = os.umask(0o022)
    try:
        res = runner.invoke(app, ["export", str(ws / "log.parquet"), "--to", "csv", "--out",
                                  str(tmp_path / "shared.csv")])
    finally:
        os.umask(old)
    assert res.exit_code == 0
    assert (tmp_path / "shared.csv").stat().st_mode & 0o777 == 0o644


# ----------------------------------------------------------------------------- terminal
def test_topic_and_column_names_are_escaped(ws: Path) -> None:
    mcap = _mcap(ws, "esc.mcap", topic="/nav\x1b]0;owned\x07\u202e")
    res = CliRunner().invoke(app, ["info", mcap], color=True)  # as on a terminal
    assert res.exit_code == 0
    assert "\x1b" not in res.stdout and "\u202e" not in res.stdout
    assert "/nav\\x1b]0;owned\\x07\\u202e" in res.stdout
    csv = ws / "esc.csv"
    csv.write_text("t,\x1b[2Jspeed\b,u\n0,1,2\n1,2,3\n")
    res = CliRunner().invoke(app, ["info", str(csv)], color=True)
    assert res.exit_code == 0 and "\\x1b[2Jspeed\\x08" in res.stdout and "\x1b" not in res.stdout


def test_sanitize() -> None:
    assert sanitize("a\tb\nc") == "a\tb\nc"
    assert sanitize("a\tb\nc", one_line=True) == "a\\tb\\nc"
    assert sanitize("\x1b[31m\x9b\u2066\x7f\udcff") == "\\x1b[31m\\x9b\\u2066\\x7f\\udcff"
    assert sanitize("température ok ✓") == "température ok ✓"


# ----------------------------------------------------------------------------- report
def test_report_says_which_files_beside_the_log_it_used(ws: Path, tmp_path: Path) -> None:
    from auvlog.report import build_report, report_summary
    from auvlog.report.loading import load_log

    for name, target in (("log.csv", "trial.csv"), ("log.map.toml", "trial.map.toml"),
                         ("truth.parquet", "trial.truth.parquet")):
        shutil.copy(ws / name, tmp_path / target)
    rep = build_report(tmp_path / "trial.csv", smoother=False, controllers=())
    notes = [w["message"] for w in report_summary(rep)["warnings"] if w["level"] == "info"]
    assert any("trial.map.toml found beside the log" in n for n in notes), notes
    assert any("trial.truth.parquet found beside the log" in n for n in notes), notes
    # given explicitly, the mapping is not "found"; without the truth file, no truth is
    # (the loading step the report's notes are made from)
    (tmp_path / "trial.truth.parquet").unlink()
    loaded = load_log(tmp_path / "trial.csv", mapping=tmp_path / "trial.map.toml")
    assert not loaded.metadata.get("mapping_found") and not loaded.metadata.get("truth_file")
    assert loaded.frame["t"].is_monotonic_increasing and len(loaded.frame) > 100


# ----------------------------------------------------------------------------- vehicle
def test_write_vehicle_keeps_a_base_provenance_with_datetimes_and_tables(ws: Path,
                                                                        tmp_path: Path) -> None:
    """Was a traceback: provenance holding a TOML datetime or an array of tables."""
    base = tmp_path / "base.toml"
    base.write_text((ws / "vehicle.toml").read_text() + (
        '\n[provenance]\nwhen = 1979-05-27T07:32:00Z\nday = 1979-05-27\n'
        '"odd key\\n" = "line 1\\nline 2 \\u001b[31m"\n'
        '[[provenance.runs]]\nname = "a"\n[[provenance.runs]]\nname = "b"\n'))
    out = tmp_path / "fitted.toml"
    res = runner.invoke(app, ["fit", "thrust-curve", str(ws / "tank.csv"),
                              "--vehicle", str(base),
                              "--write-vehicle", str(out)])
    assert res.exit_code == 0, res.output
    prov = tomllib.loads(out.read_text())["provenance"]
    assert prov["runs"] == [{"name": "a"}, {"name": "b"}]
    assert prov["odd key\n"] == "line 1\nline 2 \x1b[31m"
    assert str(prov["when"]) == "1979-05-27 07:32:00+00:00" and "thrust_curve" in prov
    res = runner.invoke(app, ["simulate", str(REPO / "scenarios" / "paper-eq53.toml"),
                              "--duration", "1", "--vehicle", str(out), "--out",
                              str(tmp_path / "run.parquet")])
    assert res.exit_code == 0, res.output


def test_library_warnings_never_reach_the_terminal(ws: Path, monkeypatch) -> None:
    """Was: numpy RuntimeWarnings and pandas hints printed as extra lines."""
    import warnings

    from auvlog.errors import MissingChannelError

    def noisy(*_args: object, **_kwargs: object) -> None:
        warnings.warn("invalid value encountered in cast", RuntimeWarning, stacklevel=1)
        np.float64(1.0) / np.float64(0.0)
        raise MissingChannelError("missing channel X", field="X")

    monkeypatch.setattr("auvlog.replay.replay_file", noisy)
    res = runner.invoke(app, ["replay", str(ws / "log.parquet"), "--vehicle",
                              str(ws / "vehicle.toml"), "--out", str(ws / "w.parquet")])
    check_one_line_error(res, "log.parquet", "X")
