"""``lerobot-tact teleop`` and ``lerobot-tact calibrate``: live tracker input over UDP.

``calibrate`` runs the three-posture procedure on the stream and saves a calibration JSON; ``teleop`` drives
the simulated robot from the stream in real time (10 Hz env steps), optionally recording each episode into a
LeRobotDataset. The message format is documented in :mod:`lerobot_tact.teleop.tracker_stream`.
"""

from __future__ import annotations

import argparse
import signal
import sys

from lerobot_tact.envs.registration import TASK_GYM_IDS
from lerobot_tact.envs.timing import DEFAULT_CONTROL_HZ
from lerobot_tact.teleop.display import KEY_HELP
from lerobot_tact.teleop.tracker_stream import DEFAULT_PORT

TELEOP_DESCRIPTION = f"""\
Drive the simulated robot from a tracker stream (UDP, see lerobot_tact/teleop/tracker_stream.py) in real time,
one 0.1 s env step per 0.1 s of wall clock; steps that end late are counted and reported, never hidden.

Without --display, each episode starts at once and runs until the env ends it (success, failure or
--max-steps); --episodes of them are recorded when --repo-id is given.

With --display, a MuJoCo viewer shows the robot, the box semi-transparent, the contacts (magenta points,
cyan force arrows) and the skin cells (green; blue when something is near; yellow to red when touched),
with an overlay: episodes kept, recording state, episode time, tracker gate (engaged / ramping / holding:
stale or jump), stream packet counts and real-time lag. The scene runs between episodes; the keys:
  Enter   start an episode (resets the scene, records from its first step)
  End     stop the episode and save it
  Delete  discard the episode in progress (and reset the scene)
  Home    reset the scene (while recording: the episode starts again)
  Insert  toggle the skin overlay
  ({KEY_HELP}; the viewer binds every letter key.)
The window needs a display: on a machine without one run `xvfb-run -a lerobot-tact teleop --display ...`;
MUJOCO_GL (egl/osmesa) only concerns the env's headless camera.

Without trackers: `lerobot-tact tracker-replay LOG` streams a recorded log (see `lerobot-tact record
--tracker-log`).
"""


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--host", default="127.0.0.1", help="address to listen on (0.0.0.0 for a LAN)")
    p.add_argument("--port", type=int, default=DEFAULT_PORT, help="UDP port")


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Add the ``teleop`` and ``calibrate`` subcommands."""
    c = subparsers.add_parser("calibrate", help="three-posture operator calibration from the tracker stream")
    _common(c)
    c.add_argument("--out", required=True, help="calibration JSON to write (use it as --calibration)")
    c.add_argument("--seconds", type=float, default=2.0, help="hold time per posture [s]")
    c.add_argument("--no-mirror", action="store_true", help="drive the robot unmirrored (default: mirrored)")
    c.set_defaults(_run=run_calibrate)

    p = subparsers.add_parser(
        "teleop",
        help="drive the simulated robot from a live tracker stream (UDP)",
        description=TELEOP_DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    _common(p)
    p.add_argument("--task", default=TASK_GYM_IDS["reorient"], help="gym task id")
    p.add_argument("--calibration", default=None, help="calibration JSON from `lerobot-tact calibrate`")
    p.add_argument("--box-position", type=float, default=0.0, help="box position p [m]")
    p.add_argument("--episodes", type=int, default=1, help="episodes to run")
    p.add_argument("--max-steps", type=int, default=300, help="episode length cap [env steps of 0.1 s]")
    p.add_argument("--repo-id", default=None, help="record into this LeRobotDataset (e.g. local/my_demos)")
    p.add_argument("--root", default=None, help="dataset folder")
    p.add_argument(
        "--display",
        action="store_true",
        help="open the operator display (a MuJoCo viewer window; needs a display: see below)",
    )
    p.add_argument(
        "--control-hz",
        type=int,
        default=DEFAULT_CONTROL_HZ,
        help="whole-body controller rate [Hz]: 500 (the paper's), 250, 100 or 50 (for a slow machine)",
    )
    return p


def run_calibrate(args) -> int:
    """Collect the three postures and save the calibration."""
    from lerobot_tact.teleop.calibration import calibration_from_samples, collect_posture_samples, robot_arms
    from lerobot_tact.teleop.tracker_stream import TrackerStreamReceiver

    rx = TrackerStreamReceiver(args.host, args.port)
    try:
        samples = collect_posture_samples(rx, seconds=args.seconds)
    finally:
        rx.close()
    cal = calibration_from_samples(samples, robot_arms(), mirror=not args.no_mirror)
    cal.save(args.out)
    print(f"calibration saved to {args.out}")
    return 0


def run(args) -> int:
    """The real-time loop (:class:`~lerobot_tact.teleop.live.LiveSession`), saving each kept episode.

    Each saved episode survives any kill (see :mod:`lerobot_tact.crash_safe`). Ctrl-C, SIGTERM and SIGHUP
    discard the episode in progress (or finish its save), print one line with the episodes kept and exit with
    ``128 + signal number``; rerunning with the same ``--root`` appends to the dataset.
    """
    from lerobot_tact.errors import TactError

    if args.episodes < 1:
        raise TactError(f"--episodes {args.episodes}; valid: an integer >= 1")
    if args.display:  # before the env is built: a missing display is the first thing to hear about
        from lerobot_tact.teleop.display import check_display

        check_display()
    import gymnasium as gym

    import lerobot_tact  # noqa: F401
    from lerobot_tact.crash_safe import Interrupted, StopSignals
    from lerobot_tact.envs.registration import gym_id
    from lerobot_tact.recording import dataset_features, obs_shape, open_dataset
    from lerobot_tact.teleop.live import LiveSession
    from lerobot_tact.teleop.tracker_stream import TrackerStreamReceiver

    env = gym.make(
        gym_id(args.task),
        calibration=args.calibration,
        max_episode_steps=args.max_steps,
        control_hz=args.control_hz,
    )
    base = env.unwrapped
    store = None
    if args.repo_id:
        import pathlib

        from lerobot.utils.constants import HF_LEROBOT_HOME

        root = pathlib.Path(args.root) if args.root else HF_LEROBOT_HOME / args.repo_id
        env.reset(seed=0)
        try:
            store = open_dataset(
                args.repo_id,
                root,
                dataset_features(image_shape=obs_shape(base)),
                base.layout,
                command_hint="the same `lerobot-tact teleop`",
            )
        except BaseException:
            env.close()
            raise
    try:
        rx = TrackerStreamReceiver(args.host, args.port)
    except BaseException:
        if store is not None:
            store.close()
        env.close()
        raise
    display = None
    print(f"teleop: listening on udp://{args.host}:{rx.port}; Ctrl-C stops (saved episodes are kept)")
    first = store.num_episodes if store is not None else 0
    session = None
    try:
        with StopSignals():
            if args.display:
                from lerobot_tact.teleop.display import KEY_HELP, LiveDisplay

                display = LiveDisplay()
                print(f"teleop: display open; keys: {KEY_HELP}")
            session = LiveSession(
                env,
                rx,
                args.episodes,
                store=store,
                box_position=args.box_position,
                display=display,
                row={"control_hz": base.control_hz},
            )
            session.run()
        _print_stream_summary(rx)
    except KeyboardInterrupt as e:
        if session is not None:
            _print_stream_summary(rx)  # before the last line, which says how the run ended
        name = e.name if isinstance(e, Interrupted) else "SIGINT"
        kept = ""
        if store is not None:  # a signal held during a save is raised once it is done: count from the store
            n = store.num_episodes
            kept = f"; {n} episodes kept in {store.root} ({n - first} saved by this run)"
        sys.stdout.flush()  # what was printed before comes before the last line
        print(f"teleop: stopped by {name}: the episode in progress is discarded{kept}", file=sys.stderr)
        return 128 + (e.signum if isinstance(e, Interrupted) else signal.SIGINT)
    finally:
        if display is not None:
            display.close()
        if store is not None:
            store.close()
        rx.close()
        env.close()
    return 0


def _print_stream_summary(rx) -> None:
    """One line: the datagrams the receiver took and dropped."""
    print(
        f"teleop: stream: {rx.n_received} packets received, {rx.n_malformed} malformed and "
        f"{rx.n_out_of_order} out of order dropped, {rx.n_restarts} sender restarts"
        + (f" (last error: {rx.last_error})" if rx.last_error else ""),
        flush=True,
    )
