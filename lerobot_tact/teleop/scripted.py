"""Scripted operators: reproducible virtual teleoperators that produce *human* tracker poses.

A scripted operator plans the robot's elbow/wrist motion in the robot's waist (pelvis) frame, then turns the
plan into the human arm poses that would produce it through the env's own retargeting
(``Retargeter.inverse_map``: the same calibration and mirroring a real operator goes through; the env then
applies the 0.16 s lag). The recorded action is therefore exactly what the paper records: the human's elbow
and wrist poses relative to the human waist.

The operators stand in for the paper's human operator, who watched the MuJoCo display with the object drawn
semi-transparent and the contacts marked, and reacted to contact. So they see the box once, with a person's
error (``perceive_box``), and from then on act on what the robot's skin feels (``TouchSense``): they approach
until the skin reports the expected contact, move from phase to phase by touch, regulate their press by the
touch level and recover when the box slips or falls back. What a demonstration does therefore depends on the
tactile signal, as the paper's demonstrations did.

Human-like variation comes from the operator's ``np.random.Generator``: the judgement of the box, per-episode
timing jitter and path parameters, and tracker noise on every sample.
"""

from __future__ import annotations

import dataclasses
import math

import mujoco
import numpy as np

from lerobot_tact.controllers.retargeting import ArmTarget, ArmTargets
from lerobot_tact.envs import names
from lerobot_tact.envs.names import SIDE_NAMES
from lerobot_tact.envs.skin import TOUCH_CONTACT_THRESHOLD
from lerobot_tact.envs.tasks import bag_lobes
from lerobot_tact.errors import TactError
from lerobot_tact.features import (
    ACT_L_ELBOW,
    ACT_L_WRIST,
    ACT_R_ELBOW,
    ACT_R_WRIST,
    ENV_TACTILE_KEY,
)

TRACKER_NOISE = 0.002
"""Standard deviation of the tracker position noise [m] (VIVE trackers: about 2 mm)."""

POSITION_DIMS = np.r_[ACT_L_ELBOW, ACT_L_WRIST, ACT_R_ELBOW, ACT_R_WRIST]
"""The action's elbow and wrist positions (both arms): where the tracker noise goes."""

REORIENT_PUSH_TOUCH = 1.8
"""Touch level [kPa, summed over the pushing arm's forearm and wrist cells] the reorientation operator pushes
with: about 5 N on the wrist (its cells read about 0.36 kPa per newton, ``lerobot_tact.envs.skin``). Tipping
the 1 kg box over its bottom edge by a push 0.34 m up takes m g (w / 2) / h = 1.7 N; a person pushes with a
few times what moves an object."""

LIFT_GRIP_TOUCH = 5.0
"""Touch level per arm [kPa, summed over each arm's forearm and wrist cells] the lift operator squeezes to:
about 11 N per arm. Friction alone holds the box from 2 N per arm (0.4 kg, friction 1.0) to 3.1 N (0.5 kg,
0.8, the heaviest and slipperiest boxes drawn); a grip near the box's top edges must also stop it pivoting
about the contacts, and a person grips a fragile box with a few times what friction alone needs (3.5 kPa,
~8 N per arm, let the box pivot 34-64 deg in a carry at ``control_hz=50``)."""


BAG_GRIP_TOUCH = 12.0
"""Touch level per arm [kPa, summed over each arm's forearm and wrist cells] the bag hug operator squeezes to:
about 25 N per arm (a forearm's cells read about 0.47 kPa per newton spread over them). Friction alone holds
the heaviest, slipperiest bag drawn (1.3 kg, film friction 0.45) from 14 N per arm; a person hugging a soft
bag presses a good deal more than that, and the chest takes part of the load once the bag is against it."""

BAG_CHEST_TOUCH = 2.0
"""Summed chest touch [kPa] at which the bag hug operator stops drawing the bag in: about 4 N on the chest,
a light press that the chest feels (the paper's figure of the bag manipulation shows chest touch)."""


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


# ---------------------------------------------------------------------------------------------- perception
PERCEPTION_DEPTH_STD = 0.02
"""Standard deviation of the operator's error in the box's distance (robot x, the head camera's depth) [m].

A person judges depth through a head-mounted display from stereo and the box's apparent size; at arm's length
(0.5-0.7 m) distance judgements in VR scatter by 3-5 % of the distance (reviews of egocentric distance
perception in HMDs report 5-20 % compression at 1-10 m, smaller at reaching distances), i.e. a few cm."""

PERCEPTION_LATERAL_STD = 0.01
"""Standard deviation of the error in the box's lateral and vertical position [m]: about 1 cm, the size of a
few pixels of a head-mounted display at arm's length, where the image gives the position directly."""

PERCEPTION_SIZE_STD = 0.01
"""Standard deviation of the error in each of the box's edge lengths [m] (read from the image like the
lateral position; the depth extent is judged like the distance, ``PERCEPTION_DEPTH_STD``)."""

PERCEPTION_CLIP = 2.0
"""Perception errors are clipped at this many standard deviations (no operator misjudges by a metre)."""


@dataclasses.dataclass(frozen=True)
class PerceivedBox:
    """The box as the operator judged it once, at the start of the episode (world frame).

    Attributes:
        centre: (3,) perceived box centre [m].
        half: (3,) perceived half edge lengths (x depth, y width, z height) [m].
        error: (3,) perceived minus true centre [m], kept for diagnostics only (the operator never uses it).
    """

    centre: np.ndarray
    half: np.ndarray
    error: np.ndarray


def perceive_box(env, rng: np.random.Generator) -> PerceivedBox:
    """Draw the operator's judgement of the box's pose and size (see ``PERCEPTION_*``) from the true state.

    This is the only place the scripted operators read the box: what they learn later, they learn through
    the skin, as the paper's operator did through the contact markers of the display.
    """
    true_centre, true_half = _true_object(env)
    c = PERCEPTION_CLIP
    std = np.array([PERCEPTION_DEPTH_STD, PERCEPTION_LATERAL_STD, PERCEPTION_LATERAL_STD])
    err = np.clip(rng.normal(0.0, 1.0, 3), -c, c) * std
    size_std = np.array([PERCEPTION_DEPTH_STD, PERCEPTION_SIZE_STD, PERCEPTION_SIZE_STD])
    size_err = np.clip(rng.normal(0.0, 1.0, 3), -c, c) * size_std
    half = np.maximum(true_half + size_err / 2, 0.5 * true_half)
    return PerceivedBox(centre=true_centre + err, half=half, error=err)


def _true_object(env) -> tuple[np.ndarray, np.ndarray]:
    """The task object's true centre and half extents (world axes) [m]: the box's, or the bag's lobes'."""
    d, m = env.data, env.model
    if mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, names.BAG_BODY) < 0:
        return d.body(names.BOX_BODY).xpos.copy(), m.geom_size[m.geom(names.BOX_GEOM).id].copy()
    lobes = bag_lobes(m)
    r = m.geom_size[lobes.geoms, 0][:, None]
    pos = d.geom_xpos[lobes.geoms]
    lo, hi = (pos - r).min(axis=0), (pos + r).max(axis=0)
    return (lo + hi) / 2.0, (hi - lo) / 2.0


# ---------------------------------------------------------------------------------------------- touch
TOUCH_CELL_ON = TOUCH_CONTACT_THRESHOLD
"""A cell counts as touched above this touch intensity [kPa] (the skin's own contact threshold)."""


class TouchSense:
    """What a scripted operator feels through the skin: touch on each arm's regions.

    The paper's operator saw the contacts as markers on the display; the scripted operator reads the same
    contacts from the robot's skin (the observation's touch channel), per arm and region:

    - ``hold``: forearm and wrist patches (the surfaces that hold and push the box);
    - ``upper``: the upper-arm patches;

    and on the chest (``chest_level``).

    Args:
        layout: the env's skin layout.
    """

    def __init__(self, layout):
        self.n_cells = layout.n_cells
        self._regions = {}
        for s in SIDE_NAMES:
            hold = [f"{s}_forearm_a", f"{s}_forearm_b", f"{s}_wrist"]
            upper = [f"{s}_upper_arm_a", f"{s}_upper_arm_b"]
            for region, patches in (("hold", hold), ("upper", upper)):
                self._regions[s, region] = np.concatenate([layout.patch_cells(p) for p in patches])
        self._chest = layout.patch_cells("chest")
        self.touch = np.zeros(self.n_cells)

    def update(self, touch: np.ndarray) -> None:
        """Take this step's touch (the first ``n_cells`` values of the tactile observation)."""
        touch = np.asarray(touch, dtype=np.float64).ravel()
        if touch.size < self.n_cells or not np.all(np.isfinite(touch[: self.n_cells])):
            raise TactError(
                f"touch must hold {self.n_cells} finite values (the tactile observation's touch part), "
                f"got shape {touch.shape}"
            )
        self.touch = touch[: self.n_cells]

    def level(self, side: str, region: str = "hold") -> float:
        """Summed touch of a side's region (0 without contact; grows with the press and the contact area)."""
        return float(self.touch[self._regions[side, region]].sum())

    def chest_level(self) -> float:
        """Summed touch of the chest patch [kPa]."""
        return float(self.touch[self._chest].sum())

    def active(self, side: str, region: str = "hold") -> int:
        """Cells of a side's region above ``TOUCH_CELL_ON``."""
        return int(np.count_nonzero(self.touch[self._regions[side, region]] > TOUCH_CELL_ON))

    def feels(self, side: str, region: str = "hold") -> bool:
        """Whether the side's region is in contact (at least one cell above ``TOUCH_CELL_ON``)."""
        return self.active(side, region) > 0


class ScriptedOperator:
    """Base of the scripted operators: plans robot arm targets, emits the human action that produces them.

    Subclasses draw their per-episode plan and perception in ``reset`` and implement ``robot_targets(t)``;
    ``act`` first gives them this step's touch (``self.sense``).

    Args:
        env: the (unwrapped) ``KaleidoBoxEnv`` whose controller's retargeter and robot arm models are used.
        rng: source of the human variation.
    """

    def __init__(self, env, rng: np.random.Generator):
        self.env = env
        self.rng = rng
        self.plan = None
        self.box: PerceivedBox | None = None
        self.sense = TouchSense(env.layout)
        self.events: list[tuple[float, str]] = []

    def reset(self) -> None:
        """Draw this episode's variation and the judgement of the box (call after ``env.reset``)."""
        raise NotImplementedError

    def robot_targets(self, t: float) -> ArmTargets:
        """The planned robot elbow/wrist targets at time ``t`` [s] since the episode start (pelvis frame)."""
        raise NotImplementedError

    def act(self, t: float, obs: dict | None = None) -> np.ndarray:
        """The human action (26,) at time ``t`` [s], reacting to the touch in ``obs``.

        Args:
            t: time since the episode start [s] (one call per env step, in order).
            obs: the env's last observation; its tactile touch is what the operator feels. None: the env's
                skin read directly (the same values, for loops that step the controller themselves).
        """
        if self.plan is None:
            raise TactError("call reset() before asking the operator for actions")
        touch = self.env.skin.touch(self.env.data) if obs is None else obs[ENV_TACTILE_KEY]
        self.sense.update(touch)
        targets = self.robot_targets(t)
        action = self.env.controller.retargeter.inverse_map(targets)
        noise = np.zeros_like(action)
        noise[POSITION_DIMS] = self.rng.normal(0.0, TRACKER_NOISE, size=POSITION_DIMS.size)
        return (action + noise).astype(np.float32)

    def _event(self, t: float, what: str) -> None:
        self.events.append((round(t, 2), what))

    def _box_in_pelvis(self) -> tuple[np.ndarray, np.ndarray]:
        """The perceived box centre in the current pelvis frame, and its perceived half sizes.

        The judgement is kept in the world (the box stands still until touched): the pelvis sways as the torso
        leans over the table, and a plan frozen in the pelvis frame would drift with it.
        """
        return self._to_pelvis(self.box.centre), self.box.half.copy()

    def _to_pelvis(self, p: np.ndarray) -> np.ndarray:
        """A world point in the current pelvis (waist) frame."""
        pel = self.env.data.body(names.BASE_BODY)
        return pel.xmat.reshape(3, 3).T @ (p - pel.xpos)


def _edge_on_hand(side: str, yaw: float) -> np.ndarray:
    """Hand pointing forward, yawed ``yaw`` out to its own side, edge-on (finger side out, palm vertical).

    The palm (4.5 cm to each side of the hand's axis, wider than the 4 cm wrist) held flat would meet a
    box face before the skin of the wrist does; edge-on (2 cm) it stays behind the wrist's skin surface.
    """
    ysign = 1.0 if side == "l" else -1.0
    x_ax = np.array([np.cos(yaw), ysign * np.sin(yaw), 0.0])
    z_ax = ysign * np.array([-x_ax[1], x_ax[0], 0.0])
    return np.column_stack([x_ax, np.cross(z_ax, x_ax), z_ax])


@dataclasses.dataclass(frozen=True)
class ReorientPlan:
    """Per-episode plan parameters of the reorientation operator (times [s], distances [m], angles [rad])."""

    t_approach: float
    t_contact: float
    push_time: float
    t_lower: float
    t_release: float
    t_withdraw: float
    push_gap: float
    catch_gap: float
    push_margin: float
    catch_margin: float
    x_in: float
    push_angle: float
    catch_lead: float
    release_angle: float
    push_touch: float
    hand_yaw: float


class ReorientOperator(ScriptedOperator):
    """Virtual operator for ``KaleidoBoxReorient``: tip the box sideways with one arm, catch with the other.

    The arm on the box's side (the left one for a box judged at p >= ``PUSHER_SWITCH_P``, else the right one)
    pushes the upper part of the box's outer side face with the skin of its wrist, so the box tips over its
    inner bottom edge toward the other arm; the other arm waits beside the inner side face near the top, keeps
    a little ahead of the tipping face while the box is pushed, then carries the falling box on its wrist skin
    down to a release angle, slides out past the box's top end and lets it settle on its side. Both hands are
    turned edge-on and out, away from the box (``hand_yaw``, ``_edge_on_hand``), so the skin of the wrist
    meets the face and not the bare palm, as a person pushing with the forearm turns the hand away.

    It acts as the paper's operator did, who watched the box (drawn semi-transparent) and the contact markers:
    it plans from its judgement of the box (``perceive_box``: a few cm off in depth, about 1 cm laterally) and
    from then on learns only through the skin (``TouchSense``):

    - **approach**: both wrists in front of their side faces, then beside them (free motion, timed);
    - **search**: the pusher's wrist moves in toward the outer face until its skin feels the box. If it has
      gone ``SEARCH_LIMIT`` past the judged face without touching, it passed in front of the box (the depth
      was misjudged): it backs out and searches again ``SEARCH_STEP_X`` deeper;
    - **push**: the pusher follows the tipping arc about the inner bottom edge, and regulates its press to a
      touch level (``push_touch``): in while the touch is light, out while it is strong. The arc advances only
      while the wrist feels the box; without touch (the box slid away) it presses in until it feels it again.
      Past ``push_angle`` without the box tipping over, it pushes on and harder, up to ``MAX_PUSH_ANGLE``;
    - **tipped**: when the catcher's skin feels the falling box, when the pusher has pressed in as far as it
      goes without finding the box again (it fell or slid away), or when the push is spent, the pusher backs
      off and goes to rest, and the catcher lowers the box to the release angle and withdraws.

    Args:
        env: the (unwrapped) ``KaleidoBoxEnv`` whose controller's retargeter and robot arm models are used.
        rng: source of the human variation.
    """

    WRIST_SKIN_RADIUS = 0.044
    """Wrist capsule radius plus the skin: the skin surface's distance from the wrist axis [m]."""

    PUSHER_SWITCH_P = -0.05
    """Boxes judged at p >= this [m] are pushed by the left arm, others by the right; between the training
    positions, so every demonstration at one position uses the same arm."""

    SEARCH_SPEED = 0.05
    """Speed of the pusher's wrist moving in toward the face while it feels nothing [m/s]."""

    SEARCH_LIMIT = 0.03
    """How far past the judged face the search goes before the operator concludes it missed the box [m]."""

    SEARCH_STEP_X = 0.025
    """How much deeper (robot x) the next search goes after a miss [m]."""

    MAX_SEARCHES = 4
    """Searches before the operator gives up and withdraws."""

    PRESS_STEP = 0.0015
    """Largest change of the press per env step while regulating the touch [m]."""

    MAX_PUSH_ANGLE = np.deg2rad(50.0)
    """The push ends here if the catcher has not felt the box by then [rad]."""

    PUSH_PRESS_LIMIT = 0.04
    """Deepest press past the judged face while pushing [m]."""

    LOST_TIME = 0.5
    """Pressed in to ``PUSH_PRESS_LIMIT`` and feeling nothing for this long [s], the pusher concludes the box
    has gone from under its wrist (tipped over onto the catcher's unskinned hand, or slid away)."""

    TIP_FEEL_ANGLE = np.deg2rad(8.0)
    """Below this push angle a touch on the catcher is the box sliding into it, not the box falling [rad]."""

    plan: ReorientPlan | None

    def reset(self) -> None:
        """Draw this episode's human variation and the operator's judgement of the box."""
        rng = self.rng
        jit = lambda: float(rng.uniform(0.85, 1.15))  # noqa: E731
        uni = lambda lo, hi: float(rng.uniform(lo, hi))  # noqa: E731
        t_approach = 2.0 * jit()
        self.plan = ReorientPlan(
            t_approach=t_approach,
            t_contact=t_approach + 1.0 * jit(),
            push_time=2.0 * jit(),
            t_lower=1.5 * jit(),
            t_release=0.6 * jit(),
            t_withdraw=1.5 * jit(),
            push_gap=uni(0.03, 0.05),
            catch_gap=uni(0.015, 0.03),
            push_margin=uni(0.04, 0.07),
            catch_margin=uni(0.05, 0.08),
            x_in=uni(0.06, 0.08),
            push_angle=np.deg2rad(uni(28.0, 34.0)),
            catch_lead=np.deg2rad(uni(6.0, 10.0)),
            release_angle=np.deg2rad(uni(38.0, 44.0)),
            push_touch=uni(0.8, 1.2) * REORIENT_PUSH_TOUCH,
            hand_yaw=np.deg2rad(uni(12.0, 20.0)),
        )
        self.box = perceive_box(self.env, rng)
        self.events = []
        self.phase = "approach"
        self._press = -self.plan.push_gap  # pusher skin inside the judged face [m] (< 0: a gap)
        self._x_shift = 0.0
        self._searches = 1
        self._angle = 0.0  # push angle reached [rad]
        self._push_target = self.plan.push_touch
        self._catch_gap = self.plan.catch_gap
        self._tipped_at: float | None = None
        self._lost_for = 0.0
        self._phase_start: dict[str, tuple] = {}
        self._last_wrist: dict[str, np.ndarray] = {}
        self._catch_angle = 0.0
        self._t_last = 0.0

    @property
    def pusher(self) -> str:
        """``"l"`` or ``"r"``: the arm on the box's side, by the operator's judgement of the box."""
        return "l" if self.box.centre[1] >= self.PUSHER_SWITCH_P else "r"

    def _update(self, t: float) -> None:
        """Advance the phase from this step's touch (one call per env step)."""
        pl = self.plan
        dt = max(t - self._t_last, 0.0)
        self._t_last = t
        pusher = self.pusher
        catcher = "r" if pusher == "l" else "l"
        sense = self.sense
        if self.phase == "approach" and t >= pl.t_contact:
            self.phase = "search"
            self._event(t, "search")
        if self.phase == "search":
            if sense.feels(pusher):
                self.phase = "push"
                self._event(t, "contact")
            elif self._press >= self.SEARCH_LIMIT:
                self._event(t, "missed")
                self.phase = "retreat"
            else:
                self._press += self.SEARCH_SPEED * dt
        elif self.phase == "retreat":
            self._press -= 2 * self.SEARCH_SPEED * dt
            if self._press <= -pl.push_gap:
                self._press = -pl.push_gap
                if self._searches >= self.MAX_SEARCHES:
                    self._tip(t, "gave up")
                else:
                    self._searches += 1
                    self._x_shift += self.SEARCH_STEP_X
                    self.phase = "search"
        elif self.phase == "push":
            level = sense.level(pusher)
            if level > 0.0:
                err = (self._push_target - level) / self._push_target
                self._press += float(np.clip(err, -1.0, 1.0)) * self.PRESS_STEP
                rate = pl.push_angle / pl.push_time
                if self._angle >= pl.push_angle:  # past the plan and still standing: harder
                    self._push_target = min(self._push_target * 1.05, 2.5 * pl.push_touch)
                self._angle += rate * dt
                self._lost_for = 0.0
            else:  # lost the face (the box slid or tipped away): press in until it is felt again
                self._press += self.SEARCH_SPEED * dt
                self._lost_for += dt
            self._press = float(np.clip(self._press, -pl.push_gap, self.PUSH_PRESS_LIMIT))
            if self._lost_for >= self.LOST_TIME and self._press >= self.PUSH_PRESS_LIMIT:
                self._tip(t, "pusher lost the box")  # gone from under the wrist: it fell or slid away
            if sense.feels(catcher):
                if self._angle >= self.TIP_FEEL_ANGLE:
                    self._tip(t, "catcher feels the box")
                else:  # the box slid into the catcher: make room
                    self._catch_gap = min(self._catch_gap + 0.003, 0.06)
            if self._angle >= self.MAX_PUSH_ANGLE:
                self._tip(t, "push spent")

    def _tip(self, t: float, why: str) -> None:
        if self.phase == "tipped":
            return
        self.phase = "tipped"
        self._tipped_at = t
        self._event(t, f"tipped ({why})")

    def robot_targets(self, t: float) -> ArmTargets:
        """The robot elbow/wrist targets at time ``t`` [s] since the episode start (pelvis frame)."""
        if self.plan is None:
            raise TactError("call reset() before asking the operator for targets")
        self._update(t)
        pl = self.plan
        ctrl = self.env.controller
        centre, half = self._box_in_pelvis()
        pusher = self.pusher
        toward = -1.0 if pusher == "l" else 1.0  # the box top moves toward `toward` * y
        pivot_y = centre[1] + toward * half[1]  # the inner bottom edge (the other arm's side) it tips over
        table_z = centre[2] - half[2]
        x = centre[0] - half[0] + pl.x_in

        def on_arc(a: float, b: float, angle: float, dx: float = 0.0) -> np.ndarray:
            """Point (a along the tipping direction, b up) from the pivot edge, the box tipped by angle."""
            along = a * np.cos(angle) + b * np.sin(angle)
            up = -a * np.sin(angle) + b * np.cos(angle)
            return np.array([x + dx, pivot_y + toward * along, table_z + up])

        r = self.WRIST_SKIN_RADIUS
        outer = 2 * half[1]  # the pusher's face, from the pivot edge
        rest = ctrl.retargeter.map(ctrl.rest_action)
        sides = {}
        for s in SIDE_NAMES:
            side = SIDE_NAMES[s]
            rest_w = rest.side(side).wrist
            if s == pusher:
                height = 2 * half[2] - pl.push_margin
                pre = on_arc(-(outer + r + pl.push_gap), height, 0.0)
            else:
                height = 2 * half[2] - pl.catch_margin
                pre = on_arc(r + pl.catch_gap, height, 0.0)
            front = pre + np.array([-0.12, 0.0, 0.03])  # in front of the face: reach in past the near edge
            if t < pl.t_approach / 2:
                w = rest_w + _smooth(2 * t / pl.t_approach) * (front - rest_w)
            elif t < pl.t_approach:
                w = front + _smooth(2 * t / pl.t_approach - 1) * (pre - front)
            elif self.phase != "tipped":
                if s == pusher:
                    w = on_arc(-(outer + r - self._press), height, self._angle, self._x_shift)
                else:  # beside the inner face, then just ahead of the tipping face
                    self._catch_angle = self._angle + pl.catch_lead if self._angle > 0 else 0.0
                    w = on_arc(r + self._catch_gap, height, self._catch_angle)
            elif s == pusher:  # back off the face, then to rest
                t0, start = self._phase_start.setdefault(s, (t, self._last_wrist.get(s, pre)))
                back = start + np.array([0.0, -toward * 0.08, 0.04])
                w = _through(start, back, rest_w, (t - t0) / pl.t_withdraw, 0.4)
            else:  # carry the falling box down to the release angle, slide out past its top end, to rest
                t0, angle0 = self._phase_start.setdefault(s, (t, self._catch_angle))
                u = (t - t0) / pl.t_lower
                angle = angle0 + _smooth(u) * max(pl.release_angle - angle0, 0.0)
                w = on_arc(r + self._catch_gap, height, angle)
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
            sides[side] = ArmTarget(
                elbow=elbow, wrist=w, wrist_rot=_edge_on_hand(s, pl.hand_yaw), gripper_opening=np.array(1.0)
            )
        return ArmTargets(**sides)


@dataclasses.dataclass(frozen=True)
class LiftPlan:
    """Per-episode plan parameters of the lift operator (times [s], distances [m], angles [rad])."""

    t_reach: float
    settle_time: float
    lift_time: float
    open_gap: float
    grip_touch: float
    lift_height: float
    grasp_drop: float
    forearm_slope: float
    wrist_ahead: float
    hand_flare: float
    hand_roll: float


class LiftOperator(ScriptedOperator):
    """Virtual operator for ``KaleidoBoxLift``: hug the box between the forearms/wrists, squeeze, lift, hold.

    It plans from its judgement of the box (``perceive_box``) and from then on acts on what its skin feels
    (``TouchSense``), as the paper's operator reacted to the contact markers of the display:

    - **reach** (free motion, timed): both arms forward beside the judged side faces, the torso leaning over
      the table, forearms sloping down across the upper part of the faces, ``open_gap`` outside them;
    - **close**: each arm moves in at ``CLOSE_SPEED`` until its forearm and wrist skin feels the box, then
      stops there (the arms find the faces by touch, whatever the judged width);
    - **squeeze**: each arm presses in while its touch is below the target (``grip_touch``) and backs off
      while it is above, until both hold the target for ``settle_time``: the grip is set by the touch, not
      by a planned depth, so a stiffer sponge or a heavier box gets the grip it needs;
    - **lift**: the arms raised straight up as they are at the grip, still regulating the touch. A side whose
      touch fades to ``SLIP_FRACTION`` of the target (the box slips) raises its target (``REGRIP_GAIN``, up to
      ``MAX_GRIP_GAIN``): a firmer squeeze. If both lose the box (it dropped), the arms go back down, open
      and close on it again (at most ``MAX_REGRIPS`` times);
    - **hold**: kept there until the episode ends; in ``carry`` fixed to the body once the env starts the
      walk, as a person carrying a box holds it against themselves.

    The hands have no skin: each is turned edge-on to the face and yawed slightly in, so it only stops the
    held box from pivoting forward about the forearm contacts.

    Args:
        env: the (unwrapped) ``KaleidoBoxEnv`` whose controller's retargeter and robot arm models are used.
        rng: source of the human variation.
        squeeze: scale of the touch target of the grip (> 0; 1: the grip a person uses on the paper's 0.4 kg
            fragile box).
    """

    SKIN_RADIUS = 0.049
    """Forearm capsule radius plus the skin: the skin surface's distance from the forearm axis [m]."""

    CLOSE_SPEED = 0.03
    """Speed of an arm closing in on the box while it feels nothing [m/s]."""

    CLOSE_LIMIT = 0.06
    """An arm closes at most this far past the judged face [m]."""

    PRESS_STEP = 0.002
    """Largest change of an arm's press per env step while it regulates the touch [m]."""

    PRESS_LIMIT = 0.07
    """Deepest press target past the judged face [m] (the admittance and the box stop the arm before)."""

    SLIP_FRACTION = 0.5
    """A held side whose touch fades below this fraction of its target is slipping."""

    REGRIP_GAIN = 1.15
    """Factor on a slipping side's touch target."""

    MAX_GRIP_GAIN = 2.0
    """The touch target grows to at most this multiple of the planned one."""

    MAX_REGRIPS = 2
    """Re-grips after a drop before the operator gives up."""

    plan: LiftPlan | None

    def __init__(self, env, rng: np.random.Generator, squeeze: float = 1.0):
        super().__init__(env, rng)
        if not (isinstance(squeeze, int | float) and math.isfinite(squeeze) and squeeze > 0.0):
            raise TactError(f"squeeze = {squeeze!r}; valid: a finite number > 0 (1: the fragile box's grip)")
        self.squeeze = float(squeeze)

    def reset(self) -> None:
        """Draw this episode's human variation and the operator's judgement of the box."""
        rng = self.rng
        jit = lambda: float(rng.uniform(0.85, 1.15))  # noqa: E731
        self.plan = LiftPlan(
            t_reach=3.2 * jit(),
            settle_time=0.5 * jit(),
            lift_time=2.0 * jit(),
            open_gap=float(rng.uniform(0.05, 0.07)),
            grip_touch=self.squeeze * float(rng.uniform(0.85, 1.15)) * LIFT_GRIP_TOUCH,
            lift_height=float(rng.uniform(0.19, 0.21)),
            grasp_drop=float(rng.uniform(0.025, 0.035)),
            forearm_slope=float(np.deg2rad(rng.uniform(45.0, 55.0))),
            wrist_ahead=float(rng.uniform(0.02, 0.04)),
            hand_flare=float(rng.uniform(0.10, 0.16)),
            hand_roll=float(np.deg2rad(rng.uniform(85.0, 95.0))),
        )
        self.box = perceive_box(self.env, rng)
        self._start_episode()

    def _start_episode(self) -> None:
        """The grip's state at the start of an episode (after the plan and the judgement are drawn)."""
        self.events = []
        self.phase = "reach"
        self._press = dict.fromkeys(SIDE_NAMES, -self.plan.open_gap)  # skin inside the judged face [m]
        self._target = dict.fromkeys(SIDE_NAMES, self.plan.grip_touch)
        self._in_contact = dict.fromkeys(SIDE_NAMES, False)
        self._t_phase = 0.0
        self._settled = 0.0
        self._lost = 0
        self._regrips = 0
        self._lift_u = 0.0
        self._t_last = 0.0
        self._grip: dict[str, dict[str, np.ndarray]] = {}

    def _regulate(self, s: str) -> None:
        level = self.sense.level(s)
        err = (self._target[s] - level) / self._target[s]
        step = float(np.clip(err, -1.0, 1.0)) * self.PRESS_STEP
        self._press[s] = float(np.clip(self._press[s] + step, -self.plan.open_gap, self.PRESS_LIMIT))

    def _update(self, t: float) -> None:
        """Advance the phase from this step's touch (one call per env step)."""
        pl = self.plan
        dt = max(t - self._t_last, 0.0)
        self._t_last = t
        sense = self.sense
        if self.phase == "reach" and t >= pl.t_reach:
            self.phase, self._t_phase = "close", t
            self._event(t, "close")
        if self.phase == "close":
            for s in SIDE_NAMES:
                if not self._in_contact[s] and sense.feels(s):
                    self._in_contact[s] = True
                    self._event(t, f"{s} contact")
                if not self._in_contact[s]:
                    self._press[s] = min(self._press[s] + self.CLOSE_SPEED * dt, self.CLOSE_LIMIT)
            if all(self._in_contact.values()):
                self.phase, self._t_phase, self._settled = "squeeze", t, 0.0
        elif self.phase == "squeeze":
            for s in SIDE_NAMES:
                self._regulate(s)
            ok = all(sense.level(s) >= 0.7 * self._target[s] for s in SIDE_NAMES)
            self._settled = self._settled + dt if ok else 0.0
            if self._settled >= pl.settle_time:
                self.phase, self._t_phase = "lift", t
                self._grip = {
                    s: {
                        "elbow": self._site_world(names.ELBOW_SITES[s]),
                        "wrist": self._site_world(names.WRIST_SITES[s]),
                    }
                    for s in SIDE_NAMES
                }
                self._event(t, "lift")
        elif self.phase in ("lift", "hold"):
            for s in SIDE_NAMES:
                if sense.level(s) < self.SLIP_FRACTION * self._target[s]:
                    self._target[s] = min(
                        self._target[s] * self.REGRIP_GAIN, self.MAX_GRIP_GAIN * pl.grip_touch
                    )
                self._regulate(s)
            self._lost = self._lost + 1 if not any(sense.feels(s) for s in SIDE_NAMES) else 0
            self._lift_u = min((t - self._t_phase) / pl.lift_time, 1.0)
            if self.phase == "lift" and self._lift_u >= 1.0:
                self.phase = "hold"
                self._event(t, "hold")
            if self._lost >= 3 and not self.env.controller.is_walking and self._regrips < self.MAX_REGRIPS:
                self._regrips += 1
                self._event(t, "dropped: re-grip")
                self.phase, self._t_phase = "close", t
                self._press = dict.fromkeys(SIDE_NAMES, -pl.open_gap)
                self._in_contact = dict.fromkeys(SIDE_NAMES, False)
                self._grip = {}
                self._lift_u = 0.0
                self._lost = 0

    def _grip_approach(self, t, rest_t, elbow_grasp, wrist_grasp, y) -> tuple[np.ndarray, np.ndarray]:
        """Elbow and wrist targets before the lift: rest to the grip pose (reach), then at it, ``y`` in."""
        if self.phase == "reach":
            u = _smooth(t / self.plan.t_reach)
            w = rest_t.wrist + u * (wrist_grasp + [0, y, 0] - rest_t.wrist)
            e = rest_t.elbow + u * (elbow_grasp + [0, y, 0] - rest_t.elbow)
            return e, w
        return elbow_grasp + [0, y, 0], wrist_grasp + [0, y, 0]

    def _site_world(self, name: str) -> np.ndarray:
        return self.env.data.site(name).xpos.copy()

    def robot_targets(self, t: float) -> ArmTargets:
        """The robot elbow/wrist targets at time ``t`` [s] since the episode start (pelvis frame)."""
        if self.plan is None:
            raise TactError("call reset() before asking the operator for targets")
        self._update(t)
        pl = self.plan
        ctrl = self.env.controller
        centre, half = self._box_in_pelvis()
        rest = ctrl.retargeter.map(ctrl.rest_action)
        fore = np.array([np.cos(pl.forearm_slope), 0.0, -np.sin(pl.forearm_slope)])  # elbow -> wrist
        sides = {}
        for s in SIDE_NAMES:
            side = SIDE_NAMES[s]
            arm = ctrl.robot_arms[side]
            ysign = 1.0 if s == "l" else -1.0
            wrist_grasp = np.array([centre[0] + pl.wrist_ahead, 0.0, centre[2] + half[2] - pl.grasp_drop])
            elbow_grasp = wrist_grasp - arm.forearm_length * fore
            y = centre[1] + ysign * (half[1] + self.SKIN_RADIUS - self._press[s])
            rest_t = rest.side(side)
            if self.phase in ("reach", "close", "squeeze"):  # forward beside the box, leaning over the table
                e, w = self._grip_approach(t, rest_t, elbow_grasp, wrist_grasp, y)
            else:
                # Lift the arms as they are when the grip is made (the leaning robot may not quite reach the
                # planned pose): keep the forearms' slope, so the pinched box is not rotated with them, and
                # keep the regulated inward press that makes the squeeze.
                lift = np.array([0.0, 0.0, pl.lift_height * _smooth(self._lift_u)])
                if "held" in self._grip[s]:  # carry: the walk has started, hold the box against the body
                    e, w = (p.copy() for p in self._grip[s]["held"])
                else:
                    w = self._to_pelvis(self._grip[s]["wrist"]) + lift
                    e = self._to_pelvis(self._grip[s]["elbow"]) + lift
                    if self.env.task_name == "carry" and self.env.controller.is_walking:
                        self._grip[s]["held"] = (e.copy(), w.copy())
                w[1], e[1] = y, y
            # The hand continues the forearm, edge-on to the face (finger side away) and yawed slightly in:
            # it has no skin and stays clear of the face unless the held box starts to pivot forward about
            # the forearm contacts, which it then stops.
            x_ax = fore + np.array([0.0, -ysign * pl.hand_flare, 0.0])
            x_ax /= np.linalg.norm(x_ax)
            z_ax = np.array([0.0, ysign * np.sin(pl.hand_roll), np.cos(pl.hand_roll)])  # finger side away
            z_ax = z_ax - (z_ax @ x_ax) * x_ax
            z_ax /= np.linalg.norm(z_ax)
            rot = np.column_stack([x_ax, np.cross(z_ax, x_ax), z_ax])
            if self.phase == "reach":  # turn the hand over on the way, not at once
                rot = _slerp(rest_t.wrist_rot, rot, _smooth(t / pl.t_reach))
            sides[side] = ArmTarget(elbow=e, wrist=w, wrist_rot=rot, gripper_opening=np.array(0.0))
        return ArmTargets(**sides)


@dataclasses.dataclass(frozen=True)
class BagHugPlan:
    """Per-episode plan parameters of the bag hug operator (times [s], distances [m], angles [rad])."""

    t_reach: float
    settle_time: float
    lift_time: float
    open_gap: float
    grip_touch: float
    lift_height: float
    elbow_rise: float
    forearm_slope: float
    wrist_ahead: float
    hand_flare: float
    chest_touch: float
    curl: float


class BagHugOperator(LiftOperator):
    """Virtual operator for ``KaleidoBagHug``: both arms around the bag, squeeze, lift, draw it to the chest.

    The paper's second way of holding up the large plastic bag ("hold it with both arms from both sides").
    As the lift operator (whose grip regulation it shares), it plans from its judgement of the bag
    (``perceive_box``: the bounding box of the bag's lobes, with a person's error) and acts on touch:

    - **reach**, **close**, **squeeze**: as the lift operator's, with the forearms along the bag's side faces
      across their widest part (the elbows ``elbow_rise`` above the bag's middle, the forearms sloping down
      by ``forearm_slope``) and the hands flared out, away from the bag (they have no skin). If the squeeze
      does not reach its target within ``SQUEEZE_TIMEOUT`` (the soft bag yields, or the leaning body has
      pushed it aside), the operator settles for the grip it has;
    - **lift and hug**: the arms raised by ``lift_height`` (the wrists ``curl`` more, turning the forearms up
      about the elbows; the elbows go over to where the arm can put them for each wrist, below the
      shoulder-wrist line), regulating the squeeze by the touch and firming it where the touch fades (the bag
      slips), as the lift operator does; meanwhile they draw the bag back toward the body at ``PULL_SPEED``
      until the chest's skin feels it at ``chest_touch`` (``TouchSense.chest_level``) or the upper arms'
      skin feels it (it is in the arms' embrace), at most ``PULL_LIMIT``. The bag is then held between the
      forearms and the body, as in the paper's figure of sensor data during the plastic bag manipulation
      (touch on the chest and a wrist, proximity on the arms around it);
    - **hold**: kept there, regulating the squeeze, until the episode ends.

    If both arms lose the bag (it dropped), the arms go back down and grip again (at most ``MAX_REGRIPS``
    times), as the lift operator does.

    Args:
        env: the (unwrapped) ``KaleidoBoxEnv`` of task ``bag_hug``.
        rng: source of the human variation.
        squeeze: scale of the grip's touch target (> 0; 1: ``BAG_GRIP_TOUCH``).
    """

    PULL_SPEED = 0.06
    """Speed of the arms drawing the held bag back toward the chest [m/s]."""

    PULL_LIMIT = 0.22
    """The arms draw the bag back at most this far [m]: from the grip, over the table's edge, to the chest."""

    SQUEEZE_TIMEOUT = 4.0
    """Squeezing this long [s] without both arms reaching the touch target (the bag yields, or the leaning
    body has pushed it aside), the operator takes the grip it has as its target and lifts."""

    plan: BagHugPlan | None

    def reset(self) -> None:
        """Draw this episode's human variation and the operator's judgement of the bag."""
        rng = self.rng
        jit = lambda: float(rng.uniform(0.85, 1.15))  # noqa: E731
        self.plan = BagHugPlan(
            t_reach=3.2 * jit(),
            settle_time=0.5 * jit(),
            lift_time=2.0 * jit(),
            open_gap=float(rng.uniform(0.05, 0.07)),
            grip_touch=self.squeeze * float(rng.uniform(0.85, 1.15)) * BAG_GRIP_TOUCH,
            lift_height=float(rng.uniform(0.20, 0.23)),
            elbow_rise=float(rng.uniform(0.03, 0.07)),
            forearm_slope=float(np.deg2rad(rng.uniform(10.0, 20.0))),
            wrist_ahead=float(rng.uniform(0.03, 0.06)),
            hand_flare=float(rng.uniform(0.15, 0.25)),
            chest_touch=float(rng.uniform(0.8, 1.2)) * BAG_CHEST_TOUCH,
            curl=float(rng.uniform(0.0, 0.03)),
        )
        self.box = perceive_box(self.env, rng)
        self._start_episode()
        self._pull = 0.0
        self._hugged = False
        self._settling_for_less = False

    def _update(self, t: float) -> None:
        """Advance the phase from this step's touch (one call per env step)."""
        pl = self.plan
        dt = max(t - self._t_last, 0.0)
        holding = self.phase in ("lift", "hold")
        if (
            self.phase == "squeeze"
            and t - self._t_phase >= self.SQUEEZE_TIMEOUT
            and all(self.sense.feels(s) for s in SIDE_NAMES)
            and not self._settling_for_less
        ):  # cannot reach the feel it wants: settles for the grip it has
            self._settling_for_less = True
            self._target = {s: max(self.sense.level(s), TOUCH_CELL_ON) for s in SIDE_NAMES}
            self._event(t, "squeeze: settles for the grip it has")
        super()._update(t)  # close, squeeze, lift (with the grip's regulation), hold, re-grip after a drop
        if self.phase == "close":  # a re-grip starts the hug over
            self._pull, self._hugged = 0.0, False
        elif holding and not self._hugged:
            if self.sense.chest_level() >= pl.chest_touch:
                self._hugged = True
                self._event(t, "chest contact")
            elif any(self.sense.feels(s, "upper") for s in SIDE_NAMES):
                self._hugged = True
                self._event(t, "upper arm contact")
            elif self._pull >= self.PULL_LIMIT:
                self._hugged = True
                self._event(t, "pull spent")
            else:
                self._pull = min(self._pull + self.PULL_SPEED * dt, self.PULL_LIMIT)

    def robot_targets(self, t: float) -> ArmTargets:
        """The robot elbow/wrist targets at time ``t`` [s] since the episode start (pelvis frame)."""
        if self.plan is None:
            raise TactError("call reset() before asking the operator for targets")
        self._update(t)
        pl = self.plan
        ctrl = self.env.controller
        centre, half = self._box_in_pelvis()
        rest = ctrl.retargeter.map(ctrl.rest_action)
        fore = np.array([np.cos(pl.forearm_slope), 0.0, -np.sin(pl.forearm_slope)])  # elbow -> wrist
        sides = {}
        for s in SIDE_NAMES:
            side = SIDE_NAMES[s]
            arm = ctrl.robot_arms[side]
            ysign = 1.0 if s == "l" else -1.0
            # The forearm lies along the side face across its widest part, the elbow end a little above it.
            elbow_grasp = np.array(
                [centre[0] + pl.wrist_ahead - arm.forearm_length * fore[0], 0.0, centre[2] + pl.elbow_rise]
            )
            wrist_grasp = elbow_grasp + arm.forearm_length * fore
            y = centre[1] + ysign * (half[1] + self.SKIN_RADIUS - self._press[s])
            rest_t = rest.side(side)
            if self.phase in ("reach", "close", "squeeze"):
                e, w = self._grip_approach(t, rest_t, elbow_grasp, wrist_grasp, y)
            else:
                # Up by lift_height and in by the pull, the wrists raised ``curl`` more than the elbows: the
                # forearms turn up about the elbows and cradle the bag toward the chest.
                u = _smooth(self._lift_u)
                move = np.array([-self._pull, 0.0, pl.lift_height * u])
                w = self._to_pelvis(self._grip[s]["wrist"]) + move + [0.0, 0.0, pl.curl * u]
                w[1] = y
                e = self._to_pelvis(self._grip[s]["elbow"]) + move
                e[1] = y
                # Drawn in toward the body, the elbow the grip had moves inside the upper arm's reach (closer
                # to the shoulder than the upper arm is long), and the IK would lean the torso back to reach
                # it, taking the chest away from the bag: the elbow goes over, with the lift, to where the
                # arm can put it for that wrist, below the shoulder-wrist line (a person's elbows drop as
                # they draw a load in).
                reach = elbow_position(
                    np.asarray(arm.shoulder), w, arm.upper_arm_length, arm.forearm_length, s, hint=ELBOW_DOWN
                )
                e = e + u * (reach - e)
            x_ax = fore + np.array([0.0, ysign * pl.hand_flare, 0.0])  # flared out, away from the bag
            x_ax /= np.linalg.norm(x_ax)
            z_ax = np.array([0.0, ysign, 0.0])
            z_ax = z_ax - (z_ax @ x_ax) * x_ax
            z_ax /= np.linalg.norm(z_ax)
            rot = np.column_stack([x_ax, np.cross(z_ax, x_ax), z_ax])
            if self.phase == "reach":
                rot = _slerp(rest_t.wrist_rot, rot, _smooth(t / pl.t_reach))
            sides[side] = ArmTarget(elbow=e, wrist=w, wrist_rot=rot, gripper_opening=np.array(0.0))
        return ArmTargets(**sides)


def run_episode(env, operator, seed: int, options: dict | None = None, max_steps: int | None = None):
    """Run one scripted episode; returns (frames list of (obs, action), final info).

    The operator acts on each observation (its touch), as in recording.
    """
    obs, info = env.reset(seed=seed, options=options)
    operator.reset()
    frames = []
    steps = max_steps or 300
    for k in range(steps):
        action = operator.act(k * 0.1, obs)
        frames.append((obs, action))
        obs, _, term, trunc, info = env.step(action)
        if term or trunc:
            break
    return frames, info
