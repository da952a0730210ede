"""Cost of one env step (0.1 s = 50 ticks at 500 Hz): steps per second, real-time factor and the split.

The env is stepped with the scripted reorientation operator at p = 0 (arms reaching, box contacts, admittance
active), skin and head camera on, so the numbers are those of a recording or an evaluation. Each round runs
the same seeded episode twice per IK backend:

1. instrumented: the loop of ``KaleidoBoxEnv.step`` with ``controller.tick`` (and the IK solve inside it) and
   ``mj_step`` timed per tick, then the skin readout and the head camera render of the observation timed
   separately;
2. plain: ``env.step`` itself, timed per step.

The split is: controller, physics (``mj_step`` of the same scene and states: the bare physics), skin, render,
and the rest of ``env.step`` (Python: action checks, task evaluation, info) as the plain step minus the
instrumented parts. Real-time factor = 0.1 s / step time; for the bare physics, 0.1 s / (50 ``mj_step``).
Backends run in alternating rounds on the same machine so noise hits both alike; the ratios printed are
measured side by side.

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
from lerobot_tact.envs import names
from lerobot_tact.teleop.scripted import ReorientOperator

TICKS = 50
STEP_S = 0.1


def _episode(backend: str, seed: int):
    env = gym.make("lerobot_tact/KaleidoBoxReorient-v1", ik_backend=backend, max_episode_steps=10_000)
    env.reset(seed=seed, options={"box_position": 0.0})
    op = ReorientOperator(env.unwrapped, np.random.default_rng(seed))
    op.reset()
    return env, op


def run(backend: str, steps: int, seed: int = 0) -> dict[str, float]:
    """Per-step costs [ms] of one backend: controller, physics, skin, render, rest, and the plain step."""
    env, op = _episode(backend, seed)
    base = env.unwrapped
    m, d, ctrl = base.model, base.data, base.controller
    t_ctrl = t_phys = t_skin = t_render = 0.0
    t_ik = [0.0]
    solve = ctrl.ik.solve

    def timed_solve(*args, **kwargs):  # the IK's share of the controller tick
        t0 = time.perf_counter()
        out = solve(*args, **kwargs)
        t_ik[0] += time.perf_counter() - t0
        return out

    ctrl.ik.solve = timed_solve
    for k in range(steps):
        ctrl.set_action(op.act(STEP_S * k))
        for _ in range(TICKS):
            t0 = time.perf_counter()
            d.ctrl[:] = ctrl.tick(d)
            t1 = time.perf_counter()
            mujoco.mj_step(m, d)
            t2 = time.perf_counter()
            t_ctrl += t1 - t0
            t_phys += t2 - t1
        t3 = time.perf_counter()
        base.skin.read(d, base.tactile_mode)
        t4 = time.perf_counter()
        r = base._renderer(base.image_size)
        r.update_scene(d, names.HEAD_CAMERA, scene_option=base._head_option)
        r.render()
        t5 = time.perf_counter()
        t_skin += t4 - t3
        t_render += t5 - t4
        if k == 0:  # the first step (first render, the env checker's first-step checks) is not timed
            t_ctrl = t_phys = t_skin = t_render = t_ik[0] = 0.0
    env.close()

    env, op = _episode(backend, seed)  # the same episode through env.step itself
    t_step = 0.0
    for k in range(steps):
        action = op.act(STEP_S * k)
        t0 = time.perf_counter()
        env.step(action)
        if k > 0:
            t_step += time.perf_counter() - t0
    env.close()
    out = {
        "controller": t_ctrl,
        "physics": t_phys,
        "skin": t_skin,
        "render": t_render,
        "step": t_step,
        "ik": t_ik[0],
    }
    out = {k: 1e3 * v / (steps - 1) for k, v in out.items()}
    out["rest"] = out["step"] - sum(out[k] for k in ("controller", "physics", "skin", "render"))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--steps", type=int, default=30)
    args = ap.parse_args()
    if args.steps < 2:
        ap.error(f"--steps {args.steps}: at least 2 (the first step is not timed)")
    res: dict[str, list[dict]] = {"fast": [], "mink": []}
    for r in range(args.rounds):
        for b in ("fast", "mink") if r % 2 == 0 else ("mink", "fast"):
            res[b].append(run(b, args.steps))
    med = {b: {k: statistics.median(x[k] for x in v) for k in v[0]} for b, v in res.items()}
    print(f"median of {args.rounds} rounds x {args.steps} steps; per env step (0.1 s, {TICKS} ticks) [ms]:")
    cols = ("controller", "physics", "skin", "render", "rest", "step")
    print(f"{'backend':8}" + "".join(f" {c:>10}" for c in cols) + f" {'steps/s':>8} {'x real':>7}")
    for b, x in med.items():
        print(
            f"{b:8}"
            + "".join(f" {x[c]:10.2f}" for c in cols)
            + f" {1e3 / x['step']:8.1f} {STEP_S * 1e3 / x['step']:7.2f}"
        )
    f, k = med["fast"], med["mink"]
    print(
        f"per tick (fast): controller {1e3 * f['controller'] / TICKS:.0f} us (of which IK solve"
        f" {1e3 * f['ik'] / TICKS:.0f} us), mj_step {1e3 * f['physics'] / TICKS:.0f} us,"
        f" controller/physics {f['controller'] / f['physics']:.1f}"
    )
    print(
        f"bare physics of the same scene: {STEP_S * 1e3 / f['physics']:.1f}x real time; env step (fast):"
        f" {STEP_S * 1e3 / f['step']:.2f}x real time ({f['step'] / f['physics']:.1f}x the bare physics)"
    )
    print(
        f"controller speed-up fast vs mink: {k['controller'] / f['controller']:.2f}x"
        " (same machine, alternating rounds)"
    )


if __name__ == "__main__":
    main()
