"""Live teleoperation input: tracker poses over UDP, gated, as the env's (26,) human-pose action.

Message (one UTF-8 JSON object per datagram, 30-120 Hz, any tracking frame, metres, quaternions
``[w, x, y, z]``)::

    {"t": 12.345,                                   # sender time [s], increasing (orders the datagrams)
     "waist": {"pos": [x, y, z], "quat": [w, x, y, z]},
     "left_elbow": {"pos": [x, y, z]},
     "left_wrist": {"pos": [x, y, z], "quat": [w, x, y, z]},
     "right_elbow": {"pos": [x, y, z]},
     "right_wrist": {"pos": [x, y, z], "quat": [w, x, y, z]},
     "left_grip": 0.0, "right_grip": 1.0}           # trigger, 0 released .. 1 pressed

The wrist tracker's frame follows the human convention of the action layout (x along the forearm, pointing
away from the elbow). :func:`encode_message` writes one. :class:`TrackerStreamReceiver` turns the newest
datagram into the action layout (elbow/wrist relative to the waist, in the waist frame; wrist rot6d; grips),
and :class:`TrackerStreamOperator` passes it through the tracker gate (stale > 3 s, faster than 15 m/s,
farther than 2 m: disengage and hold; 2 s ramp on engage), falling back to the rest pose until a stream
arrives.
"""

from __future__ import annotations

import json
import socket
import time

import numpy as np
from numpy.typing import ArrayLike
from scipy.spatial.transform import Rotation

from lerobot_tact.controllers.rotations import rot6d_from_matrix
from lerobot_tact.controllers.tracker_gate import TrackerGate, TrackerGateParams
from lerobot_tact.errors import TactError
from lerobot_tact.features import (
    ACT_L_ELBOW,
    ACT_L_WRIST,
    ACT_L_WRIST_ROT6D,
    ACT_R_ELBOW,
    ACT_R_WRIST,
    ACT_R_WRIST_ROT6D,
    ACTION_DIM,
)

DEFAULT_PORT = 5005
"""UDP port the receiver listens on by default."""

MAX_DATAGRAM = 65507
"""Largest UDP payload [bytes]."""

RESTART_GAP = 1.0
"""A message this much older [s] than the newest one is a restarted sender (its clock began again), not a
datagram UDP delivered late: it is taken, and the stream goes on from its time (``n_restarts``)."""


def _quat_matrix(q: ArrayLike) -> np.ndarray:
    w, x, y, z = np.asarray(q, dtype=float)
    return Rotation.from_quat([x, y, z, w]).as_matrix()


def _pose(msg: dict, key: str, with_rot: bool) -> tuple[np.ndarray, np.ndarray | None]:
    try:
        entry = msg[key]
        pos = np.asarray(entry["pos"], dtype=float)
        quat = np.asarray(entry["quat"], dtype=float) if with_rot else None
    except (KeyError, TypeError, ValueError) as e:
        raise TactError(f"tracker message: bad or missing {key!r} ({e})") from None
    if pos.shape != (3,) or (quat is not None and quat.shape != (4,)):
        raise TactError(f"tracker message: {key!r} needs pos (3,)" + (" and quat (4,)" if with_rot else ""))
    if quat is not None and (not np.isfinite(quat).all() or np.linalg.norm(quat) == 0):
        raise TactError(f"tracker message: {key!r} quat must be finite and non-zero")
    return pos, quat


def message_to_action(msg: dict) -> tuple[float, np.ndarray]:
    """A decoded message -> (sender time [s], (26,) action relative to the human waist).

    Raises:
        TactError: naming the missing or malformed field.
    """
    try:
        t = float(msg["t"])
    except (KeyError, TypeError, ValueError, OverflowError):
        raise TactError("tracker message: 't' (sender time [s]) missing or not a number") from None
    if not np.isfinite(t):
        raise TactError(f"tracker message: 't' = {t} (sender time [s]); valid: a finite number")
    waist_p, waist_q = _pose(msg, "waist", True)
    Rw = _quat_matrix(waist_q)
    a = np.zeros(ACTION_DIM)
    for side, (el, wr, r6) in {
        "left": (ACT_L_ELBOW, ACT_L_WRIST, ACT_L_WRIST_ROT6D),
        "right": (ACT_R_ELBOW, ACT_R_WRIST, ACT_R_WRIST_ROT6D),
    }.items():
        elbow, _ = _pose(msg, f"{side}_elbow", False)
        wrist, wq = _pose(msg, f"{side}_wrist", True)
        a[el] = Rw.T @ (elbow - waist_p)
        a[wr] = Rw.T @ (wrist - waist_p)
        a[r6] = rot6d_from_matrix(Rw.T @ _quat_matrix(wq))
    for i, side in ((24, "left"), (25, "right")):
        g = msg.get(f"{side}_grip", 1.0)
        try:
            a[i] = float(np.clip(float(g), 0.0, 1.0))
        except (TypeError, ValueError):
            raise TactError(f"tracker message: {side}_grip must be a number in [0, 1], got {g!r}") from None
    return t, a


def encode_message(
    t: float,
    waist: tuple[ArrayLike, ArrayLike],
    elbows: dict[str, ArrayLike],
    wrists: dict[str, tuple[ArrayLike, ArrayLike]],
    grips: dict[str, float] | None = None,
) -> bytes:
    """One datagram (UTF-8 JSON bytes).

    ``waist`` and ``wrists[side]`` are (pos (3,), quat [w, x, y, z]); ``elbows[side]`` is a pos (3,).
    """
    msg = {"t": float(t), "waist": {"pos": list(map(float, waist[0])), "quat": list(map(float, waist[1]))}}
    for side in ("left", "right"):
        msg[f"{side}_elbow"] = {"pos": list(map(float, elbows[side]))}
        pos, quat = wrists[side]
        msg[f"{side}_wrist"] = {"pos": list(map(float, pos)), "quat": list(map(float, quat))}
        msg[f"{side}_grip"] = float((grips or {}).get(side, 1.0))
    return json.dumps(msg).encode()


def action_to_message(
    t: float, action: ArrayLike, waist_pos: ArrayLike = (0.0, 0.0, 1.0), waist_quat: ArrayLike = (1, 0, 0, 0)
) -> bytes:
    """The datagram of a (26,) action seen by trackers with the waist at ``waist_pos`` / ``waist_quat``.

    The inverse of :func:`message_to_action` (used to stream recorded or scripted actions, and in tests).
    """
    from lerobot_tact.controllers.rotations import matrix_from_rot6d

    a = np.asarray(action, dtype=float)
    if a.shape != (ACTION_DIM,):
        raise TactError(f"action has shape {a.shape}; expected ({ACTION_DIM},)")
    p, R = np.asarray(waist_pos, dtype=float), _quat_matrix(waist_quat)

    def quat(M):
        x, y, z, w = Rotation.from_matrix(M).as_quat()
        return [w, x, y, z]

    sl = {
        "left": (ACT_L_ELBOW, ACT_L_WRIST, ACT_L_WRIST_ROT6D),
        "right": (ACT_R_ELBOW, ACT_R_WRIST, ACT_R_WRIST_ROT6D),
    }
    return encode_message(
        t,
        (p, waist_quat),
        {s: p + R @ a[el] for s, (el, _, _) in sl.items()},
        {s: (p + R @ a[wr], quat(R @ matrix_from_rot6d(a[r6]))) for s, (_, wr, r6) in sl.items()},
        {"left": float(a[24]), "right": float(a[25])},
    )


class TrackerStreamReceiver:
    """Non-blocking UDP receiver keeping the newest well-formed sample.

    Every datagram that is not a valid message (not UTF-8 JSON, a missing or malformed field, a non-finite
    time) is dropped and counted in ``n_malformed`` (the last reason in ``last_error``); one that is not newer
    than the newest so far (UDP may reorder and duplicate) is dropped and counted in ``n_out_of_order``. A
    message more than ``RESTART_GAP`` older than the newest is a restarted sender and is taken
    (``n_restarts``). Nothing a sender can put in a datagram raises from :meth:`poll`.

    Args:
        host: address to bind (``127.0.0.1`` for loopback, ``0.0.0.0`` for a LAN).
        port: UDP port (0 picks a free one; see :attr:`port`).
    """

    def __init__(self, host: str = "127.0.0.1", port: int = DEFAULT_PORT):
        if not 0 <= int(port) <= 65535:
            raise TactError(f"port must be in 0..65535, got {port}")
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self._sock.bind((host, int(port)))
        except OSError as e:
            self._sock.close()
            raise TactError(f"cannot listen on udp://{host}:{port}: {e}") from None
        self._sock.setblocking(False)
        self._last_t = -np.inf
        self.n_received = 0
        self.n_malformed = 0
        self.n_out_of_order = 0
        self.n_restarts = 0
        self.last_error = ""

    @property
    def port(self) -> int:
        """The bound UDP port."""
        return self._sock.getsockname()[1]

    def poll(self) -> tuple[float, np.ndarray] | None:
        """Drain the socket; the newest in-order sample as (sender time, (26,) action), or None."""
        newest = None
        while True:
            try:
                data = self._sock.recv(MAX_DATAGRAM)
            except BlockingIOError:
                break
            except OSError as e:  # e.g. ICMP errors surfacing on the socket: not a datagram
                self.last_error = f"socket: {e}"
                break
            self.n_received += 1
            try:
                t, a = message_to_action(json.loads(data))
            except Exception as e:  # noqa: BLE001  (untrusted input: any decoding failure drops the datagram)
                self.n_malformed += 1
                self.last_error = f"{type(e).__name__}: {e}"[:200]
                continue
            if t < self._last_t - RESTART_GAP:
                self.n_restarts += 1
            elif t <= self._last_t:  # UDP may reorder and duplicate: keep only newer samples
                self.n_out_of_order += 1
                continue
            self._last_t = t
            newest = (t, a)
        return newest

    @property
    def n_dropped(self) -> int:
        """Datagrams dropped: malformed plus out of order."""
        return self.n_malformed + self.n_out_of_order

    def close(self) -> None:
        """Close the socket."""
        self._sock.close()


class TrackerStreamOperator:
    """Live operator: the gated tracker stream, or the rest pose while there is none.

    Args:
        receiver: the UDP receiver.
        rest_action: (26,) posture held before the first sample (``env.unwrapped.rest_action``).
        gate: validity thresholds and engage ramp (HRC defaults).
        clock: time source [s] (monotonic); samples are time-stamped on arrival with it.
    """

    def __init__(
        self,
        receiver: TrackerStreamReceiver,
        rest_action: ArrayLike,
        gate: TrackerGateParams | None = None,
        clock=time.monotonic,
    ):
        self.receiver = receiver
        self.gate = TrackerGate(gate)
        self.rest_action = np.asarray(rest_action, dtype=float).copy()
        if self.rest_action.shape != (ACTION_DIM,):
            raise TactError(f"rest_action has shape {self.rest_action.shape}; expected ({ACTION_DIM},)")
        self.clock = clock
        self.gate.reset(self.rest_action)
        self._last = None

    def act(self) -> np.ndarray:
        """The (26,) action to send now."""
        now = float(self.clock())
        dt = 0.0 if self._last is None else now - self._last
        self._last = now
        sample = self.receiver.poll()
        self.gate.update(
            now, None if sample is None else sample[1], dt, stamp=None if sample is None else now
        )
        posture = self.gate.posture
        return self.rest_action.copy() if posture is None else np.asarray(posture, dtype=float)

    @property
    def engaged(self) -> bool:
        """Whether the live stream drives the robot (False: holding)."""
        return self.gate.engaged
