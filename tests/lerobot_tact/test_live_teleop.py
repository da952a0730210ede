"""Live teleoperation end to end: tracker logs and their replay, pacing, the keys' episode flow, bad input."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import threading

import numpy as np
import pytest

from lerobot_tact.errors import TactError
from lerobot_tact.teleop.display import Command
from lerobot_tact.teleop.pacing import RealTimePacer
from lerobot_tact.teleop.tracker_log import TrackerLogWriter, read_log, replay
from lerobot_tact.teleop.tracker_stream import TrackerStreamReceiver, action_to_message, message_to_action


class Clock:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t

    def sleep(self, s):
        self.t += s


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _rest():
    from lerobot_tact.envs.kaleido_box_env import KaleidoBoxEnv

    return KaleidoBoxEnv().rest_action.astype(float)


def _poses(n: int) -> np.ndarray:
    """n poses at 30 Hz: the rest pose with both wrists circling 4 cm (well inside the gate's limits)."""
    rest = _rest()
    t = np.arange(n) / 30.0
    out = np.repeat(rest[None], n, 0)
    for i in (3, 15):  # wrist x (forward), then y
        out[:, i] += 0.04 * np.sin(2 * np.pi * 0.3 * t)
        out[:, i + 1] += 0.04 * np.cos(2 * np.pi * 0.3 * t)
    return out


# ------------------------------------------------------------------------------------------------- pacing


def test_pacer_sleeps_to_deadlines_and_counts_late_steps():
    clock = Clock()
    p = RealTimePacer(0.1, catch_up=0.3, clock=clock, sleep=clock.sleep)
    clock.t += 0.03  # a 30 ms step
    assert p.wait() == 0.0 and clock.t == pytest.approx(0.1)
    clock.t += 0.15  # 50 ms late: caught up on the next steps
    assert p.wait() == pytest.approx(0.05) and p.late_steps == 1 and p.behind == 0.0
    clock.t += 0.02
    assert p.wait() == 0.0 and clock.t == pytest.approx(0.3)  # back on the original schedule
    clock.t += 1.0  # a 1 s stall: not caught up, reported as time behind
    assert p.wait() == pytest.approx(0.9)
    assert p.late_steps == 2 and p.behind == pytest.approx(0.9) and p.max_lag == pytest.approx(0.9)
    clock.t += 0.05
    p.wait()
    assert clock.t == pytest.approx(1.4)  # the schedule restarted from the stall's end
    assert "2/5 steps late" in p.summary() and "0.90 s behind" in p.summary()
    with pytest.raises(TactError, match="period"):
        RealTimePacer(0.0)


# --------------------------------------------------------------------------------------------- bad input


def test_garbage_datagrams_are_dropped_and_counted():
    rx = TrackerStreamReceiver("127.0.0.1", 0)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    a = _rest()
    b, c = a.copy(), a.copy()
    b[3] += 0.01  # left wrist forward
    c[3] += 0.02
    garbage = [
        b"",
        b"\xff\xfe\x00",
        b"not json",
        b"[" * 5000 + b"]" * 5000,  # nesting deep enough to exhaust the JSON parser's recursion
        b"42",
        b'{"t": "soon"}',
        b'{"t": 1e999}',
        b'{"t": NaN}',
        json.dumps({"t": 1.0, "waist": [1, 2]}).encode(),
        json.dumps({"t": 1.0, "waist": {"pos": ["a", "b", "c"], "quat": [1, 0, 0, 0]}}).encode(),
        action_to_message(1.0, a).replace(b'"left_grip": ', b'"left_grip": "x", "_": '),
        bytes(np.random.default_rng(0).integers(0, 256, 3000, dtype=np.uint8)),
    ]
    try:
        tx.sendto(action_to_message(5.0, a), ("127.0.0.1", rx.port))
        for g in garbage:
            tx.sendto(g, ("127.0.0.1", rx.port))
        tx.sendto(action_to_message(4.9, b), ("127.0.0.1", rx.port))  # reordered: older
        tx.sendto(action_to_message(5.0, b), ("127.0.0.1", rx.port))  # duplicate time
        tx.sendto(action_to_message(5.1, c), ("127.0.0.1", rx.port))
        got = None
        for _ in range(500):
            got = rx.poll() or got
            if rx.n_received == len(garbage) + 4:
                break
        assert rx.n_received == len(garbage) + 4
        assert rx.n_malformed == len(garbage) and rx.n_out_of_order == 2 and rx.n_dropped == len(garbage) + 2
        assert got[0] == 5.1 and np.allclose(got[1], c)
        tx.sendto(action_to_message(0.2, a), ("127.0.0.1", rx.port))  # the sender restarted its clock
        for _ in range(500):
            if (got := rx.poll()) is not None:
                break
        assert got is not None and got[0] == 0.2 and rx.n_restarts == 1
    finally:
        tx.close()
        rx.close()


def test_display_without_a_display_names_mujoco_gl_and_xvfb_run():
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    r = subprocess.run(
        [sys.executable, "-m", "lerobot_tact.cli", "teleop", "--display", "--port=0"],
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 2, r.stderr
    assert "MUJOCO_GL" in r.stderr and "xvfb-run" in r.stderr and "no display" in r.stderr
    assert "Traceback" not in r.stderr


# -------------------------------------------------------------------------------------------- tracker logs


def test_tracker_log_round_trip_and_errors(tmp_path):
    poses = _poses(5)
    path = tmp_path / "log.jsonl"
    w = TrackerLogWriter(path, period=0.1)
    w.write(poses[:3])
    w.write(poses[3:])
    w.close()
    log = read_log(path)
    assert [t for t, _ in log] == pytest.approx([0.0, 0.1, 0.2, 0.3, 0.4])
    for (_, datagram), a in zip(log, poses, strict=True):
        np.testing.assert_allclose(message_to_action(json.loads(datagram))[1], a, atol=1e-12)

    bad = tmp_path / "bad.jsonl"
    lines = path.read_text().splitlines()
    bad.write_text("\n".join([lines[0], "# a comment", "", lines[2], lines[1]]) + "\n")
    with pytest.raises(TactError, match=r"bad.jsonl:5: time t = 0.1 after 0.2"):
        read_log(bad)
    bad.write_text(lines[0] + "\n{not json\n")
    with pytest.raises(TactError, match=r"bad.jsonl:2: not a tracker message"):
        read_log(bad)


def test_replay_keeps_the_original_rate_and_orders_the_loops(tmp_path):
    path = tmp_path / "log.jsonl"
    w = TrackerLogWriter(path, period=0.1)
    w.write(_poses(4))
    w.close()
    rx = TrackerStreamReceiver("127.0.0.1", 0)
    clock, sent_at = Clock(), []

    def sleep(s):
        clock.sleep(s)
        sent_at.append(clock.t)

    try:
        n = replay(path, port=rx.port, speed=2.0, loops=2, clock=clock, sleep=sleep)
        assert n == 8
        # Twice as fast: 0.05 s apart, and the second loop follows one period after the first.
        assert sent_at == pytest.approx([0.05, 0.10, 0.15, 0.20, 0.25, 0.30, 0.35])
        times = []
        for _ in range(500):
            if (got := rx.poll()) is not None:
                times.append(got[0])
            if rx.n_received == 8:
                break
        assert rx.n_received == 8 and rx.n_dropped == 0 and times[-1] == pytest.approx(0.7)
    finally:
        rx.close()


# ------------------------------------------------------------------------------------ the episode flow


class FakeDisplay:
    """Presses keys at given steps; records the overlays it was shown."""

    def __init__(self, script: dict[int, list[Command]], close_at: int):
        self.script, self.close_at, self.step = script, close_at, -1
        self.overlays, self.toggles = [], 0

    def is_running(self):
        return self.step < self.close_at

    def commands(self):
        return self.script.get(self.step, [])

    def update(self, env, tactile, overlay):
        assert tactile.shape == (2 * env.skin.n_cells,)
        self.step += 1
        self.overlays.append(dict(overlay))

    def toggle_skin(self):
        self.toggles += 1


class FakeStore:
    def __init__(self):
        self.saved = []

    def save_episode(self, frames, row):
        self.saved.append((len(frames), row))


def test_keys_start_stop_discard_and_reset_episodes():
    import gymnasium as gym

    import lerobot_tact  # noqa: F401
    from lerobot_tact.envs.registration import TASK_GYM_IDS, gym_id
    from lerobot_tact.teleop.live import LiveSession
    from tests.lerobot_tact.udp_stream import rest_pose_stream

    env = gym.make(gym_id(TASK_GYM_IDS["reorient"]), max_episode_steps=100)
    display = FakeDisplay(
        {
            2: [Command.START, Command.TOGGLE_SKIN],  # idle for two steps, then a take
            5: [Command.DISCARD],  # 3 steps recorded, dropped
            7: [Command.START],
            9: [Command.RESET],  # the take starts again from a reset scene: its 2 steps dropped
            13: [Command.STOP],  # 4 steps kept
            14: [Command.START],
            16: [Command.STOP, Command.STOP],  # a second STOP while idle does nothing
        },
        close_at=40,
    )
    store, lines = FakeStore(), []
    clock = Clock()
    try:
        with rest_pose_stream() as (port, _):
            rx = TrackerStreamReceiver("127.0.0.1", port)
            session = LiveSession(
                env,
                rx,
                episodes=2,
                store=store,
                display=display,
                pacer=RealTimePacer(0.1, clock=clock, sleep=clock.sleep),
                log=lines.append,
            )
            assert session.run() == 2
            rx.close()
    finally:
        env.close()
    assert [n for n, _ in store.saved] == [4, 2]
    assert all(row["operator"] == "tracker_stream" and row["steps"] == n for n, row in store.saved)
    assert session.discarded == 1 and display.toggles == 1
    assert display.step == 16  # the run ended once two episodes were kept
    assert display.overlays[0]["recording"].startswith("idle") and display.overlays[3]["recording"] == "REC"
    assert display.overlays[-2]["episode"] == "1/2 kept, 1 discarded"
    assert any(o["gate"].startswith(("ramping", "engaged")) for o in display.overlays)
    assert any("discarded after 3 steps" in ln for ln in lines)


# ------------------------------------------------------------------------------- teleop on a replayed log


def test_record_writes_a_tracker_log_of_its_actions(tmp_path):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from lerobot_tact.cli import main

    log = tmp_path / "scripted.jsonl"
    rc = main(
        [
            "record",
            "--positions=0",
            "--episodes-per-position=1",
            "--max-steps=6",
            "--keep-failures",
            "--no-video",
            "--control-hz=50",
            "--repo-id=local/scripted",
            f"--root={tmp_path / 'ds'}",
            f"--tracker-log={log}",
        ]
    )
    assert rc == 0
    ds = LeRobotDataset("local/scripted", root=tmp_path / "ds")
    actions = np.stack([ds[i]["action"].numpy() for i in range(ds.meta.total_frames)])
    decoded = np.stack([message_to_action(json.loads(d))[1] for _, d in read_log(log)])
    assert decoded.shape == actions.shape == (6, 26)
    np.testing.assert_allclose(decoded, actions, atol=1e-6)  # the dataset stores float32


def test_teleop_records_two_episodes_from_a_replayed_stream_with_garbage(tmp_path, capsys):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from lerobot_tact.cli import main

    poses = _poses(30 * 40)  # 40 s at 30 Hz
    path = tmp_path / "stream.jsonl"
    path.write_text("\n".join(action_to_message(k / 30.0, a).decode() for k, a in enumerate(poses)) + "\n")
    port, stop = _free_port(), threading.Event()

    def garbage():
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx:
            while not stop.wait(0.05):
                tx.sendto(b'{"t": "garbage"', ("127.0.0.1", port))

    threads = [
        threading.Thread(target=replay, args=(path, "127.0.0.1", port), kwargs={"stop": stop}, daemon=True),
        threading.Thread(target=garbage, daemon=True),
    ]
    for th in threads:
        th.start()
    try:
        rc = main(
            [
                "teleop",
                f"--port={port}",
                "--episodes=2",
                "--max-steps=30",
                "--repo-id=local/replayed",
                f"--root={tmp_path / 'ds'}",
            ]
        )
    finally:
        stop.set()
        for th in threads:
            th.join()
    assert rc == 0
    out = capsys.readouterr().out
    malformed = int(out.split(" malformed")[0].rsplit(", ", 1)[-1])
    assert malformed > 0  # the garbage arrived, was counted, and the loop went on
    ds = LeRobotDataset("local/replayed", root=tmp_path / "ds")
    assert ds.meta.total_episodes == 2 and ds.meta.total_frames == 60
    actions = np.stack([ds[i]["action"].numpy() for i in range(60)])
    rest = _rest()
    for ep in range(2):
        after_ramp = actions[30 * ep + 25 : 30 * ep + 30]  # the gate's 2 s ramp is over after 20 steps
        dist = np.abs(after_ramp[:, None, :] - poses[None].astype(np.float32)).max(axis=-1).min(axis=1)
        assert dist.max() < 1e-5  # each action is one of the replayed poses ...
        assert np.abs(after_ramp - rest).max() > 0.005  # ... which are not the rest pose
        assert len({tuple(a) for a in after_ramp}) > 1  # and it follows the stream
