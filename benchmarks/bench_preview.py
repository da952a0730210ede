"""Cost of the walking layer, measured side by side in one run.

    .venv/bin/python benchmarks/bench_preview.py [--repeats 5] [--ticks 2000]

Rows: the preview gain computation (cold cache: DARE + the 1000 preview gains by doubling; the per-sample
recurrence loop for comparison), then per call of the per-tick pieces: the preview sum alone (one
``f @ window`` dot product with N = 1000, the reference row), ``PreviewController.update``,
``FootstepPlanner.zmp_reference`` (a slice of the cached grid) and its rebuild after a queue change, and
``WalkingController.update`` standing and walking (a 2 m walk_to, so swings, phase changes and popped steps
are all in the average; its worst tick too, which includes the reference rebuilds; and with the lazily built
diagnostics read every tick). Repeats are
interleaved and the median of the rounds is reported in microseconds of this process's CPU time (robust to
other load on the machine), as a ratio to the dot-product row, and as a share of the whole-body controller's
~200 us budget per 2 ms tick.

BLAS threads: on a busy 2-core machine scipy's DARE takes ~30 ms instead of ~0.5 ms when OpenBLAS may spawn
threads; this script pins them to one (``OPENBLAS_NUM_THREADS=1``, set before numpy is imported) unless the
variable is already set.
"""

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import platform  # noqa: E402
import statistics  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from lerobot_tact.controllers.footstep_planner import FootstepParams, FootstepPlanner  # noqa: E402
from lerobot_tact.controllers.preview_control import (  # noqa: E402
    PreviewController,
    PreviewControlParams,
    closed_loop_markov,
    preview_gains,
)
from lerobot_tact.controllers.walking_controller import WalkingController, WalkingControllerParams  # noqa: E402

H = 0.8
DT = 0.002
MASS = 75.0
BUDGET_US = 200.0
FEET = {"left": ((0.0, 0.105), 0.0), "right": ((0.0, -0.105), 0.0)}
STAND = {
    "left": np.array([0, 0, MASS * 9.81 / 2, 0, 0, 0.0]),
    "right": np.array([0, 0, MASS * 9.81 / 2, 0, 0, 0.0]),
}


def gains_cold() -> float:
    preview_gains.cache_clear()
    t0 = time.process_time()
    preview_gains(PreviewControlParams(com_height=H, dt=DT))
    return (time.process_time() - t0) * 1e6


def gains_doubling() -> float:
    """The 1000 preview gains alone (closed-loop Markov parameters by doubling), no DARE."""
    g = preview_gains(PreviewControlParams(com_height=H, dt=DT))
    t0 = time.process_time()
    ac = g.A - np.outer(g.B, g.K)
    closed_loop_markov(ac, g.B, g.f.size) @ g.C
    return (time.process_time() - t0) * 1e6


def gains_loop() -> float:
    """The same gains by the plain per-sample recurrence (what the doubling replaces)."""
    g = preview_gains(PreviewControlParams(com_height=H, dt=DT))
    t0 = time.process_time()
    ac = g.A - np.outer(g.B, g.K)
    m = 1.0 / (1e-8 + g.B @ g.P @ g.B)
    v, f = g.B.copy(), np.empty(g.f.size)
    for i in range(g.f.size):
        f[i] = m * (g.C @ v)
        v = ac @ v
    return (time.process_time() - t0) * 1e6


def per_call(fn, n: int) -> float:
    t0 = time.process_time()
    for _ in range(n):
        fn()
    return (time.process_time() - t0) / n * 1e6


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--ticks", type=int, default=2000)
    args = ap.parse_args()
    n = args.ticks

    pc = PreviewController(PreviewControlParams(com_height=H, dt=DT))
    f = pc.gains.f.copy()
    window = np.zeros((f.size, 2))
    planner = FootstepPlanner(FootstepParams(), FEET)
    planner.walk_to(2.0, 0.0, 0.0, t_now=0.0)
    planner.zmp_reference(0.0, 1001, DT)

    def rebuild():
        planner.invalidate_cache()  # what a queue change does
        planner.zmp_reference(0.0, 1001, DT)

    standing = WalkingController(WalkingControllerParams(mass=MASS), H, FEET, DT)
    com = np.array([0.0, 0.0, H])
    k_stand = [0]

    def stand_tick():
        standing.update(k_stand[0] * DT, com, np.zeros(3), STAND, DT)
        k_stand[0] += 1

    worst = [0.0]

    def walk_round(read_diagnostics: bool = False) -> float:
        wc = WalkingController(WalkingControllerParams(mass=MASS), H, FEET, DT)
        wc.walk_to(2.0, 0.0, 0.0, t_now=0.0)
        c, v = np.array([0.0, 0.0, H]), np.zeros(3)
        n_walk = int(16.0 / DT)  # the whole 2 m walk (15 steps from t = 1 s)
        ticks = np.empty(n_walk)
        clock = time.process_time
        for k in range(n_walk):
            t0 = clock()
            out = wc.update(k * DT, c, v, STAND, DT)
            if read_diagnostics:
                out.diagnostics  # noqa: B018
            ticks[k] = clock() - t0
            c = out.com
        worst[0] = float(np.sort(ticks)[-5] * 1e6)  # 5th worst: robust to a scheduler hiccup
        return float(ticks.mean() * 1e6)

    rows = {
        "preview gains, cold (DARE + 1000 gains by doubling) [us]": lambda: gains_cold(),
        "preview gains: the 1000 gains alone by doubling [us]": lambda: gains_doubling(),
        "preview gains: the 1000 gains alone by a per-sample loop [us]": lambda: gains_loop(),
        "preview sum f @ window (N=1000), the reference row": lambda: per_call(lambda: f @ window, n),
        "PreviewController.update": lambda: per_call(lambda: pc.update(window), n),
        "FootstepPlanner.zmp_reference slice (n=1001)": lambda: per_call(
            lambda: planner.zmp_reference(1.0, 1001, DT), n
        ),
        "FootstepPlanner.zmp_reference rebuild after a queue change": lambda: per_call(rebuild, 50),
        "WalkingController.update, standing": lambda: per_call(stand_tick, n),
        "WalkingController.update, walking (2 m walk_to average)": walk_round,
        "WalkingController.update, walking: 5th worst of 8000 ticks": lambda: worst[0],
        "WalkingController.update + reading .diagnostics, walking": lambda: walk_round(True),
    }
    results: dict[str, list[float]] = {name: [] for name in rows}
    for _ in range(args.repeats):
        for name, fn in rows.items():
            results[name].append(fn())
    med = {name: statistics.median(v) for name, v in results.items()}
    ref = med["preview sum f @ window (N=1000), the reference row"]
    print(
        f"python {platform.python_version()}, numpy {np.__version__}, {platform.machine()}, "
        f"OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS')}, "
        f"median of {args.repeats} interleaved rounds, CPU time of this process"
    )
    print(f"{'row':64s} {'us':>9s} {'x dot':>7s} {'budget':>7s}")
    for name, us in med.items():
        print(f"{name:64s} {us:9.1f} {us / ref:7.1f} {100 * us / BUDGET_US:6.1f}%")


if __name__ == "__main__":
    main()
