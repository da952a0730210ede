"""Tracker logs: a tracker stream saved to a file and streamed again over UDP at its original rate.

Format (JSON lines, UTF-8): one line per datagram, the message exactly as
:mod:`lerobot_tact.teleop.tracker_stream` sends it (``{"t": ..., "waist": ..., ...}``). The message's own
sender time ``t`` [s], increasing down the file, is the line's time: :func:`replay` sends line k at
``start + (t_k - t_0) / speed`` of the wall clock. Blank lines and lines starting with ``#`` are skipped.

``lerobot-tact record --tracker-log FILE`` writes the scripted operator's human poses in this format
(:class:`TrackerLogWriter`, 10 Hz, the waist at ``LOG_WAIST_POS`` upright), and
``lerobot-tact tracker-replay FILE`` streams a log to ``lerobot-tact teleop``, so the live path runs
without trackers. Decoding a line with ``message_to_action`` gives back the action it was written from.
"""

from __future__ import annotations

import json
import os
import socket
import time
from collections.abc import Iterable

import numpy as np
from numpy.typing import ArrayLike

from lerobot_tact.errors import TactError
from lerobot_tact.teleop.tracker_stream import action_to_message, message_to_action

LOG_WAIST_POS = (0.0, 0.0, 1.0)
"""Waist tracker position in the logs written from actions [m] (any pose gives the same actions back)."""


class TrackerLogWriter:
    """Writes (26,) human-pose actions as a tracker log, one message per action.

    Args:
        path: the file to write (replaced).
        period: time between two actions [s] (the env step, 0.1 s).
    """

    def __init__(self, path: str | os.PathLike, period: float = 0.1):
        if not (np.isfinite(period) and period > 0):
            raise TactError(f"period = {period!r} [s]; valid: a finite number > 0")
        self.period = float(period)
        self.n = 0
        self._file = open(path, "w", encoding="utf-8")  # noqa: SIM115  (closed by close())

    def write(self, actions: Iterable[ArrayLike]) -> None:
        """Append the actions (an episode's), each ``period`` after the one before."""
        for a in actions:
            msg = action_to_message(self.n * self.period, np.asarray(a, dtype=float), LOG_WAIST_POS)
            self._file.write(msg.decode() + "\n")
            self.n += 1
        self._file.flush()

    def close(self) -> None:
        """Close the file."""
        self._file.close()


def read_log(path: str | os.PathLike) -> list[tuple[float, bytes]]:
    """The (time [s], datagram) of each line of a tracker log.

    Raises:
        TactError: a line is not a valid message (naming the line and why), the times are not increasing, or
            the file holds no message.
    """
    out: list[tuple[float, bytes]] = []
    try:
        with open(path, encoding="utf-8") as f:
            lines = f.read().splitlines()
    except OSError as e:
        raise TactError(f"cannot read the tracker log {path}: {e}") from None
    for k, line in enumerate(lines, 1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        try:
            t, _ = message_to_action(json.loads(line))
        except Exception as e:  # noqa: BLE001  (any undecodable line: say which and why)
            raise TactError(f"{path}:{k}: not a tracker message ({type(e).__name__}: {e})") from None
        if not np.isfinite(t) or (out and t <= out[-1][0]):
            prev = out[-1][0] if out else None
            raise TactError(f"{path}:{k}: time t = {t} after {prev}; valid: finite and increasing")
        out.append((t, line.encode()))
    if not out:
        raise TactError(f"the tracker log {path} holds no message")
    return out


def _with_time(datagram: bytes, t: float) -> bytes:
    msg = json.loads(datagram)
    msg["t"] = t
    return json.dumps(msg).encode()


def replay(
    path: str | os.PathLike,
    host: str = "127.0.0.1",
    port: int = 5005,
    speed: float = 1.0,
    loops: int = 1,
    clock=time.monotonic,
    sleep=time.sleep,
    stop=None,
) -> int:
    """Stream a tracker log over UDP at its original rate (times ``speed``); returns the datagrams sent.

    Each loop after the first shifts the messages' times on by the log's length plus one period, so a receiver
    sees them in order.

    Args:
        path: the log.
        host: receiver address.
        port: receiver UDP port.
        speed: time scale (2: twice as fast).
        loops: times to stream the log.
        clock: monotonic time source [s].
        sleep: sleeps for the given seconds.
        stop: a ``threading.Event`` that ends the replay when set (or None).
    """
    if not (np.isfinite(speed) and speed > 0):
        raise TactError(f"speed = {speed!r}; valid: a finite number > 0")
    if int(loops) < 1:
        raise TactError(f"loops = {loops!r}; valid: an integer >= 1")
    if not 1 <= int(port) <= 65535:
        raise TactError(f"port = {port!r}; valid: 1..65535")
    log = read_log(path)
    t0 = log[0][0]
    step = float(np.median(np.diff([t for t, _ in log]))) if len(log) > 1 else 0.1
    length = log[-1][0] - t0 + step
    sent = 0
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx:
        start = float(clock())
        for loop in range(int(loops)):
            for t, datagram in log:
                due = start + (loop * length + t - t0) / speed
                wait = due - float(clock())
                if wait > 0:
                    sleep(wait)
                if stop is not None and stop.is_set():
                    return sent
                tx.sendto(
                    datagram if loop == 0 else _with_time(datagram, t + loop * length), (host, int(port))
                )
                sent += 1
    return sent
