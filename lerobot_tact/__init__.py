"""lerobot_tact: TACT (humanoid whole-body contact manipulation, tactile modality) as a LeRobot plugin.

Importing this package is light: it registers the gym ids and imports neither LeRobot, nor MuJoCo, nor
torch, so ``lerobot_tact.controllers`` and ``lerobot_tact.envs`` work without loading LeRobot. The LeRobot
configs (``kaleido_box`` env, ``tact`` and ``replay`` policies) register their ``--env.type`` /
``--policy.type`` choices when their modules are imported: by :func:`register_lerobot_configs`, which the
plugin entry point ``lerobot_policy_tact`` (the module LeRobot imports) calls, or on first access of
``lerobot_tact.KaleidoBoxEnvConfig``, ``TACTConfig`` or ``ReplayConfig`` (each registers all three).
"""

from __future__ import annotations

import importlib

from lerobot_tact.envs.registration import register_envs

register_envs()

_LEROBOT_CONFIGS = {
    "KaleidoBoxEnvConfig": "lerobot_tact.envs.kaleido_box_config",
    "ReplayConfig": "lerobot_tact.policies.replay.configuration_replay",
    "TACTConfig": "lerobot_tact.policies.tact.configuration_tact",
}
"""Config class -> its module (importing it registers the config with LeRobot)."""


def register_lerobot_configs() -> None:
    """Register the ``kaleido_box`` env config and the ``tact`` and ``replay`` policy configs with LeRobot.

    Imports their modules (and so LeRobot); idempotent. The ``tact`` policy package also registers its
    processor step, which saved pipelines name.
    """
    for module in _LEROBOT_CONFIGS.values():
        importlib.import_module(module)


def __getattr__(name: str):
    """``KaleidoBoxEnvConfig``, ``ReplayConfig``, ``TACTConfig``: imported (and registered) on first use."""
    if name not in _LEROBOT_CONFIGS:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    register_lerobot_configs()
    value = getattr(importlib.import_module(_LEROBOT_CONFIGS[name]), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *_LEROBOT_CONFIGS})


__all__ = ["KaleidoBoxEnvConfig", "ReplayConfig", "TACTConfig", "register_envs", "register_lerobot_configs"]
__version__ = "0.1.0"
