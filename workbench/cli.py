"""The ``workbench`` command: a thin dispatcher over the subcommand modules."""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from . import __version__
from .errors import WorkbenchError

#: Subcommand modules under ``workbench.commands``, in ``--help`` order.
COMMANDS = ("view", "rays", "simulate", "locate", "evaluate", "emulate", "record",
            "sensitivity", "calibrate")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="workbench",
        description="Ultrasonic 3D positioning with a single base station (Dijk et al. 2003).")
    parser.add_argument("--version", action="version", version=f"workbench {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMANDS:
        importlib.import_module(f".commands.{name}", __package__).register(sub)
    return parser


def parse(parser: argparse.ArgumentParser, argv: Sequence[str] | None) -> argparse.Namespace:
    """Parse ``argv``, letting options come before an optional positional.

    argparse matches a subcommand's positionals as one block, so in
    ``workbench locate SCENE --json REC.usig`` the optional ``REC.usig`` is
    matched (empty) with ``SCENE`` and then rejected as unrecognised. When the
    first parse leaves such words over, the subcommand's own parser parses its
    words again with :meth:`argparse.ArgumentParser.parse_intermixed_args`,
    which matches positionals wherever they stand; anything still unknown is
    an error as before.
    """
    words = list(sys.argv[1:] if argv is None else argv)
    args, extras = parser.parse_known_args(words)
    if not extras:
        return args
    command = getattr(args, "command", None)
    subparsers = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    sub = subparsers[0].choices.get(command) if subparsers and command else None
    if sub is None or command is None:
        parser.error(f"unrecognized arguments: {' '.join(extras)}")
    again = sub.parse_intermixed_args(words[words.index(command) + 1:])
    again.command = command
    return again


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parse(parser, argv)
    if not getattr(args, "func", None):
        parser.print_help(sys.stderr)
        return 2
    try:
        return int(args.func(args) or 0)
    except WorkbenchError as exc:
        print(f"workbench: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("workbench: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return 0


if __name__ == "__main__":
    sys.exit(main())
