"""Discovery shim: LeRobot imports installed distributions named `lerobot_policy_*` by that exact name.

Importing it registers the gym ids and LeRobot's ``kaleido_box`` env and ``tact`` / ``replay`` policy configs.
"""

import lerobot_tact

lerobot_tact.register_lerobot_configs()
