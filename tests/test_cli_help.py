"""``--help`` of every command renders as written: brackets survive, conventional metavars,
no types on flags, whole sentences, workflow order; ``--version``; shell completion."""

from __future__ import annotations

import re

import pytest
import typer.main
from conftest import stderr_lines
from typer.testing import CliRunner

from auvlog import __version__
from auvlog_cli.app import app
from auvlog_cli.helpfmt import Command, Group

runner = CliRunner()
ROOT = typer.main.get_command(app)


def _commands(group=ROOT, path=()):
    for name, cmd in group.commands.items():
        yield (*path, name), cmd
        if hasattr(cmd, "commands"):
            yield from _commands(cmd, (*path, name))


COMMANDS = dict(_commands())


def _help(*path: str) -> str:
    res = runner.invoke(app, [*path, "--help"], env={"COLUMNS": "100"})
    assert res.exit_code == 0, res.output
    return res.stdout


def test_every_command_uses_the_help_conventions():
    assert isinstance(ROOT, Group)
    for path, cmd in COMMANDS.items():
        assert isinstance(cmd, Group if hasattr(cmd, "commands") else Command), (
            f"register {path} with cls=Command (groups: cls=Group) from auvlog_cli.helpfmt")


@pytest.mark.parametrize("path", [(), *COMMANDS], ids=lambda p: " ".join(p) or "auvlog")
def test_help_renders_conventionally(path):
    text = _help(*path)
    assert not re.search(r"<(bool|path|str|float|int|text)>", text), text
    usage = text.splitlines()[0]
    assert usage.startswith("Usage: auvlog") and "{" not in usage, usage
    assert "╭" not in text  # no Rich boxes: plain text, rewrapped by paragraph


def test_bracketed_text_and_whole_sentences_survive():
    assert "u[m/s]" in " ".join(_help("ingest").split())
    export = _help("export")
    assert "--to csv|mcap" in export and "u[m/s]" in export
    replay = " ".join(_help("replay").split())
    assert "(simulator runs carry their truth)" in replay
    assert "Usage: auvlog replay [OPTIONS] LOG" in replay
    assert "--json print one JSON object" in replay  # a flag: no type
    assert "--max-gap FLOAT" in replay and "--only gain|td" in replay
    assert "--controller smc|ssc|smc-dob" in _help("simulate")
    assert "Usage: auvlog fit thruster [OPTIONS] LOGS..." in _help("fit", "thruster")
    top = " ".join(_help().split())
    assert "ITAE (eq. 54: integral of t |e| dt) of speed, yaw, pitch and depth." in top


def test_commands_are_listed_in_workflow_order():
    text = _help()
    listed = re.findall(r"^  (\S+)  ", text.split("Commands:")[1], flags=re.M)
    flow = ["ingest", "info", "replay", "fit", "simulate", "compare", "report", "export", "synth"]
    assert [n for n in listed if n in flow] == flow, listed


def test_version_and_completion():
    res = runner.invoke(app, ["--version"])
    assert res.exit_code == 0 and res.stdout.strip() == f"auvlog {__version__}"
    assert "--install-completion" in _help()
    res = runner.invoke(app, [], env={"_AUVLOG_COMPLETE": "complete_bash",
                                      "COMP_WORDS": "auvlog export x --to ", "COMP_CWORD": "4"},
                        prog_name="auvlog")
    assert res.stdout.split() == ["csv", "mcap"], res.output


def test_usage_errors_are_one_line_exit_2():
    for args, expected in [
        (["export", "x.parquet", "--to", "xlsx", "--out", "y"], "'xlsx' is not one of"),
        (["exprt"], "No such command 'exprt'"),
        (["replay"], "Missing argument 'LOG'"),
        (["fit", "thruster", "--bogus"], "No such option: --bogus"),
    ]:
        res = runner.invoke(app, args)
        assert res.exit_code == 2, (args, res.output)
        lines = stderr_lines(res.stderr)
        assert len(lines) == 1 and lines[0].startswith("error: ") and expected in lines[0], lines
