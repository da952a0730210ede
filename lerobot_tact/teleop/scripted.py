"""Scripted operators: reproducible virtual teleoperators that produce *human* tracker poses.

A scripted operator plans the robot's elbow/wrist motion in the robot's waist (pelvis) frame from what a human
operator sees (the true box pose), then turns the plan into the human arm poses that would produce it through
the env's own retargeting (``Retargeter.inverse_map``: the same calibration and mirroring a real operator goes
through; the env then applies the 0.16 s lag). The recorded action is therefore exactly what the paper
records: the human's elbow and wrist poses relative to the human waist.

Human-like variation comes from the operator's ``np.random.Generator``: per-episode timing jitter and path
offsets, and tracker noise on every sample.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from lerobot_tact.controllers.retargeting import ArmTarget, ArmTargets
from lerobot_tact.errors import TactError

TRACKER_NOISE = 0.002
"""Standard deviation of the tracker position noise [m] (VIVE trackers: about 2 mm)."""

SIDE_NAMES = {"l": "left", "r": "right"}

PUSH_EXTRA_TIME = 1.5
"""How long the operator keeps pushing past the planned push time while the box has not tipped over [s]."""


def _smooth(u: float) -> float:
    u = min(max(u, 0.0), 1.0)
    return u * u * (3.0 - 2.0 * u)


def _slerp(r0: np.ndarray, r1: np.ndarray, u: float) -> np.ndarray:
    """Rotation a fraction ``u`` of the way from ``r0`` to ``r1`` (about the fixed axis of ``r0.T @ r1``)."""
    from scipy.spatial.transform import Rotation

    rel = Rotation.from_matrix(r0.T @ r1).as_rotvec()
    return r0 @ Rotation.from_rotvec(u * rel).as_matrix()


ELBOW_DOWN_OUT = (-0.2, 0.6, -1.0)
"""Default elbow hint (x, y of the left arm, z) in the pelvis frame: down, out and a little back."""

ELBOW_DOWN = (0.0, 0.3, -1.0)
"""Elbow hint for reaching forward at chest height: the elbow hangs below the shoulder-wrist line."""


def _through(a: np.ndarray, b: np.ndarray, c: np.ndarray, u: float, split: float) -> np.ndarray:
    """Smooth path a -> b over the first ``split`` of u in [0, 1], then b -> c."""
    if u < split:
        return a + _smooth(u / split) * (b - a)
    return b + _smooth((u - split) / (1.0 - split)) * (c - b)


def elbow_position(
    shoulder: np.ndarray,
    wrist: np.ndarray,
    upper: float,
    fore: float,
    side: str,
    hint: tuple[float, float, float] = ELBOW_DOWN_OUT,
) -> np.ndarray:
    """Elbow on the two-sphere circle between shoulder and wrist, nearest the ``hint`` direction.

    ``hint`` is given for the left arm; its y is mirrored for the right arm (``side`` ``"r"``).
    """
    d = wrist - shoulder
    dist = float(np.clip(np.linalg.norm(d), 1e-6, upper + fore - 1e-4))
    u = d / np.linalg.norm(d)
    a = (upper**2 - fore**2 + dist**2) / (2 * dist)
    r = np.sqrt(max(upper**2 - a**2, 0.0))
    h = np.array(hint) * np.array([1.0, 1.0 if side == "l" else -1.0, 1.0])
    perp = h - (h @ u) * u
    perp /= np.linalg.norm(perp)
    return shoulder + a * u + r * perp


class ScriptedOperator:
    """Base of the scripted operators: plans robot arm targets, emits the human action that produces them.

    Subclasses draw their per-episode plan in ``reset`` and implement ``robot_targets(t)``.

    Args:
        env: the (unwrapped) ``KaleidoBoxEnv`` whose controller's retargeter and robot arm models are used.
        rng: source of the human variation.
    """

    def __init__(self, env, rng: np.random.Generator):
        self.env = env
        self.rng = rng
        self.plan = None

    def reset(self) -> None:
        """Draw this episode's human variation."""
        raise NotImplementedError

    def robot_targets(self, t: float) -> ArmTargets:
        """The planned robot elbow/wrist targets at time ``t`` [s] since the episode start (pelvis frame)."""
        raise NotImplementedError

    def act(self, t: float) -> np.ndarray:
        """The human action (26,) at time ``t``: the plan through inverse retargeting, plus tracker noise."""
        targets = self.robot_targets(t)
        action = self.env.controller.retargeter.inverse_map(targets)
        noise = np.zeros_like(action)
        pos = np.r_[0:6, 12:18]
        noise[pos] = self.rng.normal(0.0, TRACKER_NOISE, size=pos.size)
        return (action + noise).astype(np.float32)


@dataclasses.dataclass(frozen=True)
class ReorientPlan:
    """Per-episode plan parameters of the reorientation operator (times [s], distances [m], angles [rad])."""

    t_approach: float
    t_contact: float
    t_push: float
    t_lower: float
    t_release: float
    t_withdraw: float
    push_gap: float
    catch_gap: float
    press_depth: float
    push_margin: float
    catch_margin: float
    x_in: float
    push_angle: float
    catch_lead: float
    release_angle: float
    offset: np.ndarray


class ReorientOperator(ScriptedOperator):
    """Virtual operator for ``KaleidoBoxReorient``: tip the box sideways with one arm, catch with the other.

    The arm on the box's side (the left one for p >= ``PUSHER_SWITCH_P``, else the right one) pushes the
    upper part of the box's outer side face with the skin of its wrist, so the box tips over its inner
    bottom edge toward the other arm; the other arm waits beside the inner side face near the top, keeps a
    little ahead of the tipping face while the box is pushed, then carries the falling box on its wrist
    skin down to a release angle, slides out past the box's top end and lets it settle on its side.

    Phases: approach (both wrists in front of their side faces, then beside them), contact (the pusher's
    wrist pressed ``press_depth`` onto the outer face), push (the pusher follows the tipping arc of its
    contact point up to ``push_angle``, and on for up to ``PUSH_EXTRA_TIME`` while the box has not tipped:
    a human would), lower and release (the catcher), withdraw (both arms back to rest).

    The plan uses the box pose first seen, frozen in the pelvis frame, and the box size (``env.model``),
    so it works for every box size scale. Arms reach the box's near half (``x_in`` behind its near face):
    the arms are short for a box 0.34 m ahead. Elbows hang below the shoulder-wrist line; hands point
    forward so they pass beside the box.

    Args:
        env: the (unwrapped) ``KaleidoBoxEnv`` whose controller's retargeter and robot arm models are used.
        rng: source of the human variation.
    """

    WRIST_SKIN_RADIUS = 0.044
    """Wrist capsule radius plus the taxel offset: the skin surface's distance from the wrist axis [m]."""

    PUSHER_SWITCH_P = -0.05
    """Boxes at p >= this [m] are pushed by the left arm, others by the right; between the training positions,
    so every demonstration at one position uses the same arm."""

    TIPPED_ANGLE = 30.0
    """Box tilt past which the push is over [deg] (the box tips over on its own past 17 degrees)."""

    plan: ReorientPlan | None

    def reset(self) -> None:
        """Draw this episode's human variation."""
        rng = self.rng
        jit = lambda: float(rng.uniform(0.85, 1.15))  # noqa: E731
        uni = lambda lo, hi: float(rng.uniform(lo, hi))  # noqa: E731
        t_approach = 2.0 * jit()
        t_contact = t_approach + 1.0 * jit()
        self.plan = ReorientPlan(
            t_approach=t_approach,
            t_contact=t_contact,
            t_push=t_contact + 2.0 * jit(),
            t_lower=1.5 * jit(),
            t_release=0.6 * jit(),
            t_withdraw=1.5 * jit(),
            push_gap=uni(0.04, 0.06),
            catch_gap=uni(0.015, 0.03),
            press_depth=uni(0.004, 0.010),
            push_margin=uni(0.04, 0.07),
            catch_margin=uni(0.05, 0.08),
            x_in=uni(0.015, 0.03),
            push_angle=np.deg2rad(uni(28.0, 34.0)),
            catch_lead=np.deg2rad(uni(6.0, 10.0)),
            release_angle=np.deg2rad(uni(38.0, 44.0)),
            offset=rng.normal(0.0, 0.008, size=3),
        )
        self._box0 = None
        self._pushed_at: float | None = None
        self._phase_start: dict[str, tuple] = {}
        self._last_wrist: dict[str, np.ndarray] = {}
        self._catch_angle = 0.0

    def _box_in_pelvis(self) -> tuple[np.ndarray, np.ndarray, float, float]:
        """Box centre as first seen (pelvis frame), half sizes, first world y, and its tilt now [deg]."""
        env = self.env
        d = env.data
        pel = d.body("pelvis")
        box = d.body("box")
        if self._box0 is None:
            centre = pel.xmat.reshape(3, 3).T @ (box.xpos - pel.xpos)
            half = env.model.geom_size[env.model.geom("box").id].copy()
            self._box0 = (centre, half, float(box.xpos[1]))
        tilt = float(np.degrees(np.arccos(np.clip(box.xmat.reshape(3, 3)[2, 2], -1.0, 1.0))))
        centre, half, y_world = self._box0
        return centre.copy(), half, y_world, tilt

    def robot_targets(self, t: float) -> ArmTargets:
        """The planned robot elbow/wrist targets at time ``t`` [s] since the episode start (pelvis frame)."""
        if self.plan is None:
            raise TactError("call reset() before asking the operator for targets")
        pl = self.plan
        ctrl = self.env.controller
        centre, half, y_world, tilt = self._box_in_pelvis()
        if self._pushed_at is None and (tilt > self.TIPPED_ANGLE or t >= pl.t_push + PUSH_EXTRA_TIME):
            self._pushed_at = t
        pusher = "l" if y_world >= self.PUSHER_SWITCH_P else "r"
        toward = -1.0 if pusher == "l" else 1.0  # the box top moves toward `toward` * y
        pivot_y = centre[1] + toward * half[1]  # the inner bottom edge (the other arm's side) it tips over
        table_z = centre[2] - half[2]
        x = centre[0] - half[0] + pl.x_in

        def on_arc(a: float, b: float, angle: float) -> np.ndarray:
            """Point (a along the tipping direction, b up) from the pivot edge, the box tipped by angle."""
            along = a * np.cos(angle) + b * np.sin(angle)
            up = -a * np.sin(angle) + b * np.cos(angle)
            return np.array([x, pivot_y + toward * along, table_z + up]) + pl.offset

        r = self.WRIST_SKIN_RADIUS
        outer = 2 * half[1]  # the pusher's face, from the pivot edge
        if self._pushed_at is None:
            u = max(t - pl.t_contact, 0.0) / (pl.t_push - pl.t_contact)
            push = pl.push_angle * (_smooth(u) if u <= 1.0 else u)
        rest = ctrl.retargeter.map(ctrl.rest_action)
        sides = {}
        for s in ("l", "r"):
            side = SIDE_NAMES[s]
            rest_w = rest.side(side).wrist
            if s == pusher:
                height = 2 * half[2] - pl.push_margin
                pre = on_arc(-(outer + r + pl.push_gap), height, 0.0)
                touch = on_arc(-(outer + r - pl.press_depth), height, 0.0)
            else:
                height = 2 * half[2] - pl.catch_margin
                pre = touch = on_arc(r + pl.catch_gap, height, 0.0)
            front = pre + np.array([-0.12, 0.0, 0.03])  # in front of the face: reach in past the near edge
            if t < pl.t_approach / 2:
                w = rest_w + _smooth(2 * t / pl.t_approach) * (front - rest_w)
            elif t < pl.t_approach:
                w = front + _smooth(2 * t / pl.t_approach - 1) * (pre - front)
            elif t < pl.t_contact:
                w = pre + _smooth((t - pl.t_approach) / (pl.t_contact - pl.t_approach)) * (touch - pre)
            elif s == pusher:
                if self._pushed_at is None:
                    w = on_arc(-(outer + r - pl.press_depth), height, push)
                else:  # back off the face, then to rest
                    t0, start = self._phase_start.setdefault(s, (t, self._last_wrist.get(s, touch)))
                    back = start + np.array([0.0, -toward * 0.08, 0.04])
                    u = (t - t0) / pl.t_withdraw
                    w = _through(start, back, rest_w, u, 0.4)
            elif self._pushed_at is None:  # keep just ahead of the tipping face
                self._catch_angle = push + pl.catch_lead
                w = on_arc(r + pl.catch_gap, height, self._catch_angle)
            else:  # carry the falling box down to the release angle, slide out past its top end, to rest
                t0, angle0 = self._phase_start.setdefault(s, (t, self._catch_angle))
                u = (t - t0) / pl.t_lower
                angle = angle0 + _smooth(u) * max(pl.release_angle - angle0, 0.0)
                w = on_arc(r + pl.catch_gap, height, angle)
                if u > 1.0:
                    along_face = np.array([0.0, toward * np.sin(angle), np.cos(angle)])
                    out = 0.14 * along_face + [0.0, toward * 0.03, 0.0]
                    v = (t - t0 - pl.t_lower) / (pl.t_release + pl.t_withdraw)
                    w = _through(w, w + out, rest_w, v, pl.t_release / (pl.t_release + pl.t_withdraw))
            self._last_wrist[s] = w
            arm = ctrl.robot_arms[side]
            elbow = elbow_position(
                np.asarray(arm.shoulder), w, arm.upper_arm_length, arm.forearm_length, s, hint=ELBOW_DOWN
            )
            sides[side] = ArmTarget(elbow=elbow, wrist=w, wrist_rot=np.eye(3), gripper_opening=np.array(1.0))
        return ArmTargets(**sides)


@dataclasses.dataclass(frozen=True)
class LiftPlan:
    """Per-episode plan parameters of the lift operator (times [s], distances [m], angles [rad])."""

    t_reach: float
    t_close: float
    t_squeeze: float
    t_lift: float
    open_gap: float
    press_depth: float
    lift_height: float
    grasp_drop: float
    forearm_slope: float
    wrist_ahead: float
    hand_flare: float
    hand_roll: float
    offset: np.ndarray


class LiftOperator(ScriptedOperator):
    """Virtual operator for ``KaleidoBoxLift``: hug the box between the forearms/wrists, squeeze, lift, hold.

    Phases: reach (both arms forward beside the box's side faces, the torso leaning over the table, forearms
    sloping down across the upper part of the faces), close (forearms and wrists moved in against the two side
    faces and pressed ``press_depth`` into the sponge: the skin-covered parts carry the squeeze, the tactile
    admittance keeps it gentle), squeeze (a short settle of the grip), lift (the arms raised straight up as
    they are at the grip), hold (kept there until the episode ends; in ``carry`` fixed to the body once the
    env starts the walk, as a person carrying a box holds it against themselves). The hands have no skin:
    each is turned edge-on to the face and yawed slightly in, so it only stops the held box from pivoting
    forward about the forearm contacts. The plan uses the box pose first seen (world-fixed, re-expressed in
    the swaying pelvis frame) and its size (``env.model`` geom size of the box), so it works for every lift
    box width.

    Args:
        env: the (unwrapped) ``KaleidoBoxEnv`` whose controller's retargeter and robot arm models are used.
        rng: source of the human variation.
        squeeze: scale of the press depth (> 0; 1: the grip for the paper's 0.4 kg fragile box). A heavier
            box needs a firmer grip, as a person's: 1.4 carried a 1 kg box (env option ``box_mass=1.0``)
            through the carry walk in 6 of 6 tries, 1.0 in 5 of 9.
    """

    SKIN_RADIUS = 0.049
    """Forearm capsule radius plus the taxel offset: the skin surface's distance from the forearm axis [m]."""

    plan: LiftPlan | None

    def __init__(self, env, rng: np.random.Generator, squeeze: float = 1.0):
        super().__init__(env, rng)
        if not (math.isfinite(squeeze) and squeeze > 0.0):
            raise TactError(f"squeeze = {squeeze!r}; valid: a finite number > 0 (1: the fragile box's grip)")
        self.squeeze = float(squeeze)

    def reset(self) -> None:
        """Draw this episode's human variation."""
        rng = self.rng
        jit = lambda: float(rng.uniform(0.85, 1.15))  # noqa: E731
        t_reach = 3.2 * jit()
        t_close = t_reach + 1.5 * jit()
        t_squeeze = t_close + 0.6 * jit()
        self.plan = LiftPlan(
            t_reach=t_reach,
            t_close=t_close,
            t_squeeze=t_squeeze,
            t_lift=t_squeeze + 2.0 * jit(),
            open_gap=float(rng.uniform(0.06, 0.08)),
            press_depth=self.squeeze * float(rng.uniform(0.022, 0.028)),
            lift_height=float(rng.uniform(0.19, 0.21)),
            grasp_drop=float(rng.uniform(0.025, 0.035)),
            forearm_slope=float(np.deg2rad(rng.uniform(45.0, 55.0))),
            wrist_ahead=float(rng.uniform(0.02, 0.04)),
            hand_flare=float(rng.uniform(0.10, 0.16)),
            hand_roll=float(np.deg2rad(rng.uniform(85.0, 95.0))),
            offset=np.r_[rng.normal(0.0, 0.008, size=2), rng.normal(0.0, 0.005)],
        )
        self._box0 = None
        self._grip: dict[str, dict[str, np.ndarray]] = {}

    def _box_in_pelvis(self):
        """The box centre as first seen, in the current pelvis frame, and its half sizes.

        The first sight is kept in the world (the box stands still until touched): the pelvis sways back as
        the torso leans over the table, and a plan frozen in the pelvis frame would drift back with it.
        """
        env = self.env
        d = env.data
        if self._box0 is None:
            self._box0 = (d.body("box").xpos.copy(), env.model.geom_size[env.model.geom("box").id].copy())
        pel = d.body("pelvis")
        R = pel.xmat.reshape(3, 3)
        return R.T @ (self._box0[0] - pel.xpos), self._box0[1]

    def _site_world(self, name: str) -> np.ndarray:
        return self.env.data.site(name).xpos.copy()

    def _to_pelvis(self, p: np.ndarray) -> np.ndarray:
        pel = self.env.data.body("pelvis")
        return pel.xmat.reshape(3, 3).T @ (p - pel.xpos)

    def robot_targets(self, t: float) -> ArmTargets:
        """The planned robot elbow/wrist targets at time ``t`` [s] since the episode start (pelvis frame)."""
        if self.plan is None:
            raise TactError("call reset() before asking the operator for targets")
        pl = self.plan
        ctrl = self.env.controller
        centre, half = self._box_in_pelvis()
        rest = ctrl.retargeter.map(ctrl.rest_action)
        fore = np.array([np.cos(pl.forearm_slope), 0.0, -np.sin(pl.forearm_slope)])  # elbow -> wrist
        sides = {}
        for s in ("l", "r"):
            side = SIDE_NAMES[s]
            arm = ctrl.robot_arms[side]
            ysign = 1.0 if s == "l" else -1.0
            off = pl.offset * np.array([1.0, ysign, 1.0])
            wrist_grasp = (
                np.array([centre[0] + pl.wrist_ahead, 0.0, centre[2] + half[2] - pl.grasp_drop]) + off
            )
            elbow_grasp = wrist_grasp - arm.forearm_length * fore
            y_open = ysign * (half[1] + self.SKIN_RADIUS + pl.open_gap)
            y_press = ysign * (half[1] + self.SKIN_RADIUS - pl.press_depth)
            lift = np.array([0.0, 0.0, pl.lift_height])
            rest_t = rest.side(side)
            if t < pl.t_reach:  # forward beside the box, leaning over the table
                u = _smooth(t / pl.t_reach)
                y = centre[1] + y_open
                w = rest_t.wrist + u * (wrist_grasp + [0, y, 0] - rest_t.wrist)
                e = rest_t.elbow + u * (elbow_grasp + [0, y, 0] - rest_t.elbow)
            elif t < pl.t_squeeze:
                u = _smooth((t - pl.t_reach) / (pl.t_close - pl.t_reach))
                y = centre[1] + y_open + u * (y_press - y_open)
                w = wrist_grasp + [0, y, 0]
                e = elbow_grasp + [0, y, 0]
            else:
                # Lift the arms as they are when the grip is made (the leaning robot may not quite reach the
                # planned pose): keep the forearms' slope, so the pinched box is not rotated with them, and
                # keep the inward press that makes the squeeze.
                if s not in self._grip:
                    self._grip[s] = {k: self._site_world(f"{s}_{k}") for k in ("elbow", "wrist")}
                v = _smooth((t - pl.t_squeeze) / (pl.t_lift - pl.t_squeeze))
                y = centre[1] + y_press
                if "held" in self._grip[s]:  # carry: the walk has started, hold the box against the body
                    e, w = (p.copy() for p in self._grip[s]["held"])
                else:
                    w = self._to_pelvis(self._grip[s]["wrist"]) + v * lift
                    e = self._to_pelvis(self._grip[s]["elbow"]) + v * lift
                    w[1], e[1] = y, y
                    if self.env.task_name == "carry" and self.env.controller.is_walking:
                        self._grip[s]["held"] = (e.copy(), w.copy())
            # The hand continues the forearm, edge-on to the face (finger side away) and yawed slightly in:
            # it has no skin and stays clear of the face unless the held box starts to pivot forward about
            # the forearm contacts, which it then stops.
            x_ax = fore + np.array([0.0, -ysign * pl.hand_flare, 0.0])
            x_ax /= np.linalg.norm(x_ax)
            z_ax = np.array([0.0, ysign * np.sin(pl.hand_roll), np.cos(pl.hand_roll)])  # finger side away
            z_ax = z_ax - (z_ax @ x_ax) * x_ax
            z_ax /= np.linalg.norm(z_ax)
            rot = np.column_stack([x_ax, np.cross(z_ax, x_ax), z_ax])
            if t < pl.t_reach:  # turn the hand over on the way, not at once
                rot = _slerp(rest_t.wrist_rot, rot, _smooth(t / pl.t_reach))
            sides[side] = ArmTarget(elbow=e, wrist=w, wrist_rot=rot, gripper_opening=np.array(0.0))
        return ArmTargets(**sides)


def box_pose(env) -> tuple[np.ndarray, np.ndarray]:
    """World position and rotation matrix of the box (what a human operator sees)."""
    b = env.data.body("box")
    return b.xpos.copy(), b.xmat.reshape(3, 3).copy()


def run_episode(env, operator, seed: int, options: dict | None = None, max_steps: int | None = None):
    """Run one scripted episode; returns (frames list of (obs, action), final info)."""
    obs, info = env.reset(seed=seed, options=options)
    operator.reset()
    frames = []
    steps = max_steps or 300
    for k in range(steps):
        action = operator.act(k * 0.1)
        frames.append((obs, action))
        obs, _, term, trunc, info = env.step(action)
        if term or trunc:
            break
    return frames, info
