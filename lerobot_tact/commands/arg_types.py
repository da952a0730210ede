"""``argparse`` types shared by the ``lerobot-tact`` commands."""

from __future__ import annotations

import argparse


def float_list(text: str) -> list[float]:
    """An ``argparse`` type: comma-separated numbers (``-0.1,0,0.1``; empty items skipped) as floats.

    Raises:
        argparse.ArgumentTypeError: for an item that is not a number (argparse reports it as a usage error).
    """
    try:
        return [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers [m], got {text!r}") from None
