"""The ``auvlog`` Typer application: one module per command group, imported only when one of
its commands runs or shows its help, so that ``auvlog --help`` loads neither numpy nor numba
nor scipy (0.1 s of CPU instead of 2 s)."""

from __future__ import annotations

import functools
import importlib
from collections.abc import Callable
from typing import Any

import typer
from typer.core import TyperCommand, TyperGroup

from auvlog_cli.helpfmt import Group, root

# command -> (module that registers it, the first paragraph of its help, shown by
# `auvlog --help` without importing the module; a test checks both agree)
COMMANDS: dict[str, tuple[str, str]] = {
    "ingest": ("ingest",
               "Turn a field log into the canonical, unit-checked table with a quality report."),
    "info": ("ingest",
               "Describe a log: MCAP topics, types, counts and rates; ArduPilot message types "
               "with counts, rates, fields and units, firmware; a table's channels, units, "
               "duration, start time, gaps and quality."),
    "plot": ("plot",
               "Plot channels of a log against time, one panel each (a quick look, like "
               "mavgraph)."),
    "dump": ("dump",
               "Dump every message of a log as tables, one per message type or topic (like "
               "mavlogdump or ulog2csv); fields flattened, arrays as name[k]."),
    "replay": ("replay",
               "Replay the TD (29-32) and gain (43) observers, smooth the thrust loss, fit "
               "misalignment."),
    "fit": ("fit",
               "Identify thruster constants from tank tests and lake logs."),
    "simulate": ("sim",
               "Run one controller on a scenario and write the time series (SI, units in the "
               "file)."),
    "itae": ("sim",
               "Print ITAE (eq. 54: integral of t |e| dt) of speed, yaw, pitch and depth."),
    "compare": ("sim",
               "The paper's comparison (Tables 3-6): SMC without uncertainty, then SMC, S-plane "
               "and SMC with the dual observer under uncertainty; prints ITAE of u, psi, theta, "
               "z, or the time a run lost control."),
    "report": ("report",
               "Write the post-mission report of LOG and print its path."),
    "export": ("export",
               "Export a table as CSV or JSON-encoded MCAP, with Foxglove and PlotJuggler "
               "layouts."),
    "synth": ("synth",
               "Simulate the paper's field tests and a bollard test on a vehicle whose thrusters "
               "differ from the nominal, and write them as foreign logs (CSV, MCAP, tank CSV) "
               "with their truth; or, with --draws, fresh draws of the robustness harness. The "
               "sample set is committed together at the end, each draw folder as a whole: an "
               "error or an interrupt writes none."),
    "catalog": ("fleet",
               "The mission catalogue (DuckDB): add logs, list, show."),
    "batch": ("fleet",
               "Run ingest, replay, fit or report over catalogued missions on Dask, one task per "
               "mission."),
    "fleet": ("fleet",
               "Across missions: thruster trends and change detection."),
    "campaign": ("fleet",
               "Monte Carlo over misalignment, thrust loss, thruster constants and sensor noise: "
               "ITAE distributions per controller and axis, recorded in the catalogue, with an "
               "HTML summary."),
}
EXTENSIONS = {"fit": ("fit_thruster",)}  # modules adding subcommands to a module's group
COMPILING = "compiling numba kernels (once; later runs load them from the cache) ..."


@functools.cache
def load_group(module: str) -> TyperGroup:
    """The commands registered by ``auvlog_cli.<module>`` (and its extensions)."""
    sub = typer.Typer(rich_markup_mode=None)
    for name in (module, *EXTENSIONS.get(module, ())):
        importlib.import_module(f"auvlog_cli.{name}").register(sub)
    group = typer.main.get_group(sub)
    _prepare(group)
    return group


def first_paragraph(text: str | None) -> str:
    """The first paragraph of a help text, on one line: what a command list shows."""
    return " ".join((text or "").split("\n\n")[0].split())


def _prepare(cmd: Any) -> None:
    """Make every command list its subcommands with their whole first paragraph (not cut at
    "eq."), and say so on stderr when numba compiles (a cold cache)."""
    for sub in getattr(cmd, "commands", {}).values():
        sub.short_help = sub.short_help or first_paragraph(sub.help)
        _prepare(sub)
    if cmd.callback is not None and not hasattr(cmd, "commands"):
        cmd.callback = _with_notice(cmd.callback)


def _with_notice(callback: Callable[..., Any]) -> Callable[..., Any]:
    @functools.wraps(callback)
    def run(*args: Any, **kwargs: Any) -> Any:
        from auvlog.jit import on_first_compile

        with on_first_compile(lambda: typer.echo(COMPILING, err=True)):
            return callback(*args, **kwargs)

    return run


class LazyGroup(Group):
    """The root group (plain help, workflow order, one-line usage errors): its commands are
    imported on first use; ``--help`` lists them from :data:`COMMANDS`."""

    listing = False

    def list_commands(self, ctx: typer.Context) -> list[str]:
        return [*COMMANDS, *(n for n in super().list_commands(ctx) if n not in COMMANDS)]

    def get_command(self, ctx: typer.Context, name: str) -> Any:
        if name not in COMMANDS:  # registered by a module but not listed: found, not shown
            found = (load_group(m).commands.get(name) for m in dict.fromkeys(
                m for m, _ in COMMANDS.values()))
            return next((c for c in found if c is not None), None)
        module, text = COMMANDS[name]
        if self.listing:
            return TyperCommand(name, help=text, short_help=text)
        return load_group(module).get_command(ctx, name)

    def format_help(self, ctx: typer.Context, formatter: Any) -> None:
        self.listing = True
        try:
            super().format_help(ctx, formatter)
        finally:
            self.listing = False


app = typer.Typer(
    name="auvlog",
    cls=LazyGroup,
    no_args_is_help=True,
    pretty_exceptions_enable=False,
)
app.callback()(root)


def main() -> None:
    """Console-script entry point."""
    app()


if __name__ == "__main__":
    main()
