"""The Replay baseline of the paper as a LeRobot policy, registered as ``--policy.type=replay``.

It replays one demonstration's recorded actions open loop, picked at random at every episode start. It is
built from a dataset (nothing to train) with ``lerobot-tact build-replay`` and evaluated like any checkpoint:
``lerobot-eval --policy.path=<dir> --env.type=kaleido_box``.
"""

from .configuration_replay import ReplayConfig as ReplayConfig

__all__ = ["ReplayConfig"]
