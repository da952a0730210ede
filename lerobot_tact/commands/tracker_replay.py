r"""``lerobot-tact tracker-replay``: stream a recorded tracker log over UDP, to run teleop without trackers.

The log is JSON lines, one tracker message per line (:mod:`lerobot_tact.teleop.tracker_log`), sent at its
original rate. ``lerobot-tact record --tracker-log FILE`` writes one from the scripted operator::

    lerobot-tact record --task=lerobot_tact/KaleidoBoxReorient-v8 --positions=0 --episodes-per-position=2 \
        --repo-id=local/scripted --tracker-log=reorient.jsonl
    lerobot-tact tracker-replay reorient.jsonl &
    lerobot-tact teleop --display --episodes=2 --repo-id=local/replayed
"""

from __future__ import annotations

import argparse

from lerobot_tact.teleop.tracker_stream import DEFAULT_PORT


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Add the ``tracker-replay`` subcommand."""
    p = subparsers.add_parser(
        "tracker-replay",
        help="stream a recorded tracker log (JSON lines) over UDP at its original rate",
        description=__doc__.split("\n\n")[0],
    )
    p.add_argument("log", help="tracker log: one tracker message (JSON) per line")
    p.add_argument("--host", default="127.0.0.1", help="address of the teleop receiver")
    p.add_argument("--port", type=int, default=DEFAULT_PORT, help="its UDP port")
    p.add_argument("--speed", type=float, default=1.0, help="time scale (2: twice as fast)")
    p.add_argument("--loops", type=int, default=1, help="times to stream the log")
    return p


def run(args) -> int:
    """Stream until the log ends (Ctrl-C stops)."""
    from lerobot_tact.teleop.tracker_log import read_log, replay

    log = read_log(args.log)
    length = log[-1][0] - log[0][0]
    print(
        f"tracker-replay: {len(log)} messages over {length:.1f} s to udp://{args.host}:{args.port}"
        f" (x{args.speed:g}, {args.loops} loop{'s' * (args.loops != 1)}); Ctrl-C stops"
    )
    try:
        sent = replay(args.log, args.host, args.port, args.speed, args.loops)
    except KeyboardInterrupt:
        print("tracker-replay: stopped")
        return 130
    print(f"tracker-replay: {sent} messages sent")
    return 0
