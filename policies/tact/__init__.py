"""The TACT policy (ACT with a tactile token) as a LeRobot plugin, registered as ``--policy.type=tact``.

Only the configuration is imported here (it registers the type); LeRobot's factory imports
``modeling_tact`` and ``processor_tact`` by name when a policy is built. The presets are
``configuration_tact.VARIANTS`` and ``configuration_tact.SIZES``.
"""

from .configuration_tact import TACTConfig as TACTConfig

__all__ = ["TACTConfig"]
