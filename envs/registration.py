"""Gymnasium ids of the box envs (``lerobot_tact/<Task>-v<N>``); registration is cheap and import-light."""

from __future__ import annotations

import gymnasium as gym

from lerobot_tact.errors import TactError

ENV_ENTRY_POINT = "lerobot_tact.envs.kaleido_box_env:KaleidoBoxEnv"
NAMESPACE = "lerobot_tact"

GYM_TASKS = {
    "KaleidoBoxReorient-v8": ("reorient", 300),
    "KaleidoBoxLift-v8": ("lift", 250),
    "KaleidoBoxCarry-v8": ("carry", 450),
    "KaleidoBagHug-v1": ("bag_hug", 300),
}
"""Gym task id -> (env task, default max_episode_steps at 10 Hz)."""

TASK_GYM_IDS = {task: name for name, (task, _) in GYM_TASKS.items()}
"""Env task -> its gym id (``reorient`` -> ``KaleidoBoxReorient-v8``), for defaults that name no version."""


def gym_id(task: str) -> str:
    """Full gym id of a task name (``KaleidoBoxReorient-v8`` -> ``lerobot_tact/KaleidoBoxReorient-v8``)."""
    name = task.split("/", 1)[-1]
    if name not in GYM_TASKS:
        raise TactError(f"unknown task {task!r}; valid: {', '.join(GYM_TASKS)}")
    return f"{NAMESPACE}/{name}"


def register_envs() -> None:
    """Register the gym ids (idempotent)."""
    for name, (task, steps) in GYM_TASKS.items():
        full = f"{NAMESPACE}/{name}"
        if full not in gym.registry:
            gym.register(full, entry_point=ENV_ENTRY_POINT, kwargs={"task": task}, max_episode_steps=steps)
