"""Cost of one env step (0.1 s of physics at 500 Hz): steps per second, real-time factor and the split.

The env is stepped with the scripted reorientation operator at p = 0 (arms reaching, box contacts, admittance
active), skin and head camera on, so the numbers are those of a recording or an evaluation. Configurations:
the paper's controller rate (500 Hz: one tick per physics step) with each IK backend, and the lower
``control_hz`` rates with the fast IK (each tick's targets held over 500 / ``control_hz`` physics steps). Each
round runs the same seeded episode twice per configuration:

1. instrumented: the loop of ``KaleidoBoxEnv.step`` with ``controller.tick`` (and the IK solve inside it) and
   each ``mj_step`` timed, then the skin readout and the head camera render of the observation timed
   separately;
2. plain: ``env.step`` itself, timed per step.

The split is: controller, physics (``mj_step`` of the same scene and states: the bare physics), skin, render,
and the rest of ``env.step`` (Python: action checks, task evaluation, info) as the plain step minus the
instrumented parts. Real-time factor = 0.1 s / step time; for the bare physics, 0.1 s / (50 ``mj_step``).
Physics plus render is the ceiling: the real-time factor a step would reach with a controller and skin that
cost nothing.
Configurations run in rotating order, round after round, on the same machine so noise hits all alike; the
ratios printed are measured side by side.

    python benchmarks/bench_env.py              # 3 rounds x 30 steps per configuration
    python benchmarks/bench_env.py --rounds 5 --steps 45 --rates 500,100
    python benchmarks/bench_env.py --rates 500 --tasks lift,bag_hug   # also those tasks (fast IK, 500 Hz)

``--tasks`` adds, at the first rate with the fast IK, each task with its scripted operator (the lift and the
bag hug from their reach to their grip within the first 60 steps) and prints each one's step against the
first of them, side by side.
"""

from __future__ import annotations

import argparse
import statistics
import time

import gymnasium as gym
import mujoco
import numpy as np

import lerobot_tact  # noqa: F401
from lerobot_tact.envs.registration import TASK_GYM_IDS, gym_id
from lerobot_tact.envs.timing import (
    ENV_DT,
    PHYSICS_DT,
    check_control_hz,
    physics_steps_per_tick,
    ticks_per_step,
)
from lerobot_tact.teleop.scripted import BagHugOperator, LiftOperator, ReorientOperator

OPERATORS = {"reorient": ReorientOperator, "lift": LiftOperator, "bag_hug": BagHugOperator}
"""Task -> the scripted operator that drives its episode."""

STEP_S = ENV_DT  # one env step [s]
PHYSICS_STEPS = round(ENV_DT / PHYSICS_DT)  # per env step (50)


def _episode(backend: str, control_hz: int, seed: int, task: str = "reorient"):
    env = gym.make(
        gym_id(TASK_GYM_IDS[task]),
        ik_backend=backend,
        control_hz=control_hz,
        max_episode_steps=10_000,
    )
    env.reset(seed=seed, options={"box_position": 0.0} | ({"box_width": 0.27} if task == "lift" else {}))
    op = OPERATORS[task](env.unwrapped, np.random.default_rng(seed))
    op.reset()
    return env, op


def run(backend: str, control_hz: int, steps: int, seed: int = 0, task: str = "reorient") -> dict[str, float]:
    """Per-step costs [ms] of one configuration: controller, physics, skin, render, rest, the plain step."""
    env, op = _episode(backend, control_hz, seed, task)
    base = env.unwrapped
    ticks, per_tick = ticks_per_step(control_hz), physics_steps_per_tick(control_hz)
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
        for _ in range(ticks):
            t0 = time.perf_counter()
            d.ctrl[:] = ctrl.tick(d)
            t1 = time.perf_counter()
            for _ in range(per_tick):
                mujoco.mj_step(m, d)
            t2 = time.perf_counter()
            t_ctrl += t1 - t0
            t_phys += t2 - t1
        t3 = time.perf_counter()
        base.skin.read(d, base.tactile_mode)
        t4 = time.perf_counter()
        base.render_head()
        t5 = time.perf_counter()
        t_skin += t4 - t3
        t_render += t5 - t4
        if k == 0:  # the first step (first render, the env checker's first-step checks) is not timed
            t_ctrl = t_phys = t_skin = t_render = t_ik[0] = 0.0
    env.close()

    env, op = _episode(backend, control_hz, seed, task)  # the same episode through env.step itself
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
    ap.add_argument("--rates", default="500,100,50", help="control_hz values; the first is the reference")
    ap.add_argument(
        "--tasks", default="", help=f"more tasks at the first rate, fast IK: {', '.join(OPERATORS)}"
    )
    args = ap.parse_args()
    if args.steps < 2:
        ap.error(f"--steps {args.steps}: at least 2 (the first step is not timed)")
    rates = [check_control_hz(int(r)) for r in args.rates.split(",")]
    tasks = [t for t in args.tasks.split(",") if t]
    for t in tasks:
        if t not in OPERATORS:
            ap.error(f"--tasks {t!r}: valid: {', '.join(OPERATORS)}")
    ref = ("fast", rates[0])
    configs = [ref, ("mink", rates[0])] + [("fast", r) for r in rates[1:]]
    task_configs = [("fast", rates[0], t) for t in tasks]
    res: dict[tuple, list[dict]] = {c: [] for c in configs + task_configs}
    order = list(res)
    for r in range(args.rounds):
        for c in order[r % len(order) :] + order[: r % len(order)]:
            res[c].append(run(*c[:2], args.steps, task=c[2] if len(c) > 2 else "reorient"))
    med = {c: {k: statistics.median(x[k] for x in v) for k in v[0]} for c, v in res.items()}
    by_task = {c[2]: med.pop(c) for c in task_configs}
    print(f"median of {args.rounds} rounds x {args.steps} steps; per env step (0.1 s) [ms]:")
    cols = ("controller", "physics", "skin", "render", "rest", "step")
    print(f"{'IK':5} {'Hz':>4}" + "".join(f" {c:>10}" for c in cols) + f" {'steps/s':>8} {'x real':>7}")
    for (b, hz), x in med.items():
        print(
            f"{b:5} {hz:4d}"
            + "".join(f" {x[c]:10.2f}" for c in cols)
            + f" {1e3 / x['step']:8.1f} {STEP_S * 1e3 / x['step']:7.2f}"
        )
    f, k = med[ref], med[("mink", rates[0])]
    ticks = ticks_per_step(rates[0])
    print(
        f"per tick (fast, {rates[0]} Hz): controller {1e3 * f['controller'] / ticks:.0f} us"
        f" (of which IK solve {1e3 * f['ik'] / ticks:.0f} us),"
        f" mj_step {1e3 * f['physics'] / PHYSICS_STEPS:.0f} us"
    )
    print(
        f"bare physics of the same scene: {STEP_S * 1e3 / f['physics']:.1f}x real time; env step (fast,"
        f" {rates[0]} Hz): {STEP_S * 1e3 / f['step']:.2f}x real time ({f['step'] / f['physics']:.1f}x the"
        " bare physics)"
    )
    print(
        f"controller speed-up fast vs mink at {rates[0]} Hz: {k['controller'] / f['controller']:.2f}x"
        " (same machine, rotating rounds)"
    )
    for (b, hz), x in med.items():  # what no controller work can beat on the CPU it runs on
        floor = x["physics"] + x["render"]
        print(
            f"{b} IK at {hz} Hz: physics + head render alone {floor:.2f} ms per step, at most"
            f" {STEP_S * 1e3 / floor:.1f}x real time with a free controller and skin"
        )
    for hz in rates[1:]:
        x = med[("fast", hz)]
        print(
            f"fast IK at {hz} Hz vs {rates[0]} Hz: controller"
            f" {f['controller'] / x['controller']:.2f}x cheaper,"
            f" env step {f['step'] / x['step']:.2f}x faster ({STEP_S * 1e3 / x['step']:.2f}x real time)"
        )
    if by_task:
        print(f"tasks (fast IK, {rates[0]} Hz), per env step [ms]:")
        print(f"{'task':9}" + "".join(f" {c:>10}" for c in cols) + f" {'x real':>7}")
        for t, x in by_task.items():
            print(f"{t:9}" + "".join(f" {x[c]:10.2f}" for c in cols) + f" {STEP_S * 1e3 / x['step']:7.2f}")
        first = tasks[0]
        for t in tasks[1:]:
            a, b = by_task[t], by_task[first]
            print(
                f"{t} vs {first}: env step {a['step'] / b['step']:.2f}x,"
                f" physics {a['physics'] / b['physics']:.2f}x,"
                f" skin {a['skin'] / b['skin']:.2f}x (same machine, rotating rounds)"
            )


if __name__ == "__main__":
    main()
