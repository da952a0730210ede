"""Closed-loop evaluation of a policy checkpoint in the box envs, one trial at a time, in this process.

``lerobot-eval`` evaluates seeds; the paper's study evaluates fixed box positions under named conditions,
trial by trial, so that a study can be resumed and parallelised per trial. This module runs the same per-step
pipeline as ``lerobot-eval`` (``preprocess_observation`` -> policy preprocessor -> ``select_action`` ->
postprocessor -> ``env.step``) with LeRobot's own loaders, for one env and one trial at a time.
"""

from __future__ import annotations

import dataclasses
import pathlib
import time
from typing import Any

import gymnasium as gym
import numpy as np
import torch

from lerobot_tact.envs.registration import NAMESPACE, TASK_GYM_IDS, register_envs
from lerobot_tact.errors import TactError


@dataclasses.dataclass(frozen=True)
class LoadedPolicy:
    """A policy with its pre/post-processors, ready for ``select_action``."""

    policy: Any
    preprocessor: Any
    postprocessor: Any
    path: pathlib.Path


def load_policy(path: str | pathlib.Path, device: str = "cpu") -> LoadedPolicy:
    """Load a checkpoint folder (``config.json``, weights, processors) with LeRobot's factory.

    Args:
        path: a ``pretrained_model`` folder written by ``lerobot-train`` or ``lerobot-tact build-replay``.
        device: torch device for the policy and the preprocessor.
    """
    from lerobot.configs.policies import PreTrainedConfig
    from lerobot.policies.factory import get_policy_class, make_pre_post_processors

    from lerobot_tact import register_lerobot_configs

    register_lerobot_configs()  # the tact / replay configs the checkpoint's config.json names

    path = pathlib.Path(path)
    if not (path / "config.json").is_file():
        raise TactError(f"{path} is not a policy checkpoint folder (no config.json)")
    cfg = PreTrainedConfig.from_pretrained(path)
    cfg.device = device
    cfg.pretrained_path = path
    policy = get_policy_class(cfg.type).from_pretrained(path, config=cfg)
    policy.to(device).eval()
    pre, post = make_pre_post_processors(
        cfg, pretrained_path=str(path), preprocessor_overrides={"device_processor": {"device": device}}
    )
    return LoadedPolicy(policy, pre, post, path)


def make_env(task: str = TASK_GYM_IDS["reorient"], max_episode_steps: int = 120, **kwargs) -> gym.Env:
    """The gym env ``lerobot_tact/<task>`` with a ``TimeLimit`` of ``max_episode_steps``."""
    register_envs()
    return gym.make(f"{NAMESPACE}/{task}", max_episode_steps=max_episode_steps, **kwargs)


def run_trial(
    env: gym.Env,
    loaded: LoadedPolicy,
    seed: int,
    options: dict | None = None,
    frames: list | None = None,
    on_step=None,
) -> dict:
    """One closed-loop episode; returns its outcome.

    Args:
        env: from :func:`make_env`.
        loaded: from :func:`load_policy`.
        seed: env reset seed (and the Replay policy's episode choice).
        options: env reset options (``box_position``, ``texture``, ``size_scale``, ``admittance`` ...).
        frames: if given, ``env.render()`` frames are appended to it (for a video).
        on_step: if given, called as ``on_step(obs, info)`` after every env step.

    Returns:
        ``success``, ``fall``, ``failure_reason`` ("" on success, "timeout" when truncated), ``steps``,
        ``duration_s`` (wall time) and the final ``box_tilt`` [deg] when the task reports it.
    """
    from lerobot.envs.utils import preprocess_observation

    from lerobot_tact.policies.replay.modeling_replay import ReplayPolicy

    policy = loaded.policy
    policy.reset()
    if isinstance(policy, ReplayPolicy):
        policy.seed(seed)
    t0 = time.perf_counter()
    obs, info = env.reset(seed=seed, options=options)
    task = env.unwrapped.task_description
    success = fall = False
    reason = "timeout"
    steps = 0
    last_info: dict = {}
    while True:
        if frames is not None:
            frames.append(env.render())
        batch = preprocess_observation(_batched(obs))
        batch["task"] = [task]
        batch = loaded.preprocessor(batch)
        with torch.inference_mode():
            action = loaded.policy.select_action(batch)
        action = loaded.postprocessor(action)
        obs, _, terminated, truncated, last_info = env.step(action.to("cpu").numpy()[0])
        steps += 1
        if on_step is not None:
            on_step(obs, last_info)
        if terminated or truncated:
            success = bool(last_info.get("is_success", False))
            fall = bool(last_info.get("fall", False))
            if terminated:
                reason = "" if success else str(last_info.get("failure_reason", "failed"))
            break
    if frames is not None:
        frames.append(env.render())
    out = {
        "success": success,
        "fall": fall,
        "failure_reason": "" if success else reason,
        "steps": steps,
        "duration_s": round(time.perf_counter() - t0, 3),
    }
    if "box_tilt" in last_info:
        out["box_tilt"] = round(float(last_info["box_tilt"]), 2)
    return out


def _batched(obs: dict) -> dict:
    """Add the leading batch axis a vector env gives (``preprocess_observation`` expects it for state)."""
    out = {}
    for k, v in obs.items():
        out[k] = _batched(v) if isinstance(v, dict) else np.asarray(v)[None]
    return out
