"""`lerobot-tact record` killed for real: SIGKILL after the k-th saved episode, SIGTERM and SIGHUP mid-run.

Each test starts the command as a subprocess, waits for the k-th row of ``meta/tact_episodes.jsonl`` (written
when an episode's save is done), stops it, checks that LeRobotDataset opens the folder with at least k intact
episodes, and reruns the same recording, which must complete the requested count without duplicating or
renumbering an episode.
"""

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from lerobot_tact.crash_safe import STAGING_DIR
from lerobot_tact.recording import EPISODES_META, record

REPO = "local/test_kill"
EPISODES = 4
MAX_STEPS = 3


def start(root, tmp_path, video: bool) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "lerobot_tact.cli", "record", "--positions=0.0"]
    cmd += ["--episodes-per-position", str(EPISODES), "--max-steps", str(MAX_STEPS), "--keep-failures"]
    cmd += ["--repo-id", REPO, "--root", str(root), *([] if video else ["--no-video"])]
    env = {
        **os.environ,
        "MUJOCO_GL": "egl",
        "HF_HUB_OFFLINE": "1",
        "HF_LEROBOT_HOME": str(tmp_path / "home"),
        "HF_DATASETS_CACHE": str(tmp_path / "cache"),
    }
    log = (tmp_path / "log.txt").open("w")
    return subprocess.Popen(cmd, env=env, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)


def rows(root) -> list[dict]:
    path = root / "meta" / EPISODES_META
    if not path.exists():
        return []
    return [json.loads(line) for line in path.read_text().splitlines() if line.endswith("}")]


def wait_for_rows(proc, root, k: int, tmp_path, timeout: float = 240.0) -> None:
    t0 = time.monotonic()
    while len(rows(root)) < k:
        if proc.poll() is not None:
            pytest.fail(
                f"record exited ({proc.returncode}) early:\n{(tmp_path / 'log.txt').read_text()[-3000:]}"
            )
        if time.monotonic() - t0 > timeout:
            proc.kill()
            pytest.fail(f"no {k} saved episodes after {timeout} s")
        time.sleep(0.02)


def intact_episodes(root) -> tuple[int, dict]:
    """Open ``root`` with LeRobot; check every frame; return the episode count and each episode's actions."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    ds = LeRobotDataset(REPO, root=root)
    meta = {r["episode_index"]: r for r in rows(root)}
    eps = ds.meta.episodes
    actions = {}
    for e in range(ds.meta.total_episodes):
        start_, stop = eps["dataset_from_index"][e], eps["dataset_to_index"][e]
        frames = [ds[i] for i in range(start_, stop)]
        assert [int(f["episode_index"]) for f in frames] == [e] * len(frames)
        assert [int(f["frame_index"]) for f in frames] == list(range(len(frames)))
        if e in meta:
            assert len(frames) == meta[e]["steps"]
        actions[e] = np.stack([f["action"].numpy() for f in frames])
        assert np.isfinite(actions[e]).all()
    return ds.meta.total_episodes, actions


def rerun_completes(root, kept_actions: dict) -> None:
    s = record(
        "KaleidoBoxReorient-v8",
        [0.0],
        EPISODES,
        REPO,
        str(root),
        keep_failures=True,
        max_steps=MAX_STEPS,
        video=(root / "videos").exists(),
        progress=False,
    )
    n, actions = intact_episodes(root)
    assert n == EPISODES and s.kept == EPISODES - len(kept_actions)
    meta = rows(root)
    assert [r["episode_index"] for r in meta] == list(range(EPISODES))  # one row per episode, in order
    assert len({r["operator_seed"] for r in meta}) == EPISODES  # no episode recorded twice
    for e, a in kept_actions.items():  # the kept episodes are untouched, under their own index
        np.testing.assert_array_equal(actions[e], a)


def test_sigkill_after_the_second_save_keeps_it_and_the_rerun_completes(tmp_path, monkeypatch):
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    root = tmp_path / "ds"
    proc = start(root, tmp_path, video=True)
    wait_for_rows(proc, root, 2, tmp_path)
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)
    n, actions = intact_episodes(root)  # straight after the kill, before any repair
    assert n >= 2
    rerun_completes(root, {e: a for e, a in actions.items() if e < len(rows(root))})
    assert not (root / STAGING_DIR).exists()


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGHUP])
def test_sigterm_and_sighup_end_like_ctrl_c(tmp_path, monkeypatch, sig):
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    root = tmp_path / "ds"
    proc = start(root, tmp_path, video=False)
    wait_for_rows(proc, root, 1, tmp_path)
    proc.send_signal(sig)
    assert proc.wait(timeout=120) == 128 + sig
    out = (tmp_path / "log.txt").read_text().strip().splitlines()
    n, actions = intact_episodes(root)
    assert n >= 1 and n == len(rows(root)) and not (root / STAGING_DIR).exists()
    assert (
        f"stopped by {signal.Signals(sig).name}: {n} episodes kept in {root} ({n} saved by this run)"
        in out[-1]
    )
    assert "KeyboardInterrupt" not in "\n".join(out) and "Interrupted" not in "\n".join(out)  # no traceback
    rerun_completes(root, actions)


def test_teleop_recording_survives_sigkill_and_ends_on_sigterm(tmp_path, monkeypatch):
    """The live path: episodes streamed over UDP are kept through a SIGKILL; SIGTERM ends it like Ctrl-C."""
    from tests.lerobot_tact.udp_stream import rest_pose_stream

    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    root = tmp_path / "ds"
    env = {**os.environ, "MUJOCO_GL": "egl", "HF_HUB_OFFLINE": "1", "HF_DATASETS_CACHE": str(tmp_path / "c")}
    with rest_pose_stream() as (port, _):
        cmd = [sys.executable, "-m", "lerobot_tact.cli", "teleop", f"--port={port}", "--max-steps=3"]
        cmd += ["--episodes=50", f"--repo-id={REPO}", f"--root={root}"]
        for sig, k in ((signal.SIGKILL, 2), (signal.SIGTERM, 3)):  # the second run appends to the first's
            with (tmp_path / "log.txt").open("w") as log:
                proc = subprocess.Popen(cmd, env=env, stdout=log, stderr=subprocess.STDOUT)
            wait_for_rows(proc, root, k, tmp_path)
            proc.send_signal(sig)
            rc = proc.wait(timeout=120)
            n, _ = intact_episodes(root)
            assert n >= k
    assert rc == 128 + signal.SIGTERM
    last = (tmp_path / "log.txt").read_text().strip().splitlines()[-1]
    assert f"stopped by SIGTERM: the episode in progress is discarded; {n} episodes kept in {root}" in last
    assert [r["episode_index"] for r in rows(root)] == list(range(n))
    assert {r["operator"] for r in rows(root)} == {"tracker_stream"}
