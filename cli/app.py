"""The ``auvlog`` Typer application: one module per command group, registered here."""

from __future__ import annotations

import typer

from auvlog_cli import dump, export, fit, fit_thruster, fleet, ingest, plot, replay, report, sim, synth
from auvlog_cli.helpfmt import Group, root

app = typer.Typer(
    name="auvlog",
    cls=Group,
    no_args_is_help=True,
    pretty_exceptions_enable=False,
)
app.callback()(root)

# Each command group lives in its own module and registers its commands here.
for _module in (sim, fit, fit_thruster, ingest, synth, report, replay, export, plot, dump, fleet):
    _module.register(app)


def main() -> None:
    """Console-script entry point."""
    app()


if __name__ == "__main__":
    main()
