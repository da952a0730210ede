"""The three-posture operator calibration (HRC): arms held straight forward, sideways and up.

For each posture the operator holds still while samples stream in; the elbow and wrist samples (relative to
the human waist) of all three postures go to
:meth:`~lerobot_tact.controllers.retargeting.Calibration.calibrate` (shoulder centre as the least-squares
intersection of the elbow-wrist lines, rotation by orthogonal Procrustes, upper/lower arm scale ratios).
"""

from __future__ import annotations

import time

import numpy as np

from lerobot_tact.controllers.retargeting import Calibration
from lerobot_tact.errors import TactError
from lerobot_tact.features import ACT_L_ELBOW, ACT_L_WRIST, ACT_R_ELBOW, ACT_R_WRIST

POSTURES = ("forward", "sideways", "up")
"""The reference postures, in the order they are asked for."""

INSTRUCTIONS = {
    "forward": "both arms straight forward, horizontal",
    "sideways": "both arms straight out to the sides, horizontal",
    "up": "both arms straight up",
}


def collect_posture_samples(
    receiver,
    seconds: float = 2.0,
    countdown: float = 3.0,
    prompt=print,
    clock=time.monotonic,
    sleep=time.sleep,
) -> dict[str, list[np.ndarray]]:
    """Ask for each posture, wait ``countdown``, then collect (26,) samples for ``seconds``.

    Raises:
        TactError: when fewer than 5 samples arrived for a posture (is the sender running?).
    """
    out = {}
    for name in POSTURES:
        prompt(f"calibration: hold {INSTRUCTIONS[name]} (starting in {countdown:.0f} s)")
        sleep(countdown)
        receiver.poll()  # drop what arrived while moving into the posture
        samples, end = [], clock() + seconds
        while clock() < end:
            got = receiver.poll()
            if got is not None:
                samples.append(got[1])
            sleep(0.005)
        if len(samples) < 5:
            raise TactError(
                f"calibration: only {len(samples)} tracker samples in {seconds} s for '{name}'; "
                "is the sender streaming to this port?"
            )
        out[name] = samples
        prompt(f"calibration: '{name}' recorded ({len(samples)} samples)")
    return out


def calibration_from_samples(
    samples: dict[str, list[np.ndarray]], robot_arms, mirror: bool = True
) -> Calibration:
    """The calibration from (26,) samples of each posture (see :func:`collect_posture_samples`)."""
    missing = [p for p in POSTURES if p not in samples]
    if missing:
        raise TactError(f"calibration: missing postures {missing}; needed: {', '.join(POSTURES)}")
    postures = {"left": {}, "right": {}}
    for name in POSTURES:
        a = np.asarray(samples[name], dtype=float)
        postures["left"][name] = (a[:, ACT_L_ELBOW], a[:, ACT_L_WRIST])
        postures["right"][name] = (a[:, ACT_R_ELBOW], a[:, ACT_R_WRIST])
    return Calibration.calibrate(postures, robot_arms, mirror=mirror)


def robot_arms():
    """The robot's arm models (shoulder centres, segment lengths) from the ``stand`` keyframe."""
    from lerobot_tact.controllers.whole_body_controller import robot_arm_models
    from lerobot_tact.envs.scene import robot_only_model

    model = robot_only_model()
    return robot_arm_models(model, model.key_qpos[0])
