"""How ``auvlog --help`` looks: plain text as written, conventional metavars, workflow order.

Help is rendered without Rich markup (``[m/s]`` stays ``[m/s]``) and rewrapped by paragraph.
Arguments read ``LOG`` (``[LOG]`` when optional, ``LOGS...`` for several), options show a
metavar only when they take a value (``--out PATH``, ``--to csv|mcap``, ``--rate FLOAT``),
never for flags. A usage error (unknown option, bad choice, missing argument) is one line on
stderr with exit code 2, like every other error. Every command is registered with
``cls=Command``; groups use ``cls=Group``.
"""

from __future__ import annotations

import inspect
from typing import TYPE_CHECKING, Annotated, Any, get_args, get_origin

import typer
from typer._click.exceptions import NoArgsIsHelpError, UsageError
from typer.core import TyperArgument, TyperCommand, TyperGroup, TyperOption

from auvlog import __version__

if TYPE_CHECKING:  # typer vendors click
    from typer._click import Context, HelpFormatter

WORKFLOW = ("ingest", "info", "plot", "dump", "replay", "fit", "simulate", "itae", "compare",
            "report", "export", "synth")
"""Commands in the order of a post-trial workflow; any other command follows."""

_TYPE_NAMES = {int: "INT", float: "FLOAT", str: "TEXT"}


def _option_metavar(param: TyperOption) -> str:
    """``PATH``, ``FLOAT``, ``INT``, ``TEXT`` or the choices ``a|b``."""
    desc = param.type_descriptor
    if desc.is_choice:
        return "|".join(str(getattr(c, "value", c)) for c in desc.choices or ())
    if desc.is_path:
        return "PATH"
    ann = desc.annotation
    if get_origin(ann) is list:
        (ann,) = get_args(ann)
    return _TYPE_NAMES.get(ann, getattr(ann, "__name__", str(ann)).upper())


class OneLineUsageError(UsageError):
    """A usage error shown as ``error: ... (try 'auvlog CMD --help')``, one line."""

    def show(self, file: Any = None) -> None:
        hint = f" (try '{self.ctx.command_path} --help')" if self.ctx else ""
        typer.echo(f"error: {self.format_message()}{hint}", err=True)


def _one_line(err: UsageError) -> UsageError:
    if isinstance(err, NoArgsIsHelpError | OneLineUsageError):
        return err
    return OneLineUsageError(err.format_message(), err.ctx)


def first_paragraph(text: str | None) -> str:
    """The first paragraph of a docstring, on one line."""
    return " ".join(inspect.cleandoc(text or "").split("\n\n")[0].split())


class Command(TyperCommand):
    """A command whose help follows the conventions of the module docstring."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs["rich_markup_mode"] = None
        super().__init__(*args, **kwargs)
        for p in self.params:
            if isinstance(p, TyperArgument) and p.metavar is None:
                p.metavar = (p.name or "").upper() + ("..." if p.nargs != 1 else "")
            elif isinstance(p, TyperOption) and p.metavar is None and not (p.is_flag or p.count):
                p.metavar = _option_metavar(p)

    def make_context(self, info_name: str | None, args: list[str], parent: Context | None = None,
                     **extra: Any) -> Context:
        """Parse ``args``; a usage error becomes one line."""
        try:
            return super().make_context(info_name, args, parent, **extra)
        except UsageError as err:
            raise _one_line(err) from None

    def collect_usage_pieces(self, ctx: Context) -> list[str]:
        """``[OPTIONS] LOG [MORE]...`` without braces."""
        pieces = [self.options_metavar] if self.options_metavar else []
        for p in self.get_params(ctx):
            if isinstance(p, TyperArgument):
                pieces.append(p.metavar if p.required else f"[{p.metavar}]")
        return pieces

    def format_options(self, ctx: Context, formatter: HelpFormatter) -> None:
        """Arguments by their metavar, then options (flags without a type)."""
        args, opts = [], []
        for p in self.get_params(ctx):
            record = p.get_help_record(ctx)
            if record is None:
                continue
            if isinstance(p, TyperArgument):
                args.append((str(p.metavar), record[1]))
            else:
                opts.append(record)
        for title, rows in (("Arguments", args), ("Options", opts)):
            if rows:
                with formatter.section(title):
                    formatter.write_dl(rows)

    def get_short_help_str(self, limit: int = 45) -> str:
        """The whole first paragraph (the listing wraps it), not a cut at the first period."""
        return self.short_help or first_paragraph(self.help)


class Group(TyperGroup):
    """A command group listed in workflow order, with plain help."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs["rich_markup_mode"] = None
        super().__init__(*args, **kwargs)

    def make_context(self, info_name: str | None, args: list[str], parent: Context | None = None,
                     **extra: Any) -> Context:
        """Parse ``args``; a usage error becomes one line."""
        try:
            return super().make_context(info_name, args, parent, **extra)
        except UsageError as err:
            raise _one_line(err) from None

    def resolve_command(self, ctx: Context, args: list[str]) -> Any:
        """Find the subcommand; an unknown one is a one-line error."""
        try:
            return super().resolve_command(ctx, args)
        except UsageError as err:
            raise _one_line(err) from None

    def list_commands(self, ctx: Context) -> list[str]:
        """Known commands in :data:`WORKFLOW` order, then the rest as registered."""
        known = [n for n in WORKFLOW if n in self.commands]
        return known + [n for n in self.commands if n not in WORKFLOW]

    def get_short_help_str(self, limit: int = 45) -> str:
        """The whole first paragraph of the group's help."""
        return self.short_help or first_paragraph(self.help)


def _print_version(value: bool) -> None:
    if value:
        typer.echo(f"auvlog {__version__}")
        raise typer.Exit()


def root(
    version: Annotated[bool, typer.Option(
        "--version", callback=_print_version, is_eager=True,
        help="Print the auvlog version and exit.")] = False,
) -> None:
    """Post-trial analysis of AUV logs: ingest, replay observers, fit thrusters, simulate,
    report."""
