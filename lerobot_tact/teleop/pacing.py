"""Real-time pacing of the teleoperation loop: one env step (0.1 s of simulation) per 0.1 s of wall clock.

The env steps faster than real time (about 30 ms per 0.1 s step of the v5 reorientation at 500 Hz on a
2-core Intel Xeon VM, mujoco 4.1.0, 2026-12-18), so :meth:`RealTimePacer.wait` sleeps until each step's
deadline. When a step ends after its deadline the loop is *late*: the step is counted and the lag recorded.
A lag up to ``catch_up`` is made up by running the next steps without sleeping (the simulation briefly runs
faster to rejoin the wall clock); a larger one is not caught up (that would fast-forward the operator's
world): the schedule restarts from now and the lag is added to :attr:`behind`, the time the simulation has
fallen behind the wall clock. Either way the teleop loop reports both in its overlay and its log, so a slow
machine never slows the operator's world unnoticed.
"""

from __future__ import annotations

import time

import numpy as np

from lerobot_tact.errors import TactError


class RealTimePacer:
    """Sleeps to each step's deadline; counts late steps and how far behind the wall clock it fell.

    Args:
        period: wall-clock time per step [s] (the env step, 0.1 s).
        catch_up: largest lag made up by not sleeping [s]; beyond it the schedule restarts from now.
        clock: monotonic time source [s].
        sleep: sleeps for the given seconds.
    """

    def __init__(self, period: float = 0.1, catch_up: float = 0.3, clock=time.monotonic, sleep=time.sleep):
        if not (np.isfinite(period) and period > 0):
            raise TactError(f"period = {period!r} [s]; valid: a finite number > 0")
        if not (np.isfinite(catch_up) and catch_up >= 0):
            raise TactError(f"catch_up = {catch_up!r} [s]; valid: a finite number >= 0")
        self.period = float(period)
        self.catch_up = float(catch_up)
        self.clock = clock
        self.sleep = sleep
        self.restart()

    def restart(self) -> None:
        """Start a new schedule now (an episode's start) and zero the counts."""
        self._next = float(self.clock()) + self.period
        self.steps = 0
        self.late_steps = 0
        """Steps that ended after their deadline."""
        self.lag = 0.0
        """Lag of the last step [s] (0 when on time)."""
        self.max_lag = 0.0
        """Largest lag of a step since :meth:`restart` [s]."""
        self.behind = 0.0
        """Time the simulation fell behind the wall clock and did not catch up [s]."""

    def wait(self) -> float:
        """After each step: sleep to its deadline, or record the lag; returns the lag [s] (0: on time)."""
        self.steps += 1
        now = float(self.clock())
        lag = now - self._next
        if lag <= 0.0:
            self.lag = 0.0
            self.sleep(-lag)
            self._next += self.period
            return 0.0
        self.late_steps += 1
        self.lag = lag
        self.max_lag = max(self.max_lag, lag)
        if lag > self.catch_up:
            self.behind += lag
            self._next = now + self.period
        else:
            self._next += self.period
        return lag

    def summary(self) -> str:
        """One line: late steps of all steps, the largest lag and the time fallen behind."""
        return (
            f"{self.late_steps}/{self.steps} steps late, max lag {self.max_lag:.2f} s, "
            f"{self.behind:.2f} s behind the wall clock"
        )
