"""lerobot_tact: TACT (humanoid whole-body contact manipulation, tactile modality) as a LeRobot plugin.

Importing this package is light: it registers the ``tact`` and ``replay`` policy configs, the ``kaleido_box``
env config and the gym ids, and builds no MuJoCo model and no torch module.
"""

from lerobot_tact.envs.registration import register_envs

register_envs()

from lerobot_tact.envs.kaleido_box_config import KaleidoBoxEnvConfig  # noqa: E402
from lerobot_tact.policies.replay.configuration_replay import ReplayConfig  # noqa: E402
from lerobot_tact.policies.tact.configuration_tact import TACTConfig  # noqa: E402

__all__ = ["KaleidoBoxEnvConfig", "ReplayConfig", "TACTConfig", "register_envs"]
__version__ = "0.1.0"
