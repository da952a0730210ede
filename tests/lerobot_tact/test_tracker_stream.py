"""Live tracker input over UDP loopback: decoding, robot follows the stream, stale/jumping streams hold."""

from __future__ import annotations

import json
import socket

import gymnasium as gym
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import lerobot_tact  # noqa: F401
from lerobot_tact.errors import TactError
from lerobot_tact.teleop.tracker_stream import (
    TrackerStreamOperator,
    TrackerStreamReceiver,
    action_to_message,
    message_to_action,
)

WAIST_POS = (1.5, -0.3, 1.05)
WAIST_QUAT = tuple(np.roll(Rotation.from_euler("z", 40, degrees=True).as_quat(), 1))  # [w, x, y, z]


class Clock:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


@pytest.fixture()
def link():
    rx = TrackerStreamReceiver("127.0.0.1", 0)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    yield rx, lambda data: tx.sendto(data, ("127.0.0.1", rx.port))
    tx.close()
    rx.close()


def _wait(rx):
    for _ in range(200):  # loopback delivery is immediate in practice; poll until it is there
        got = rx.poll()
        if got is not None:
            return got
    raise AssertionError("no datagram arrived over loopback")


def test_message_round_trip_in_a_rotated_tracking_frame():
    a = np.random.default_rng(0).uniform(-0.3, 0.3, 26)
    a[6:12] = [1, 0, 0, 0, 1, 0]
    a[18:24] = [0, 1, 0, -1, 0, 0]
    a[24:] = [0.2, 0.9]
    t, b = message_to_action(json.loads(action_to_message(3.0, a, WAIST_POS, WAIST_QUAT)))
    assert t == 3.0
    np.testing.assert_allclose(b, a, atol=1e-12)


def test_malformed_and_out_of_order_datagrams_are_dropped(link):
    rx, send = link
    a = np.zeros(26)
    a[6:12] = a[18:24] = [1, 0, 0, 0, 1, 0]
    send(b"not json")
    send(json.dumps({"t": 1.0, "waist": {"pos": [0, 0, 1]}}).encode())
    send(action_to_message(2.0, a))
    send(action_to_message(1.5, a + 0.1))  # older than the one before: dropped
    t, b = _wait(rx)
    while (more := rx.poll()) is not None:
        t, b = more
    assert t == 2.0 and np.allclose(b, a)
    assert rx.n_malformed == 2 and "quat" in rx.last_error
    with pytest.raises(TactError, match="'t'"):
        message_to_action({"waist": {}})


def test_robot_follows_the_stream_and_holds_when_it_goes_stale_or_jumps(link):
    rx, send = link
    env = gym.make("lerobot_tact/KaleidoBoxReorient-v8", max_episode_steps=200)
    env.reset(seed=0, options={"box_position": 0.2})
    base = env.unwrapped
    rest = base.rest_action.astype(float)
    clock = Clock()
    op = TrackerStreamOperator(rx, rest, clock=clock)
    target = rest.copy()
    target[3] += 0.15  # left wrist 15 cm forward (human frame)
    target[15] += 0.15

    def wrists():
        d = base.data
        pel = d.body("pelvis")
        R = pel.xmat.reshape(3, 3)
        return [R.T @ (d.site(f"{s}_wrist").xpos - pel.xpos) for s in ("l", "r")]

    start = wrists()
    assert np.allclose(op.act(), rest) and not op.engaged  # no stream yet: rest pose
    for k in range(40):  # 4 s at 10 Hz: 2 s engage ramp, then the 0.16 s lag settles
        clock.t = 0.1 * (k + 1)
        send(action_to_message(clock.t, target, WAIST_POS, WAIST_QUAT))
        action = op.act()
        _, _, _, _, info = env.step(action)
        assert not info["fall"]
    assert op.engaged
    np.testing.assert_allclose(action, target, atol=1e-9)
    moved = [w - s for w, s in zip(wrists(), start, strict=True)]
    assert all(m[0] > 0.05 for m in moved), moved  # both robot wrists went forward

    # Stale: the stream stops for more than 3 s -> disengage and hold the last command.
    held = op.act()
    clock.t += 3.5
    after = op.act()
    assert not op.engaged and op.gate.reason == "stale"
    np.testing.assert_allclose(after, held)

    # Re-engage, then the wrist jumps 1.7 m in 0.05 s (34 m/s > 15 m/s): disengage and hold.
    clock.t += 0.1
    send(action_to_message(clock.t, target, WAIST_POS, WAIST_QUAT))
    op.act()
    assert op.engaged
    before_jump = op.act()
    jump = target.copy()
    jump[3] += 1.7  # 1.7 m in 0.05 s = 34 m/s
    clock.t += 0.05
    send(action_to_message(clock.t, jump, WAIST_POS, WAIST_QUAT))
    out = op.act()
    assert not op.engaged and op.gate.reason in ("too_fast", "too_far")
    np.testing.assert_allclose(out, before_jump, atol=1e-9)
    env.close()


def test_three_posture_calibration_from_the_stream_recovers_the_operator():
    from lerobot_tact.teleop.calibration import (
        POSTURES,
        calibration_from_samples,
        collect_posture_samples,
        robot_arms,
    )

    upper, fore = 0.31, 0.27
    shoulders = {"left": np.array([0.02, 0.19, 0.42]), "right": np.array([0.02, -0.19, 0.42])}
    dirs = {
        "forward": lambda s: [1, 0, 0],
        "sideways": lambda s: [0, 1 if s == "left" else -1, 0],
        "up": lambda s: [0, 0, 1],
    }
    rng = np.random.default_rng(0)

    class FakeRx:
        posture = None

        def poll(self):
            a = np.zeros(26)
            for side, (el, wr) in {
                "left": (slice(0, 3), slice(3, 6)),
                "right": (slice(12, 15), slice(15, 18)),
            }.items():
                d = np.array(dirs[self.posture](side), float)
                a[el] = shoulders[side] + upper * d + rng.normal(0, 0.002, 3)
                a[wr] = shoulders[side] + (upper + fore) * d + rng.normal(0, 0.002, 3)
            return 0.0, a

    rx, clock, order = FakeRx(), Clock(), iter(POSTURES)

    def prompt(msg):
        if "hold" in msg:
            rx.posture = next(order)

    def sleep(s):
        clock.t += s

    samples = collect_posture_samples(rx, seconds=0.5, countdown=1.0, prompt=prompt, clock=clock, sleep=sleep)
    assert set(samples) == set(POSTURES) and all(len(v) >= 50 for v in samples.values())
    robot = robot_arms()
    cal = calibration_from_samples(samples, robot, mirror=True)
    for side in ("left", "right"):
        c = cal.side(side)
        np.testing.assert_allclose(c.shoulder, shoulders[side], atol=0.01)
        other = robot["right" if side == "left" else "left"]
        assert c.upper_arm_scale == pytest.approx(other.upper_arm_length / upper, rel=0.03)
        assert c.forearm_scale == pytest.approx(other.forearm_length / fore, rel=0.03)

    class SilentRx:
        def poll(self):
            return None

    with pytest.raises(TactError, match="is the sender streaming"):
        collect_posture_samples(
            SilentRx(), seconds=0.1, countdown=0.0, prompt=lambda m: None, clock=clock, sleep=sleep
        )


def test_teleop_command_records_the_streamed_episode(tmp_path):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from lerobot_tact.cli import main
    from tests.lerobot_tact.udp_stream import rest_pose_stream

    with rest_pose_stream() as (port, rest):
        rc = main(
            ["teleop", f"--port={port}", "--max-steps=6", "--repo-id=local/tele", f"--root={tmp_path / 'ds'}"]
        )
    assert rc == 0
    ds = LeRobotDataset("local/tele", root=tmp_path / "ds")
    assert ds.meta.total_episodes == 1 and ds.meta.total_frames == 6
    np.testing.assert_allclose(ds[5]["action"].numpy(), rest, atol=1e-5)  # the streamed (rest) pose
    meta = json.loads((tmp_path / "ds" / "meta" / "tact_episodes.jsonl").read_text())
    assert meta["operator"] == "tracker_stream" and meta["steps"] == 6


def test_vive_sender_without_openvr_names_the_missing_package(monkeypatch):
    import builtins

    from lerobot_tact.teleop import vive_sender

    real_import = builtins.__import__

    def no_openvr(name, *a, **k):
        if name == "openvr":
            raise ImportError(name)
        return real_import(name, *a, **k)

    monkeypatch.setattr(builtins, "__import__", no_openvr)
    with pytest.raises(TactError, match="pip install openvr"):
        vive_sender.main(["--list"])
