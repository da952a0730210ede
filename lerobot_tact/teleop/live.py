"""The live teleoperation loop: tracker stream -> gate -> env step at 10 Hz, paced to the wall clock.

An *episode* (a take) starts from a reset scene and is recorded step by step until it is stopped (End key),
the env ends it (success, failure or the step limit) or it is discarded (Delete key). Without a display every
episode starts at once and runs until the env ends it, as many as asked. With the display
(:class:`~lerobot_tact.teleop.display.LiveDisplay`) the scene runs between takes too (the robot follows the
operator, nothing is recorded) and the keys start, stop and discard takes. Take k of a run resets the env with
seed k (a discarded take is repeated with the same box), so a run is reproducible given its stream.

Every step is paced by :class:`~lerobot_tact.teleop.pacing.RealTimePacer`; a loop that falls behind says so
in the overlay and in the log (its first late step, then at most one line per ``LOG_EVERY``, and a summary per
episode).
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from lerobot_tact.teleop.display import Command
from lerobot_tact.teleop.pacing import RealTimePacer
from lerobot_tact.teleop.tracker_stream import TrackerStreamOperator

LOG_EVERY = 5.0
"""Seconds between two log lines about late steps."""

GATE_STATES = {
    "stale": "holding: stream stale",
    "too_fast": "holding: jump (too fast)",
    "too_far": "holding: jump (too far)",
    "non_finite": "holding: bad sample",
    "non_monotonic": "holding: bad sample",
}


def gate_state(gate) -> str:
    """The tracker gate's state in words: engaged, ramping (weight %), or holding and why."""
    if gate.engaged:
        return "engaged" if gate.weight >= 1.0 else f"ramping {100 * gate.weight:.0f} %"
    if gate.reason is None:
        return "holding: no stream yet"
    return GATE_STATES.get(gate.reason, f"holding: {gate.reason}")


class LiveSession:
    """Runs takes until ``episodes`` are kept, the window closes, or a stop signal arrives.

    Args:
        env: the gym env (wrapped, with its ``TimeLimit``).
        receiver: the :class:`~lerobot_tact.teleop.tracker_stream.TrackerStreamReceiver`.
        episodes: episodes to keep (saved when ``store`` is given).
        store: a :class:`~lerobot_tact.crash_safe.CrashSafeDataset`, or None to record nothing.
        box_position: the box's position p [m] (reset option).
        display: a :class:`~lerobot_tact.teleop.display.LiveDisplay`, or None (takes start at once).
        pacer: the step pacing (default: 0.1 s per step, real time).
        log: prints one line.
        row: extra per-episode metadata (e.g. the control rate).
    """

    def __init__(
        self,
        env,
        receiver,
        episodes: int,
        store=None,
        box_position: float = 0.0,
        display=None,
        pacer: RealTimePacer | None = None,
        log: Callable[[str], None] = print,
        row: dict | None = None,
    ):
        from lerobot_tact.errors import TactError

        if int(episodes) < 1:
            raise TactError(f"episodes = {episodes!r}; valid: an integer >= 1")
        self.env, self.base, self.rx = env, env.unwrapped, receiver
        self.episodes, self.store, self.box_position = int(episodes), store, float(box_position)
        self.display, self.log, self.row = display, log, dict(row or {})
        self.pacer = pacer or RealTimePacer(0.1)
        self.kept = 0
        self.discarded = 0
        self.recording = False
        self.frames: list[dict] = []
        self.message = "Enter starts an episode" if display is not None else ""
        self._last_log = -np.inf

    # ----------------------------------------------------------------------------------------- the scene
    def _reset(self) -> None:
        self.obs, _ = self.env.reset(seed=self.kept, options={"box_position": self.box_position})
        self.op = TrackerStreamOperator(self.rx, self.base.rest_action)
        self.frames = []
        self.t_episode = 0.0
        self.info: dict = {}
        self.pacer.restart()

    def _start(self) -> None:
        self._reset()
        self.recording = True
        self.message = f"recording episode {self.kept}"

    def _end(self, keep: bool) -> None:
        steps = len(self.frames)
        if keep and steps:
            success = bool(self.info.get("is_success"))
            if self.store is not None:
                self.store.save_episode(
                    self.frames,
                    {
                        **self.base.episode_options,
                        **self.row,
                        "operator": "tracker_stream",
                        "steps": steps,
                        "success": success,
                        "failure_reason": self.info.get("failure_reason", ""),
                    },
                )
            self.message = f"episode {self.kept} {'saved' if self.store else 'done'}: success {success}"
            self.log(
                f"teleop: episode {self.kept}: success {success}, {steps} steps"
                f"{', saved' if self.store is not None else ''}; pacing: {self.pacer.summary()}"
            )
            self.kept += 1
        else:
            self.discarded += 1
            self.message = f"episode discarded ({steps} steps)"
            self.log(f"teleop: episode discarded after {steps} steps")
        self.recording = False
        if self.kept < self.episodes:
            self._reset()
            if self.display is None:
                self._start()

    def _command(self, cmd: Command) -> None:
        if cmd is Command.START and not self.recording:
            self._start()
        elif cmd is Command.STOP and self.recording:
            self._end(keep=True)
        elif cmd is Command.DISCARD and self.recording:
            self._end(keep=False)
        elif cmd is Command.RESET:
            was = self.recording
            self._reset()
            self.recording = was
            self.message = "scene reset" + (f", episode {self.kept} started again" if was else "")
        elif cmd is Command.TOGGLE_SKIN and self.display is not None:
            self.display.toggle_skin()

    # ---------------------------------------------------------------------------------------- the overlay
    def overlay(self) -> list[tuple[str, str]]:
        """(label, value) rows of the display's overlay."""
        rx, p = self.rx, self.pacer
        rec = "REC" if self.recording else ("idle: Enter starts" if self.display is not None else "idle")
        late = "on time" if p.late_steps == 0 else f"{p.late_steps} late steps, lag {p.lag:.2f} s"
        return [
            ("episode", f"{self.kept}/{self.episodes} kept, {self.discarded} discarded"),
            ("recording", f"{rec}{' (no --repo-id: not saved)' if self.store is None else ''}"),
            ("time", f"{self.t_episode:.1f} s"),
            ("gate", gate_state(self.op.gate)),
            (
                "stream",
                f"{rx.n_received} packets, {rx.n_malformed} malformed, {rx.n_out_of_order} out of order",
            ),
            ("real time", f"{late}; {p.behind:.2f} s behind"),
            ("", self.message),
        ]

    # ------------------------------------------------------------------------------------------- the loop
    def run(self) -> int:
        """Run until ``episodes`` are kept or the window closes; returns the episodes kept."""
        self._reset()
        if self.display is None:
            self._start()
        else:
            self.display.update(self.base, self.obs["tactile"], self.overlay())
        while self.kept < self.episodes:
            if self.display is not None:
                if not self.display.is_running():
                    self.log(
                        "teleop: display closed" + (": the episode in progress is discarded" * self.recording)
                    )
                    break
                for cmd in self.display.commands():
                    self._command(cmd)
                if self.kept >= self.episodes:  # the last episode was stopped by a key
                    break
            action = self.op.act()
            if self.recording:
                from lerobot_tact.recording import frame_from_obs

                self.frames.append(frame_from_obs(self.obs, action, self.base.task_description))
            self.obs, _, term, trunc, self.info = self.env.step(action)
            self.t_episode += 0.1
            if self.display is not None:
                self.display.update(self.base, self.obs["tactile"], self.overlay())
            if term or trunc:
                if self.recording:
                    self._end(keep=True)
                else:
                    self._reset()
                continue
            if self.pacer.wait() > 0.0:
                now = time.monotonic()
                if now - self._last_log >= LOG_EVERY:
                    self._last_log = now
                    self.log(
                        f"teleop: behind real time: step {self.pacer.steps} {self.pacer.lag:.2f} s late "
                        f"({self.pacer.summary()})"
                    )
        return self.kept
