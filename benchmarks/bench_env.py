"""Cost of one env step (0.1 s = 50 ticks) split into controller, physics and observation, per IK backend.

The env is stepped with the scripted reorientation operator at p = 0 (arms reaching, box contacts, admittance
active), so the numbers are those of a recording or an evaluation. Each tick is timed around
``controller.tick`` and ``mj_step`` separately (the same loop as ``KaleidoBoxEnv.step``); the observation
(head camera render + skin read) is timed once per step. Backends run in alternating rounds on the same
machine so noise hits both alike; the ratios printed are measured side by side.

    python benchmarks/bench_env.py              # 3 rounds x 30 steps per backend
    python benchmarks/bench_env.py --rounds 5 --steps 45
"""

from __future__ import annotations

import argparse
import statistics
import time

import gymnasium as gym
import mujoco
import numpy as np

import lerobot_tact  # noqa: F401
from lerobot_tact.teleop.scripted import ReorientOperator


def run(backend: str, steps: int, seed: int = 0) -> dict[str, float]:
    env = gym.make("lerobot_tact/KaleidoBoxReorient-v1", ik_backend=backend, max_episode_steps=10_000)
    base = env.unwrapped
    env.reset(seed=seed, options={"box_position": 0.0})
    op = ReorientOperator(base, np.random.default_rng(seed))
    op.reset()
    m, d, ctrl = base.model, base.data, base.controller
    t_ctrl = t_phys = t_obs = 0.0
    for k in range(steps):
        ctrl.set_action(op.act(0.1 * k))
        for _ in range(50):
            t0 = time.perf_counter()
            d.ctrl[:] = ctrl.tick(d)
            t1 = time.perf_counter()
            mujoco.mj_step(m, d)
            t2 = time.perf_counter()
            t_ctrl += t1 - t0
            t_phys += t2 - t1
        t3 = time.perf_counter()
        base._observation()
        t_obs += time.perf_counter() - t3
    env.close()
    n = 50 * steps
    return {"controller_us": 1e6 * t_ctrl / n, "physics_us": 1e6 * t_phys / n, "obs_ms": 1e3 * t_obs / steps}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--steps", type=int, default=30)
    args = ap.parse_args()
    res: dict[str, list[dict]] = {"fast": [], "mink": []}
    for r in range(args.rounds):
        for b in ("fast", "mink") if r % 2 == 0 else ("mink", "fast"):
            res[b].append(run(b, args.steps))
    med = {b: {k: statistics.median(x[k] for x in v) for k in v[0]} for b, v in res.items()}
    print(
        f"{'backend':8} {'controller/tick':>16} {'physics/tick':>13} {'ctrl/phys':>9}"
        f" {'obs/step':>9} {'env step':>9}"
    )
    for b, x in med.items():
        step_ms = 50 * (x["controller_us"] + x["physics_us"]) / 1e3 + x["obs_ms"]
        print(
            f"{b:8} {x['controller_us']:13.0f} us {x['physics_us']:10.0f} us"
            f" {x['controller_us'] / x['physics_us']:9.1f}"
            f" {x['obs_ms']:6.1f} ms {step_ms:6.1f} ms"
        )
    f, k = med["fast"], med["mink"]
    print(
        f"controller speed-up fast vs mink: {k['controller_us'] / f['controller_us']:.2f}x"
        " (same machine, alternating rounds)"
    )


if __name__ == "__main__":
    main()
