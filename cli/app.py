"""The ``auvlog`` Typer application: one module per command group, registered here."""

from __future__ import annotations

import typer

from auvlog_cli import fit, fit_thruster, fleet, ingest, replay, report, sim, synth

app = typer.Typer(
    name="auvlog",
    help="Post-trial analysis of AUV logs: ingest, replay observers, fit thrusters, simulate, report.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    add_completion=False,
)

# Each command group lives in its own module and registers its commands here.
for _module in (sim, fit, fit_thruster, ingest, synth, report, replay, fleet):
    _module.register(app)


def main() -> None:
    """Console-script entry point."""
    app()


if __name__ == "__main__":
    main()
