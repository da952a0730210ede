"""The ``lerobot-tact`` command line: one subcommand per module of :mod:`lerobot_tact.commands`.

Each command module defines ``add_parser(subparsers)``, which adds its subparser and arguments, and
``run(args) -> int``. Add a command by writing its module and listing it in ``COMMANDS``. Command modules
import their heavy dependencies (MuJoCo, torch, matplotlib) inside ``run`` so ``lerobot-tact --help`` stays
fast.
"""

from __future__ import annotations

import argparse
import importlib
import sys

COMMANDS = (
    "demo",
    "skin_demo",
    "record",
    "teleop",
    "tracker_replay",
    "build_replay",
    "reproduce",
    "viz",
    "skin_stats",
    "fetch_weights",
)
"""Subcommand names, each the name of a module in :mod:`lerobot_tact.commands`."""


def build_parser() -> argparse.ArgumentParser:
    """The top-level parser with every registered subcommand."""
    parser = argparse.ArgumentParser(
        prog="lerobot-tact",
        description="TACT humanoid whole-body contact manipulation in MuJoCo, as a LeRobot plugin.",
    )
    subparsers = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name in COMMANDS:
        module = importlib.import_module(f"lerobot_tact.commands.{name}")
        sub = module.add_parser(subparsers)
        sub.set_defaults(_run=module.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Parse ``argv`` (default: ``sys.argv[1:]``) and run the chosen subcommand; returns its exit status."""
    from lerobot_tact.errors import TactError

    args = build_parser().parse_args(argv)
    try:
        return int(args._run(args) or 0)
    except TactError as e:  # bad input or setup: one line, no traceback
        print(f"lerobot-tact {args.command}: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
