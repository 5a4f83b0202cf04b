"""CLI start-up: `auvlog --help` imports no command module, every `CMD --help` still lists its
options, a cold numba cache is announced, and a read-only install falls back to a writable
numba cache."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import REPO
from mcap.writer import Writer
from typer.testing import CliRunner

from auvlog import jit
from auvlog_cli.app import COMMANDS, COMPILING, app, first_paragraph, load_group

runner = CliRunner()
PROBE = """
import sys
sys.argv = ["auvlog", *sys.argv[1:]]
from auvlog_cli.app import main
try:
    main()
except SystemExit:
    pass
heavy = sorted(m for m in ("pandas", "numba", "scipy", "pyarrow") if m in sys.modules)
print("HEAVY", heavy)
"""


def _imports(*argv: str) -> list[str]:
    out = subprocess.run([sys.executable, "-c", PROBE, *argv], capture_output=True, text=True,
                         check=True, cwd=REPO).stdout
    return eval(out.rsplit("HEAVY", 1)[1])


def test_help_imports_nothing_heavy_and_commands_only_what_they_need():
    assert _imports("--help") == []
    # `fit thruster --help` imports the fit module (its defaults are in its help): not tested
    assert _imports("simulate", "--help") == []


def test_help_lists_every_command_with_its_own_first_paragraph():
    res = runner.invoke(app, ["--help"])
    assert res.exit_code == 0
    for name, (module, text) in COMMANDS.items():
        real = load_group(module).commands[name]
        assert first_paragraph(real.help) == text, name
        assert name in res.stdout
    assert "Turn a field log into the canonical, unit-checked table" in res.stdout


def test_the_command_table_lists_every_registered_command():
    for module in {m for m, _ in COMMANDS.values()}:
        for name in load_group(module).commands:
            assert COMMANDS.get(name, ("",))[0] == module, f"add {name!r} to COMMANDS"


@pytest.mark.parametrize("argv", [[c] for c in COMMANDS if c != "fit"]
                         + [["fit", "thrust-curve"], ["fit", "thruster"]])
def test_every_command_help_lists_its_options(argv):
    res = runner.invoke(app, [*argv, "--help"])
    assert res.exit_code == 0, res.output
    real = load_group(COMMANDS[argv[0]][0]).commands[argv[0]]
    if len(argv) > 1:
        real = real.commands[argv[1]]
    for param in real.params:
        for opt in param.opts:
            if opt.startswith("--"):
                assert opt in res.stdout, (argv, opt)


def test_unknown_command_is_a_usage_error():
    res = runner.invoke(app, ["ingets"])
    assert res.exit_code == 2 and "No such command" in res.output


def test_cold_numba_cache_is_announced_once(tmp_path):
    log = tmp_path / "nosummary.mcap"  # info scans it: one small kernel to compile
    with log.open("wb") as f:
        w = Writer(f, use_statistics=False, use_summary_offsets=False)
        w.start()
        cid = w.register_channel("/d", "json", w.register_schema("d", "jsonschema", b"{}"))
        for k in range(10):
            w.add_message(cid, log_time=k * 10**8, publish_time=0, data=b'{"z": 1}')
        w.finish()
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "cache")}
    argv = [sys.executable, "-m", "auvlog_cli.app", "info", str(log)]
    cold = subprocess.run(argv, capture_output=True, text=True, env=env, cwd=tmp_path)
    assert cold.returncode == 0, cold.stderr
    assert cold.stderr.count(COMPILING) == 1
    warm = subprocess.run(argv, capture_output=True, text=True, env=env, cwd=tmp_path)
    assert warm.returncode == 0 and COMPILING not in warm.stderr


def test_cache_falls_back_when_the_install_is_read_only(tmp_path, monkeypatch):
    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert jit.configure_cache() is None  # a writable source tree keeps numba's default
    monkeypatch.setattr(jit, "_writable", lambda folder: False)
    assert jit.configure_cache() == tmp_path / "xdg" / "auvlog" / "numba"
    assert os.environ["NUMBA_CACHE_DIR"] == str(tmp_path / "xdg" / "auvlog" / "numba")
    monkeypatch.delenv("NUMBA_CACHE_DIR")
    real_usable = jit._usable
    monkeypatch.setattr(jit, "_usable", lambda f: "xdg" not in str(f) and real_usable(f))
    assert jit.configure_cache().parent.name.startswith("auvlog-")  # HOME not writable either
    assert jit.configure_cache() is None  # already set: left alone


def _can_bind_read_only(tmp_path: Path) -> bool:
    if not shutil.which("unshare") or os.geteuid() != 0:
        return False
    probe = subprocess.run(["unshare", "-m", "sh", "-c",
                            f"mount --bind {tmp_path} {tmp_path} && "
                            f"mount -o remount,ro,bind {tmp_path}"], capture_output=True)
    return probe.returncode == 0


def test_read_only_install_and_home_still_run(tmp_path):
    """A copy of the package on a read-only mount, HOME read-only too: the kernels compile
    into a temporary folder instead of failing at import (as numba alone does)."""
    if not _can_bind_read_only(tmp_path):
        pytest.skip("needs root and unshare to make a read-only mount")
    src = tmp_path / "src"
    shutil.copytree(REPO / "auvlog", src / "auvlog",
                    ignore=shutil.ignore_patterns("__pycache__"))
    (src / "sitecustomize.py").write_text(  # import the copy, not the editable install
        "import sys\nsys.meta_path[:] = [f for f in sys.meta_path if 'editable' not in repr(f)]\n")
    (tmp_path / "home").mkdir()
    code = ("import json, os, auvlog.angles; print(json.dumps([os.environ.get('NUMBA_CACHE_DIR'),"
            " auvlog.angles.__file__, auvlog.angles.wrap_angle(4.0)]))")
    env = {k: v for k, v in os.environ.items() if k not in ("NUMBA_CACHE_DIR", "XDG_CACHE_HOME")}
    env |= {"HOME": str(tmp_path / "home"), "PYTHONPATH": str(src),
            "TMPDIR": str(tmp_path.parent)}
    script = (f"mount --bind {tmp_path} {tmp_path} && mount -o remount,ro,bind {tmp_path} && "
              f"cd / && {sys.executable} -c \"{code}\"")
    res = subprocess.run(["unshare", "-m", "sh", "-c", script], capture_output=True, text=True,
                         env=env)
    assert res.returncode == 0, res.stderr
    cache, module, value = json.loads(res.stdout)
    assert module.startswith(str(src)) and cache.startswith(str(tmp_path.parent))
    assert value == pytest.approx(4.0 - 2 * 3.141592653589793)


def test_unit_registry_survives_a_half_written_definitions_cache(tmp_path, monkeypatch):
    """pint writes its parsed-definitions cache non-atomically; a truncated file (another
    process mid-write) must not stop a command: the definitions are parsed again."""
    from auvlog import units

    monkeypatch.setattr(jit, "cache_folder", lambda name: tmp_path / name)
    units.registry.__wrapped__()  # writes the cache
    cached = list((tmp_path / "pint").rglob("*.pickle"))
    assert cached
    for f in cached:
        f.write_bytes(f.read_bytes()[:10])
    ureg = units.registry.__wrapped__()
    assert ureg.Quantity(60.0, "rpm").to("rev/s").magnitude == pytest.approx(1.0)
