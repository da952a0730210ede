"""The ``argparse`` types of the ``lerobot-tact`` commands."""

import argparse

import pytest

from lerobot_tact.cli import build_parser
from lerobot_tact.commands.arg_types import float_list


def test_float_list_parses_comma_separated_numbers_and_names_a_bad_one():
    assert float_list("-0.1,0, 0.1,") == [-0.1, 0.0, 0.1]
    assert float_list("") == []
    with pytest.raises(
        argparse.ArgumentTypeError, match=r"expected comma-separated numbers \[m\], got 'a,1'"
    ):
        float_list("a,1")
    args = build_parser().parse_args(["demo", "--train-positions=-0.1,0,0.1", "--eval-positions=0.05"])
    assert (args.train_positions, args.eval_positions) == ([-0.1, 0.0, 0.1], [0.05])
    args = build_parser().parse_args(["record", "--repo-id=local/x", "--box-widths=0.21,0.27"])
    assert (args.box_widths, args.positions) == ([0.21, 0.27], [-0.1, 0.0, 0.1])
