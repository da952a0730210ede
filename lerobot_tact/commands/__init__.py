"""Subcommands of ``lerobot-tact``: each module has ``add_parser(subparsers)`` and ``run(args)``.

See :mod:`lerobot_tact.cli`.
"""
