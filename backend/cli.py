"""The ``deixis`` command. Each subcommand lives in its own module in ``backend/commands``.

A command module defines ``NAME`` (the subcommand), ``HELP`` (one line), ``add_arguments(parser)``
and ``run(args) -> int`` (the exit status). Bad input exits with status 2 and a one-line reason.
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys
from collections.abc import Sequence
from types import ModuleType

from backend import commands

USAGE_ERROR = 2


class CommandError(Exception):
    """A user-facing error: printed as one line, exit status 2."""


def _command_modules() -> list[ModuleType]:
    modules = []
    for info in sorted(pkgutil.iter_modules(commands.__path__), key=lambda i: i.name):
        if not info.name.startswith("_"):
            modules.append(importlib.import_module(f"{commands.__name__}.{info.name}"))
    return modules


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every discovered subcommand."""
    parser = argparse.ArgumentParser(
        prog="deixis",
        description="Identify objects from symbolic descriptions (Baisero et al.), "
        "collect the human data that teaches the model, and watch a simulated PR2 grasp them.",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for module in _command_modules():
        command = sub.add_parser(module.NAME, help=module.HELP, description=module.HELP)
        module.add_arguments(command)
        command.set_defaults(_run=module.run)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``deixis`` console script."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args._run(args))
    except CommandError as exc:
        print(f"deixis {args.command}: {exc}", file=sys.stderr)
        return USAGE_ERROR
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    # Run through the imported module so `python -m backend.cli` and the `deixis` script share
    # one CommandError class (under -m this file is also loaded as __main__).
    from backend.cli import main as _main

    sys.exit(_main())
