"""Record scripted teleoperation into a LeRobotDataset (v3), with LeRobot's own create/add_frame/save_episode.

Every saved episode survives any kill of the process (SIGKILL and power loss included): each episode is
buffered in memory and saved as one transaction of :class:`~lerobot_tact.crash_safe.CrashSafeDataset` only
when it is complete and kept, so an interruption loses at most the episode in flight. SIGTERM and SIGHUP end
a recording as Ctrl-C does (:class:`~lerobot_tact.crash_safe.Interrupted`), after the save in progress.
Re-running the same command resumes the dataset (``LeRobotDataset.resume``) and fills each box position up
to the requested count, using the per-episode metadata file to know what is there.

Stored with the dataset (``meta/``): ``skin_layout.json`` (cell positions, normals, patch ids, neighbours: the
graph TACT-GCN reads) and ``tact_episodes.jsonl`` (per saved episode: index, box position/size/texture,
operator seed, steps, success).
"""

from __future__ import annotations

import dataclasses
import os
import pathlib
import signal
import time

import numpy as np

from lerobot_tact.crash_safe import (  # noqa: F401  (EPISODES_META, SKIN_LAYOUT_FILE: re-exported)
    EPISODES_META,
    SKIN_LAYOUT_FILE,
    CrashSafeDataset,
    Interrupted,
    StopSignals,
    read_episode_rows,
)
from lerobot_tact.errors import TactError
from lerobot_tact.features import (
    ACTION,
    ACTION_DIM,
    ACTION_NAMES,
    ENV_CAMERA,
    ENV_PIXELS_KEY,
    ENV_STATE_KEY,
    ENV_TACTILE_KEY,
    OBS_IMAGE_HEAD,
    OBS_STATE,
    OBS_TACTILE,
    STATE_DIM,
    STATE_NAMES,
    tactile_dim,
    tactile_names,
)

FPS = 10


def dataset_features(
    tactile_mode: str = "touch_proximity", image_shape=(96, 128, 3), video: bool = True
) -> dict:
    """LeRobotDataset features of a recording, with ``names`` so each column is self-describing."""
    return {
        OBS_STATE: {"dtype": "float32", "shape": (STATE_DIM,), "names": list(STATE_NAMES)},
        OBS_TACTILE: {
            "dtype": "float32",
            "shape": (tactile_dim(tactile_mode),),
            "names": list(tactile_names(tactile_mode)),
        },
        OBS_IMAGE_HEAD: {
            "dtype": "video" if video else "image",
            "shape": tuple(image_shape),
            "names": ["height", "width", "channels"],
        },
        ACTION: {"dtype": "float32", "shape": (ACTION_DIM,), "names": list(ACTION_NAMES)},
    }


@dataclasses.dataclass
class RecordSummary:
    """What a recording run did."""

    kept: int = 0
    rejected: int = 0
    attempts: int = 0
    seconds: float = 0.0
    per_position: dict = dataclasses.field(default_factory=dict)

    @property
    def success_rate(self) -> float:
        """Operator success rate over this run's attempts."""
        return self.kept / self.attempts if self.attempts else 0.0


def read_episode_meta(root: str | os.PathLike) -> list[dict]:
    """The per-episode metadata lines of ``meta/tact_episodes.jsonl`` ([] when there is none).

    A last line cut off mid-write is skipped with a warning.
    """
    return read_episode_rows(root)


def frame_from_obs(obs: dict, action: np.ndarray, task: str) -> dict:
    """A LeRobotDataset frame from an env observation and the action taken."""
    return {
        OBS_STATE: np.asarray(obs[ENV_STATE_KEY], dtype=np.float32),
        OBS_TACTILE: np.asarray(obs[ENV_TACTILE_KEY], dtype=np.float32),
        OBS_IMAGE_HEAD: obs[ENV_PIXELS_KEY][ENV_CAMERA],
        ACTION: np.asarray(action, dtype=np.float32),
        "task": task,
    }


def open_dataset(
    repo_id: str,
    root: pathlib.Path,
    features: dict,
    layout,
    video: bool = True,
    command_hint: str = "this command",
) -> CrashSafeDataset:
    """Resume the dataset at ``root`` (undoing a save that a kill interrupted), or create it.

    Also writes the skin layout next to the dataset's metadata (``meta/skin_layout.json``).

    Raises:
        TactError: ``root`` is a non-empty folder that is not a dataset, or a dataset that cannot be resumed
            (the message says how to recover it).
    """
    return CrashSafeDataset(
        repo_id,
        root,
        features,
        FPS,
        layout=layout,
        video=video,
        robot_type="kaleido_standin",
        command_hint=command_hint,
    )


def record(
    task: str,
    positions: list[float],
    episodes_per_position: int,
    repo_id: str,
    root: str | None,
    keep_failures: bool = False,
    seed: int = 0,
    max_steps: int = 150,
    video: bool = True,
    tactile_mode: str = "touch_proximity",
    env_kwargs: dict | None = None,
    progress: bool = True,
    max_attempts_factor: int = 3,
    box_widths: list[float] | None = None,
    position_jitter: float = 0.0,
    tracker_log: str | os.PathLike | None = None,
) -> RecordSummary:
    """Record scripted demonstrations (see the module docstring).

    Args:
        task: gym task (``KaleidoBoxReorient-v8``, ``KaleidoBoxLift-v8`` or ``KaleidoBoxCarry-v8``) or its
            task name (``reorient``, ``lift``, ``carry``).
        positions: box positions p [m].
        episodes_per_position: demonstrations to keep per position.
        repo_id: dataset repo id (e.g. ``local/kaleido_box_reorient``).
        root: dataset folder (default: LeRobot's ``$HF_LEROBOT_HOME/<repo_id>``).
        keep_failures: also keep failed demonstrations.
        seed: base seed; episode k at a position uses operator seed ``seed + 1000 * position_index + k``.
        max_steps: episode length cap [env steps].
        video: store the head camera as video (else as PNG images).
        tactile_mode: ``touch_proximity`` or ``touch``.
        env_kwargs: extra env constructor arguments.
        progress: show a tqdm bar.
        max_attempts_factor: give up on a position after this many attempts per requested episode.
        box_widths: lift and carry only: box widths [m] (reset option ``box_width``), cycled over the kept
            episodes of each position (episode slot j uses ``box_widths[j % len(box_widths)]``); None: the env
            samples.
        position_jitter: the box of each attempt is placed at ``p + U(-position_jitter, position_jitter)``
            [m] (a human placing a box by hand), drawn from its own stream seeded by the operator seed; the
            episode still counts for its nominal position ``p`` (metadata ``box_position``, the placed one is
            ``placed_position``). 0 places every box exactly at ``p``.
        tracker_log: also write the human poses (actions) of the episodes this run keeps, in the order they
            are saved, as a tracker log at this path (:mod:`lerobot_tact.teleop.tracker_log`: 10 Hz, one
            message per step), for ``lerobot-tact tracker-replay``; None writes none.

    Returns:
        The run summary.
    """
    import gymnasium as gym
    from lerobot.utils.constants import HF_LEROBOT_HOME
    from tqdm import tqdm

    import lerobot_tact  # noqa: F401  (gym ids)
    from lerobot_tact.envs.registration import GYM_TASKS, TASK_GYM_IDS, gym_id
    from lerobot_tact.envs.timing import DEFAULT_CONTROL_HZ
    from lerobot_tact.teleop.scripted import BagHugOperator, LiftOperator, ReorientOperator, run_episode

    name = TASK_GYM_IDS.get(task, task).split("/", 1)[-1]
    kind = GYM_TASKS.get(name, (None,))[0]
    operators = {
        "reorient": ReorientOperator,
        "lift": LiftOperator,
        "carry": LiftOperator,
        "bag_hug": BagHugOperator,
    }
    if kind not in operators:
        raise TactError(
            f"scripted recording supports "
            f"{', '.join(n for n, (k, _) in GYM_TASKS.items() if k in operators)} "
            f"(or {', '.join(operators)}), got {task!r}"
        )
    if box_widths is not None:
        if kind not in ("lift", "carry"):
            raise TactError(f"box_widths applies to the lift and carry tasks only, got task {task!r}")
        box_widths = [float(w) for w in box_widths]
        if not box_widths:
            raise TactError("box_widths is empty; give at least one width [m] or None")
    operator_cls = operators[kind]
    if not (np.isfinite(position_jitter) and position_jitter >= 0.0):
        raise TactError(f"position_jitter must be a finite distance >= 0 [m], got {position_jitter!r}")
    if episodes_per_position < 1:
        raise TactError(f"episodes_per_position must be >= 1, got {episodes_per_position}")
    if max_steps < 1:
        raise TactError(f"max_steps must be >= 1 [env steps], got {max_steps}")
    root_path = pathlib.Path(root) if root else HF_LEROBOT_HOME / repo_id
    env = gym.make(gym_id(name), tactile_mode=tactile_mode, max_episode_steps=max_steps, **(env_kwargs or {}))
    base = env.unwrapped
    features = dataset_features(tactile_mode, obs_shape(base), video)
    try:
        store = open_dataset(
            repo_id, root_path, features, base.layout, video, command_hint="the same `lerobot-tact record`"
        )
    except BaseException:
        env.close()
        raise
    done = store.episode_rows
    # One controller rate per dataset (episodes recorded before control_hz existed ran at the default).
    rates = {e.get("control_hz", DEFAULT_CONTROL_HZ) for e in done}
    if rates - {base.control_hz}:
        store.close()
        env.close()
        raise TactError(
            f"the dataset at {root_path} was recorded with control_hz {sorted(rates)} [Hz]; this recording"
            f" runs at {base.control_hz} Hz: pass the same control_hz or another root"
        )
    log_writer = None
    if tracker_log is not None:
        from lerobot_tact.teleop.tracker_log import TrackerLogWriter

        try:
            log_writer = TrackerLogWriter(tracker_log, period=1.0 / FPS)
        except OSError as e:
            store.close()
            env.close()
            raise TactError(f"cannot write the tracker log {tracker_log}: {e}") from None
    summary = RecordSummary()
    first = store.num_episodes
    t0 = time.time()
    todo = sum(
        max(0, episodes_per_position - sum(1 for e in done if np.isclose(e["box_position"], p)))
        for p in positions
    )
    bar = tqdm(total=todo, desc="record", disable=not progress)
    try:
        with StopSignals():
            for pi, p in enumerate(positions):
                have = [e for e in done if np.isclose(e["box_position"], p)]
                tried = {e["operator_seed"] for e in have}
                k = 0
                stats = summary.per_position.setdefault(f"{p:+.2f}", {"kept": 0, "rejected": 0})
                while len(have) < episodes_per_position and k < max_attempts_factor * episodes_per_position:
                    op_seed = seed + 1000 * pi + k
                    k += 1
                    if op_seed in tried:
                        continue
                    operator = operator_cls(base, np.random.default_rng(op_seed))
                    placed = (
                        float(p) + float(np.random.default_rng((op_seed, 1)).uniform(-1, 1)) * position_jitter
                    )
                    options = {"box_position": placed}
                    if box_widths:
                        options["box_width"] = box_widths[len(have) % len(box_widths)]
                    steps, info = run_episode(env, operator, op_seed, options, max_steps)
                    frames = [frame_from_obs(obs, action, base.task_description) for obs, action in steps]
                    actions = [np.asarray(action, dtype=float) for _, action in steps]
                    summary.attempts += 1
                    ok = bool(info.get("is_success"))
                    if ok or keep_failures:
                        entry = {
                            "box_position": float(p),
                            "placed_position": placed,
                            **{k2: v for k2, v in base.episode_options.items() if k2 != "box_position"},
                            "operator_seed": op_seed,
                            "control_hz": base.control_hz,
                            "steps": len(frames),
                            "success": ok,
                            "failure_reason": info.get("failure_reason", ""),
                        }
                        entry = {"episode_index": store.save_episode(frames, entry), **entry}
                        if log_writer is not None:
                            log_writer.write(actions)
                        have.append(entry)
                        summary.kept += 1
                        stats["kept"] += 1
                        bar.update(1)
                    else:
                        summary.rejected += 1
                        stats["rejected"] += 1
    except KeyboardInterrupt as e:
        stop = e if isinstance(e, Interrupted) else Interrupted(signal.SIGINT)
        summary.kept = store.num_episodes - first  # a signal held during a save is raised once it is done
        stop.summary, stop.total_episodes, stop.root = summary, store.num_episodes, root_path
        raise stop from None
    finally:
        if log_writer is not None:
            log_writer.close()
        store.close()
        bar.close()
        env.close()
        summary.seconds = time.time() - t0
    return summary


def obs_shape(env) -> tuple[int, int, int]:
    """Head camera (H, W, 3) of an env."""
    return (*env.image_size, 3)
