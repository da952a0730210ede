r"""Stream SteamVR / VIVE tracker poses to ``lerobot-tact teleop`` over UDP (optional ``openvr`` dependency).

    pip install openvr
    python -m lerobot_tact.teleop.vive_sender --waist LHR-AAAA --left-elbow LHR-BBBB --left-wrist LHR-CCCC \
        --right-elbow LHR-DDDD --right-wrist LHR-EEEE \
        [--left-controller LHR-FFFF --right-controller LHR-GGGG] [--host 127.0.0.1 --port 5005 --rate 90]

Trackers are picked by serial number (``--list`` prints the connected devices). The grip triggers come from
the controllers' trigger axis (1.0 = released = open when no controller is given). Wrist trackers must be
mounted so that the tracker's x axis runs along the forearm away from the elbow, or pass ``--wrist-offset``
(roll, pitch, yaw in degrees) that rotates the tracker frame into that convention.
"""

from __future__ import annotations

import argparse
import socket
import sys
import time

import numpy as np
from scipy.spatial.transform import Rotation

from lerobot_tact.errors import TactError
from lerobot_tact.teleop.tracker_stream import DEFAULT_PORT, encode_message

ROLES = ("waist", "left_elbow", "left_wrist", "right_elbow", "right_wrist")


def _openvr():
    try:
        import openvr
    except ImportError:
        raise TactError(
            "the VIVE sender needs pyopenvr: pip install openvr (and a running SteamVR)"
        ) from None
    return openvr


def _pose(m) -> tuple[np.ndarray, np.ndarray]:
    """OpenVR 3x4 device-to-absolute matrix -> (pos, quat [w, x, y, z])."""
    M = np.array([[m[i][j] for j in range(4)] for i in range(3)])
    x, y, z, w = Rotation.from_matrix(M[:, :3]).as_quat()
    return M[:, 3], np.array([w, x, y, z])


def main(argv: list[str] | None = None) -> int:
    """Parse the arguments and stream until Ctrl-C."""
    p = argparse.ArgumentParser(
        prog="python -m lerobot_tact.teleop.vive_sender", description=__doc__.split("\n")[0]
    )
    for r in ROLES:
        p.add_argument(f"--{r.replace('_', '-')}", default=None, help=f"serial number of the {r} tracker")
    p.add_argument("--left-controller", default=None, help="serial of the controller whose trigger is l_grip")
    p.add_argument(
        "--right-controller", default=None, help="serial of the controller whose trigger is r_grip"
    )
    p.add_argument(
        "--wrist-offset", type=float, nargs=3, default=(0.0, 0.0, 0.0), help="roll pitch yaw [deg]"
    )
    p.add_argument("--host", default="127.0.0.1")
    p.add_argument("--port", type=int, default=DEFAULT_PORT)
    p.add_argument("--rate", type=float, default=90.0, help="send rate [Hz] (30-120)")
    p.add_argument("--list", action="store_true", help="list connected devices and exit")
    args = p.parse_args(argv)
    openvr = _openvr()
    vr = openvr.init(openvr.VRApplication_Other)
    try:
        serials = {}
        for i in range(openvr.k_unMaxTrackedDeviceCount):
            if vr.isTrackedDeviceConnected(i):
                serials[vr.getStringTrackedDeviceProperty(i, openvr.Prop_SerialNumber_String)] = i
        if args.list:
            for s, i in serials.items():
                print(f"{i}: {s}")
            return 0
        index = {}
        for r in ROLES:
            serial = getattr(args, r)
            if serial not in serials:
                raise TactError(
                    f"--{r.replace('_', '-')} {serial!r} not connected; connected: {sorted(serials)}"
                )
            index[r] = serials[serial]
        triggers = {s: serials.get(getattr(args, f"{s}_controller")) for s in ("left", "right")}
        offset = Rotation.from_euler("xyz", args.wrist_offset, degrees=True)
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        t0 = time.monotonic()
        print(f"streaming to udp://{args.host}:{args.port} at {args.rate:.0f} Hz; Ctrl-C stops")
        while True:
            poses = vr.getDeviceToAbsoluteTrackingPose(
                openvr.TrackingUniverseStanding, 0, openvr.k_unMaxTrackedDeviceCount
            )
            got = {
                r: _pose(poses[i].mDeviceToAbsoluteTracking)
                for r, i in index.items()
                if poses[i].bPoseIsValid
            }
            if len(got) == len(ROLES):
                wrists = {}
                for s in ("left", "right"):
                    pos, (w, x, y, z) = got[f"{s}_wrist"]
                    q = (Rotation.from_quat([x, y, z, w]) * offset).as_quat()
                    wrists[s] = (pos, [q[3], q[0], q[1], q[2]])
                grips = {}
                for s, i in triggers.items():
                    if i is not None:
                        _, state = vr.getControllerState(i)
                        grips[s] = 1.0 - float(state.rAxis[1].x)  # trigger pressed = gripper closed
                msg = encode_message(
                    time.monotonic() - t0,
                    got["waist"],
                    {s: got[f"{s}_elbow"][0] for s in ("left", "right")},
                    wrists,
                    grips,
                )
                sock.sendto(msg, (args.host, args.port))
            time.sleep(1.0 / args.rate)
    except KeyboardInterrupt:
        return 0
    finally:
        openvr.shutdown()


if __name__ == "__main__":
    try:
        sys.exit(main())
    except TactError as e:
        print(f"vive_sender: error: {e}", file=sys.stderr)
        sys.exit(2)
