"""The run options on the command line, derived from :data:`armservo.options.RUN_OPTIONS`:
their argparse definitions, the ``armservo run`` parser (the CLI's and a sweep's), the
parsed arguments as keywords of :func:`armservo.runner.run_scenario`, and the synopsis
the README shows.

Light to import (argparse only): :mod:`armservo.cli` builds its parser from it.
"""

from __future__ import annotations

import argparse

from armservo.options import COMPARE, RUN, RunOption, options_for, parse_gains

__all__ = ["UsageParser", "add_run_options", "build_run_parser", "run_options", "synopsis"]


class UsageParser(argparse.ArgumentParser):
    """An argument parser whose errors are one line, like the typed ones."""

    def error(self, message: str):  # noqa: D401
        where = "" if self.prog == "armservo" else f"{self.prog}: "
        self.exit(2, f"armservo: error: UsageError: {where}{message} (see {self.prog} "
                     "--help)\n")


def _add(p: argparse.ArgumentParser, o: RunOption) -> None:
    if o.type == "bool":
        p.add_argument(o.flag, action="store_true", help=o.help)
    elif o.type == "gains":
        p.add_argument(o.flag, action="append", default=None, metavar=o.metavar, help=o.help)
    else:
        kw: dict = {"default": o.default, "help": o.help}
        if o.type != "str":
            kw["type"] = float if o.type == "float" else int
        if o.choices is not None and o.parser_choices:
            kw["choices"] = o.choices
        p.add_argument(o.flag, **kw)


def add_run_options(p: argparse.ArgumentParser, command: str = COMPARE) -> None:
    """The options of ``command`` that say how a scenario runs (not where its folder goes).

    Parameters
    ----------
    p : argparse.ArgumentParser
        The subcommand's parser.
    command : str
        :data:`~armservo.options.RUN` (with ``--speed`` and ``--controller``) or
        :data:`~armservo.options.COMPARE`.
    """
    for o in options_for(command):
        _add(p, o)


def build_run_parser() -> argparse.ArgumentParser:
    """The parser of ``armservo run SCENARIO`` and its run options (no viewer, output or
    progress flags): what a sweep's runs are parsed with, as the command would be."""
    p = UsageParser(prog="armservo run", allow_abbrev=False)
    p.add_argument("scenario")
    add_run_options(p, RUN)
    return p


def run_options(args: argparse.Namespace) -> dict:
    """The keywords of :func:`~armservo.runner.run_scenario` of the options that ``run``
    and ``compare`` share, from parsed arguments.

    Raises
    ------
    ConfigError
        A ``--gain`` that is not ``NAME=numbers``.
    """
    from armservo.sim.sensor import SensorOptions

    out: dict = {}
    sensor: dict = {}
    for o in options_for(RUN, COMPARE):
        v = getattr(args, o.dest)
        if o.type == "bool":
            v = (not o.default) if v else o.default  # the switch turns the default over
        elif o.type == "gains":
            v = parse_gains(v)
        (sensor if o.sensor else out)[o.name] = v
    return {**out, "sensor": SensorOptions(**sensor)}


def _shown(action: argparse.Action, value: str | None) -> str:
    """``[--flag VALUE]`` (``...`` when repeatable), ``[--flag]``, or ``--flag VALUE``
    when required."""
    flag = action.option_strings[0]
    if action.nargs == 0:
        return f"[{flag}]"
    if value is None:
        value = ("|".join(map(str, action.choices)) if action.choices is not None
                 else action.metavar or action.dest.upper())
    more = " ..." if isinstance(action, argparse._AppendAction) else ""
    return f"{flag} {value}{more}" if action.required else f"[{flag} {value}{more}]"


def synopsis(parser: argparse.ArgumentParser, head: str, indent: int = 22,
             width: int = 90, skip: tuple = ()) -> list[str]:
    """The lines of a parser's synopsis: ``head``, its positionals, then ``[--flag VALUE]``
    for every option but ``--help`` and ``skip`` (flags), wrapped at ``width``."""
    from armservo.options import OPTION

    shown = {o.flag: "|".join(map(str, o.choices)) if o.choices else o.metavar
             for o in OPTION.values()}
    words = [a.metavar or a.dest.upper() for a in parser._actions if not a.option_strings]
    for a in parser._actions:
        if not a.option_strings or a.option_strings[0] in ("-h", *skip):
            continue
        words.append(_shown(a, shown.get(a.option_strings[0])))  # the table's words
    lines, line = [], head
    for w in words:
        if len(line) + 1 + len(w) > width:
            lines.append(line)
            line = " " * indent + w
        else:
            line += " " + w
    return [*lines, line]
