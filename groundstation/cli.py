"""The ``groundstation`` command line.

Each sub-command lives in its own module under ``groundstation.commands`` and exposes
``NAME``, ``HELP``, ``add_arguments(parser)`` and ``run(args) -> int``; this file only finds them,
dispatches, and turns :class:`UserError` into a clear message and its exit code (no traceback).
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys
from collections.abc import Sequence

from . import __version__, commands
from .errors import UserError


def _command_modules(only: str | None = None) -> list:
    """The sub-command modules; with ``only`` (a command's name) just that one if it exists.

    Importing one command's module only keeps start-up fast where it matters (``estop`` must
    not wait for the planner and slicer to be imported)."""
    names = [i.name for i in sorted(pkgutil.iter_modules(commands.__path__), key=lambda i: i.name)
             if not i.name.startswith("_")]
    if only is not None and only.replace("-", "_") in names:
        names = [only.replace("-", "_")]
    return [importlib.import_module(f"{commands.__name__}.{name}") for name in names]


def _requested_command(argv: Sequence[str]) -> str | None:
    return next((a for a in argv if not a.startswith("-")), None)


def build_parser(argv: Sequence[str] | None = None) -> argparse.ArgumentParser:
    """The argument parser with every sub-command registered (or only the one in ``argv``)."""
    parser = argparse.ArgumentParser(
        prog="groundstation",
        description="Plan, slice, fly and record chunk-based aerial 3D prints.",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    only = _requested_command(argv) if argv is not None else None
    for module in _command_modules(only):
        p = sub.add_parser(module.NAME, help=module.HELP, description=module.HELP)
        module.add_arguments(p)
        p.set_defaults(_run=module.run)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``groundstation`` console script."""
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser(argv)
    args = parser.parse_args(argv)
    if not getattr(args, "_run", None):
        parser.print_help()
        return 2
    try:
        return int(args._run(args) or 0)
    except UserError as exc:
        print(f"error: {exc.message}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
