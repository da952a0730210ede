"""Discovery shim: LeRobot imports installed distributions named `lerobot_policy_*` by that exact name."""

import lerobot_tact  # noqa: F401
