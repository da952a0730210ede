"""The scripted episodes of every task follow their stored reference: a refactor must not change behaviour.

A change of behaviour is a new task version (``CHANGELOG.md``), with a new reference written by

    MUJOCO_GL=egl .venv/bin/python tests/envs/test_trajectory_reference.py --write

The reference (``tests/envs/data/scripted_<version>.npz``) holds, per task, the robot and box ``qpos``, the
operator's action and the touch channel of the first env steps (0.1 s each; ``CASES``) of one scripted
episode: through the reorientation's approach and first contact, and the lift's reach and close. The
comparison allows ``ATOL``: the same code on another CPU may round differently (numpy's BLAS picks its
kernels per CPU), which a refactor's check must not mistake for a change. On the machine that wrote the
reference a pure refactor reproduces it bit for bit (the assertion message gives the largest deviation).
"""

from __future__ import annotations

import pathlib
import sys

import gymnasium as gym
import numpy as np
import pytest

import lerobot_tact  # noqa: F401  (gym ids)
from lerobot_tact.envs.registration import TASK_GYM_IDS
from lerobot_tact.teleop.scripted import LiftOperator, ReorientOperator

DATA = pathlib.Path(__file__).parent / "data"
VERSION = TASK_GYM_IDS["reorient"].rsplit("-", 1)[1]
REFERENCE = DATA / f"scripted_{VERSION}.npz"
SEED = 10_000
ATOL = 1e-6  # [rad, m; kPa for touch] a BLAS-kernel rounding difference stays orders of magnitude below this
CASES = {
    # task: (operator, reset options, env steps: to the first touch and a little beyond)
    "reorient": (ReorientOperator, {"box_position": 0.0}, 45),
    "lift": (LiftOperator, {"box_position": 0.0, "box_width": 0.27}, 70),
    "carry": (LiftOperator, {"box_position": 0.02, "box_width": 0.44}, 70),
}


def scripted_trajectory(task: str) -> dict[str, np.ndarray]:
    """qpos (steps, nq), action (steps, 26) and touch (steps, 163) of the task's scripted episode."""
    operator_cls, options, steps = CASES[task]
    env = gym.make(f"lerobot_tact/{TASK_GYM_IDS[task]}", render_mode=None)
    try:
        base = env.unwrapped
        op = operator_cls(base, np.random.default_rng(SEED))
        obs, _ = env.reset(seed=SEED, options=options)
        op.reset()
        out = {"qpos": [], "action": [], "touch": []}
        for k in range(steps):
            action = op.act(0.1 * k, obs)
            obs, _, term, trunc, _ = env.step(action)
            out["qpos"].append(base.data.qpos.copy())
            out["action"].append(np.asarray(action, dtype=np.float64))
            out["touch"].append(np.asarray(obs["tactile"][: base.layout.n_cells], dtype=np.float64))
            assert not (term or trunc), f"{task}: the scripted episode ended at step {k}, before {steps}"
        return {k: np.stack(v) for k, v in out.items()}
    finally:
        env.close()


def _write() -> None:
    DATA.mkdir(exist_ok=True)
    arrays = {f"{task}/{k}": v for task in CASES for k, v in scripted_trajectory(task).items()}
    np.savez_compressed(REFERENCE, **arrays)
    print(f"wrote {REFERENCE} ({REFERENCE.stat().st_size} bytes)")


@pytest.fixture(scope="module")
def reference():
    if not REFERENCE.is_file():
        pytest.fail(
            f"no scripted reference for task version {VERSION} ({REFERENCE.name}): a new version needs "
            f"one, written by `python {pathlib.Path(__file__).relative_to(DATA.parents[1])} --write`"
        )
    with np.load(REFERENCE) as ref:
        return {k: ref[k] for k in ref.files}


@pytest.mark.parametrize("task", list(CASES))
def test_scripted_episode_follows_the_reference(task, reference):
    now = scripted_trajectory(task)
    for key, value in now.items():
        ref = reference[f"{task}/{key}"]
        assert value.shape == ref.shape, f"{task}/{key}: shape {value.shape}, reference {ref.shape}"
        err = np.abs(value - ref)
        step = int(np.argmax(err.max(axis=1)))
        assert err.max() <= ATOL, (
            f"{task}/{key} leaves the {VERSION} reference by {err.max():.3g} (first above {ATOL}: step "
            f"{int(np.argmax(err.max(axis=1) > ATOL))}, largest at step {step}): a change of behaviour is a "
            "new task version with a new reference (module docstring)"
        )
    if task == "reorient":
        moved = np.abs(np.diff(now["qpos"], axis=0)).max()
        assert moved > 1e-3, "the reference episode should move the robot"


def test_the_reference_episodes_reach_contact(reference):
    """The references cover touch: a refactor of the skin or the operators' touch phases is checked too."""
    for task in CASES:
        assert reference[f"{task}/touch"].max() > 0.05, f"{task}: no touch in the reference episode"


if __name__ == "__main__":
    if sys.argv[1:] == ["--write"]:
        _write()
    else:
        sys.exit(f"usage: python {sys.argv[0]} --write")
