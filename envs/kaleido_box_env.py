"""Gymnasium envs of the paper's box tasks, with the whole-body controller hidden inside ``step``."""

from __future__ import annotations

import copy
import functools
import inspect
import math
import os

import gymnasium as gym
import mujoco
import numpy as np

from lerobot_tact.controllers.admittance import AdmittanceParams
from lerobot_tact.controllers.contact_guard import arm_sides
from lerobot_tact.controllers.retargeting import Calibration
from lerobot_tact.controllers.whole_body_controller import WholeBodyController, WholeBodyControllerParams
from lerobot_tact.envs import gl_backend, names
from lerobot_tact.envs.options import (  # noqa: F401  (FRAMEWORK_OPTION_PREFIX: re-exported)
    BOX_POSITION_RANGE,
    FRAMEWORK_OPTION_PREFIX,
    OPTION_FIELDS,
    RESET_OPTIONS,
    EnvOptions,
    check_reset_options,
    options_table,
)
from lerobot_tact.envs.scene import (
    BOX_FRICTION_DRAW,
    BOX_MASS_DRAW,
    LIFT_BOX_WIDTHS,
    SPONGE_SOLREF,
    SPONGE_STIFFNESS_DRAW,
    SceneOptions,
    compile_scene,
    robot_only_model,
)
from lerobot_tact.envs.skin import Skin
from lerobot_tact.envs.skin_layout import default_skin_layout
from lerobot_tact.envs.tasks import TASKS, TaskStatus, bag_lobes, object_geoms
from lerobot_tact.envs.timing import (
    DEFAULT_CONTROL_HZ,
    ENV_DT,
    PHYSICS_DT,
    physics_steps_per_tick,
    ticks_per_step,
)
from lerobot_tact.errors import TactError
from lerobot_tact.features import (
    ACT_L_WRIST_ROT6D,
    ACT_R_WRIST_ROT6D,
    ACTION_DIM,
    ENV_CAMERA,
    ENV_PIXELS_KEY,
    ENV_STATE_KEY,
    ENV_TACTILE_KEY,
    N_CELLS,
    STATE_DIM,
    tactile_dim,
)

CONTROL_DT = 1.0 / DEFAULT_CONTROL_HZ
"""Whole-body controller period at the default ``control_hz`` [s] (500 Hz: one tick per physics step)."""

SETTLE_TIME = 0.3
"""Controller-only time after reset before the first observation [s], so the robot starts balanced."""

CARRY_WALK = (-1.0, 0.0, 0.0)
"""Carry: walk 1 m, relative (x, y, yaw) [m, m, rad]. Backwards: the table stands in front of the robot."""

CARRY_START_HOLD = 1.5
"""Carry: the walk starts once the box has been held up this long [s]."""

_DIVERGENCE_WARNINGS = (
    mujoco.mjtWarning.mjWARN_BADQPOS,
    mujoco.mjtWarning.mjWARN_BADQVEL,
    mujoco.mjtWarning.mjWARN_BADQACC,
)
"""MuJoCo's warnings for a diverged state (it resets the data when it raises one): ``sim_unstable``."""

WALKING_MODE = {"base_mode": "integrated", "leg_feedforward": True}
"""``WholeBodyControllerParams`` of the controller's walking mode (``walking_mode=True``; see there)."""

ACTION_LOW = np.array(
    [-0.6, -1.0, -1.0] * 2 + [-1.0] * 6 + [-0.6, -1.0, -1.0] * 2 + [-1.0] * 6 + [0.0, 0.0], dtype=np.float32
)
ACTION_HIGH = np.array(
    [1.2, 1.0, 1.0] * 2 + [1.0] * 6 + [1.2, 1.0, 1.0] * 2 + [1.0] * 6 + [1.0, 1.0], dtype=np.float32
)
"""Action bounds: human elbow/wrist positions relative to the human waist [m], rot6d entries, grip
triggers."""

ROT6D_EPS = 1e-6
"""A wrist rot6d whose first column, or the second column's part orthogonal to it, is shorter than this does
not define a rotation: that wrist keeps its previous orientation command (``info["rot6d_held"]``)."""

TOUCH_MAX = 50.0
"""Upper bound of the touch intensity in the observation space [kPa] (the skin saturates below 40 kPa)."""

TASK_NAMES = ("reorient", "lift", "carry", "bag_hug")

TASK_OBJECTS = {"reorient": "reorient", "lift": "lift", "carry": "lift", "bag_hug": "bag"}
"""Env task -> its object (``SceneOptions.box``): the reorientation box, the lift box or the soft bag."""


@functools.lru_cache(maxsize=16)
def _compiled_scene(opts: SceneOptions) -> mujoco.MjModel:
    return compile_scene(opts)


def _scene_model(opts: SceneOptions) -> mujoco.MjModel:
    """The env's own copy of the compiled scene (1.2 ms; compiling takes 28 ms).

    A user's edits of ``env.unwrapped.model`` (friction, masses, gains) stay in that env instead of reaching
    every env of the process built from the same scene.
    """
    return copy.deepcopy(_compiled_scene(opts))


class KaleidoBoxEnv(gym.Env):
    """Whole-body box manipulation by the Kaleido stand-in humanoid with a 163-cell e-skin.

    ## Description
    A life-size humanoid stands at a table with a box on it (TACT, Murooka et al., RA-L 2025). The policy
    commands *human* arm poses, as a teleoperator's trackers would; inside ``step`` the whole-body controller
    retargets them to the robot, applies tactile admittance, balances (LIPM preview control with DCM feedback
    and foot damping) and solves mink IK at 500 Hz (``control_hz``), and MuJoCo simulates 0.1 s (50 steps of
    2 ms).

    ``env.unwrapped.model`` / ``.data`` are this env's own MuJoCo model and data, ``.controller`` its
    whole-body controller and ``.options`` its constructor's options (``EnvOptions``, checked). Edits of the
    model stay in this env and last until a reset changes the scene (box size, width, texture or mass), which
    loads the scene's model anew.

    Tasks (``task``):

    - ``reorient`` (``KaleidoBoxReorient-v8``): tip the upright box (0.14 x 0.12 x 0.40 m, narrow across the
      robot) sideways >= 80 deg onto one of its side faces, resting and still. Fails when it comes to rest on
      a wrong face (``wrong_face``: tipped forward or back), leaves the table or is lifted clear > 0.5 s, or
      the robot falls. Position-sensitive: an arm placed for a box a few cm off meets the box's near face
      instead of its side and tips it forward.
    - ``lift`` (``KaleidoBoxLift-v8``): hold the fragile box >= 0.10 m above the table for 3 s. Fails when it
      is dropped or crushed (> 80 N for > 0.3 s), or the robot falls.
    - ``carry`` (``KaleidoBoxCarry-v8``): lift, then keep holding while the env walks the robot 1 m back
      (``CARRY_WALK``, once the box has been held up for ``CARRY_START_HOLD``); succeeds when the walk is over
      and the box is still held; fails as lift. The controller runs in its walking mode (``walking_mode``).
    - ``bag_hug`` (``KaleidoBagHug-v1``): hold the soft bag (``envs/soft_bag.py``: 0.34 x 0.44 x 0.56 m,
      ~1 kg, 64 sphere lobes on radial springs) up with both arms from both sides, against the chest: its
      lowest point >= 0.10 m above the table for 3 s. Fails when it is dropped, squeezed out (pops up out of
      the hold), crushed (a lobe pressed flat for > 0.3 s) or the robot falls. ``box_mass``,
      ``box_friction`` and ``sponge_stiffness`` are the bag's mass, film friction and stuffing stiffness
      scale, ``size_scale`` scales it; ``box_width`` and ``texture`` do not apply.

    ## Action space
    ``Box(26,)`` float32 (``lerobot_tact.features``): l_elbow xyz, l_wrist xyz, l_wrist rot6d, r_elbow xyz,
    r_wrist xyz, r_wrist rot6d [m, relative to the human waist], l_grip, r_grip [0..1]. Out-of-bounds actions
    are clipped (counted in ``info["action_clipped"]``); a degenerate wrist rot6d (e.g. all zeros) keeps that
    wrist's previous orientation command (``info["rot6d_held"]``); wrong shapes and NaN/inf raise
    ``ValueError``. ``info["arm_guarded"]``: the arm contact guard held an arm back during the step (an arm's
    push would have taken the feet's balance).

    ## Observation space
    ``Dict``: ``agent_pos`` (16,) arm joints [rad] (left 7, right 7) and gripper openings [0..1];
    ``pixels`` ``{"head": (96, 128, 3) uint8}`` head camera; ``tactile`` (326,) float32 = 163 touch
    intensities [kPa, mean pressure on the cell, < 40] then 163 proximity intensities [0..1] ((163,) with
    ``tactile_mode="touch"``).

    ## Rewards
    Sum of ``info["reward_*"]``: reorient: ``reward_tilt`` (0.1 x tilt / 90 deg), ``reward_success`` (1),
    ``reward_fall`` (-1); lift/carry: ``reward_height``, ``reward_success``, ``reward_failure``.

    ## Starting state
    The robot stands in its ``stand`` keyframe with the controller already balancing (0.3 s settled), arms at
    the operator's rest pose (``rest_action``). The box stands on the table at lateral position ``p``.

    ## Episode end
    Terminated on success, failure or a physics divergence (``info["sim_unstable"]``); truncated by the
    ``TimeLimit`` of ``max_episode_steps``.

    ## Arguments
    ``task`` and ``render_mode``, then the keyword arguments of ``EnvOptions``
    (``lerobot_tact.envs.options``, where each is declared); those marked "reset option too" may also be
    given to ``reset(options=...)``, where they hold for that episode (None or left out there: the
    constructor's value).

    | argument | default | meaning |
    |---|---|---|
    | ``task`` | ``"reorient"`` | ``reorient``, ``lift``, ``carry`` or ``bag_hug`` |
    | ``render_mode`` | ``"rgb_array"`` | ``"rgb_array"`` or None |
    <options table>

    ## Version history
    * ``bag_hug`` v1, 2026-12-18: the task is new (the box tasks stay v8).
    * v8 (every task): in double support the feet's load shares follow the ZMP the DCM feedback asks for
      when it lies beyond what a common CoP offset from the planned shares reaches (5 cm sideways), as
      BWC's wrench distribution over the whole support does (``FootDamping.distribute``); before, the
      force-difference control held the planned 50/50 split against the robot's own weight transfer. The
      scripted demonstrations of both studies are v7's byte for byte. v7 is retired (git history up to
      commit 4b28a76).
    * v7 (every task): the controller keeps the robot on its feet where an arm's push or a disturbance
      would take it off: an arm whose push on the environment would take the feet's balance (the
      contact-force ZMP out of the support, or the feet unloaded) stops pressing and retreats
      (``controllers/contact_guard.py``, ``info["arm_guarded"]``); a DCM error beyond the 2 cm the ankles
      hold moves the CoM target back over the feet (``WholeBodyControllerParams.com_dcm_gain``). The guard
      never acted in the scripted demonstrations; the hip strategy acted in 4 of the lift study's 27
      (while lifting); the reorientation study's 30 are v6's byte for byte. v6 is retired (git history up
      to commit 736c69e).
    * v6 (every task): the IK holds the waist joints to 1.0 rad/s (``IKParams.waist_speed``; TALOS's 5.4
      before), so that a policy's wild command cannot throw the robot off its feet with the upper body
      (``benchmarks/bench_safety.py``). The scripted demonstrations' waist stays below 0.34 rad/s. v5 is
      retired (git history up to commit 846599f).
    * v5 (every task): touch is the mean pressure on each cell [kPa], from MuJoCo's contact forces spread by a
      sponge foundation model over sheets that cover each link (``lerobot_tact.envs.skin``); the head camera
      is PAL TALOS's (``envs/assets/kaleido.xml``); what the camera cannot see varies per episode: the box's
      mass, its sponge's friction and stiffness (options ``box_mass``, ``box_friction``, ``sponge_stiffness``,
      drawn from ``np_random`` when unset, kept in ``info["episode_options"]``); the box's contact parameters
      are its own (``scene.BOX_PRIORITY``); a fall is the pelvis low or tilted or a non-foot body on the
      floor (a deep waist bend is ``info["deep_bend"]``); the controller bounds the arm targets
      (``controllers/target_limiter.py``). v4 is retired (git history up to commit 1ee9d8d).
    * v4 (every task; ``reorient`` goes from v1 to v4, so that the three share a version): the servos have
      torque limits (``forcerange`` in ``kaleido.xml``: PAL TALOS's, from MuJoCo Menagerie). In the scripted
      reorientation they never bind (trajectories as in v1); in the lift the grippers saturate at 10 N m,
      in a carry of the 0.44 m box the neck and one arm too. The floor's rendering grid is 0.1 m
      (``scene.FLOOR_RENDER_GRID``; 0.05 m before): head frames 1.5-3 ms cheaper, pixels within 3/255. v1
      (``reorient``) and v3 are retired (git history up to commit 271ecf8).
    * v3 (``lift`` and ``carry``; ``reorient`` stays v1): MuJoCo's noslip solver runs in the lift scenes
      (``scene.LIFT_NOSLIP_ITERATIONS``): a squeezed box no longer creeps out of the grip under its weight.
      New option ``box_mass`` (every task, ``reorient`` v1 included). v2 is retired (git history up to
      commit 0e0c985). Later, without a version change (the default is unchanged): ``control_hz``.
    * v2 (``lift`` and ``carry``; ``reorient`` stays v1): the lift box's contacts have torsional friction
      (``scene.LIFT_BOX_CONDIM``: a squeezed box no longer pivots freely about point contacts); ``carry``
      runs the controller in its walking mode (in v1 the default, measured-base, mode fell within two steps
      of the walk, so no carry episode could succeed).
    * v1: the reorientation box is narrow and tipped sideways (0.14 x 0.12 x 0.40 m; success needs a side
      face down, ``wrong_face`` fails); the table's near edge is 2 cm closer (0.24 m); the IK holds the waist
      posture (``IKParams.waist_posture_cost``), which changes the arm motions of every task.
    * v0: the reorientation box was wide and tipped forward onto any face (0.12 x 0.28 x 0.34 m): any forearm
      sweeping past tipped it wherever it stood, so it did not test the policies (Replay 95 %). Retired (git
      history up to commit c8c2e63).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": round(1 / ENV_DT)}

    def __init__(self, task: str = "reorient", render_mode: str | None = "rgb_array", **options):
        if task not in TASK_NAMES:
            raise TactError(f"unknown task {task!r}; valid: {', '.join(TASK_NAMES)}")
        if render_mode not in (None, "rgb_array"):
            raise TactError(f"unknown render_mode {render_mode!r}; valid: 'rgb_array' or None")
        unknown = sorted(set(options) - set(OPTION_FIELDS))
        if unknown:
            raise TypeError(
                f"KaleidoBoxEnv got unknown arguments {unknown}; valid: task, render_mode, "
                + ", ".join(OPTION_FIELDS)
            )
        self.options = EnvOptions(**options)  # checked; control_hz an int, the sizes tuples of ints
        o = self.options
        self.task_name = task
        self._box_kind = TASK_OBJECTS[task]
        self.ik_backend = o.ik_backend
        self.walking_mode = task == "carry" if o.walking_mode is None else bool(o.walking_mode)
        self.control_hz = o.control_hz
        self._physics_per_tick = physics_steps_per_tick(o.control_hz)
        self._ticks_per_step = ticks_per_step(o.control_hz)
        self.render_mode = render_mode
        self.tactile_mode = o.tactile_mode
        self.image_size = o.image_size
        self.render_size = o.render_size
        self._defaults = o.reset_defaults()
        self.task = TASKS["lift" if task == "carry" else task]()  # the carry is judged as the lift
        self.task_description = self.task.description + (
            " Keep holding it while walking." if task == "carry" else ""
        )
        self.layout = default_skin_layout()
        h, w = self.image_size
        n_tac = tactile_dim(self.tactile_mode)
        tac_high = np.concatenate([np.full(N_CELLS, TOUCH_MAX), np.ones(n_tac - N_CELLS)]).astype(np.float32)
        self.observation_space = gym.spaces.Dict(
            {
                ENV_STATE_KEY: gym.spaces.Box(-np.pi, np.pi, (STATE_DIM,), np.float32),
                ENV_PIXELS_KEY: gym.spaces.Dict({ENV_CAMERA: gym.spaces.Box(0, 255, (h, w, 3), np.uint8)}),
                ENV_TACTILE_KEY: gym.spaces.Box(np.zeros(n_tac, np.float32), tac_high, (n_tac,), np.float32),
            }
        )
        self.action_space = gym.spaces.Box(ACTION_LOW, ACTION_HIGH, (ACTION_DIM,), np.float32)
        self.model: mujoco.MjModel | None = None
        self.data: mujoco.MjData | None = None
        self.controller: WholeBodyController | None = None
        self.skin: Skin | None = None
        self._renderers: dict = {}
        self._scene: SceneOptions | None = None
        self._head_option = mujoco.MjvOption()
        self._head_option.sitegroup[2] = 0  # the skin discs cost 13 ms per head frame; the policy needs none
        self._render_option = mujoco.MjvOption()
        self._render_option.sitegroup[2] = int(o.render_skin)
        self.episode_options: dict = {}
        self._walk_started = False

    # ------------------------------------------------------------------ options
    def _resolve_options(self, options: dict | None) -> dict:
        opts = dict(self._defaults)
        if options:
            check_reset_options(options)
            opts.update({k: v for k, v in options.items() if v is not None and k in RESET_OPTIONS})
        rng = self.np_random
        if opts["box_position"] is None:
            opts["box_position"] = float(rng.uniform(*BOX_POSITION_RANGE))
        if opts["box_width"] is None:
            opts["box_width"] = float(rng.choice(sorted(LIFT_BOX_WIDTHS.values())))
        # What the camera cannot see varies per episode (scene.BOX_MASS_DRAW, BOX_FRICTION_DRAW,
        # SPONGE_STIFFNESS_DRAW); drawn after the position and width, whose streams stay as they were.
        if opts["box_mass"] is None:
            opts["box_mass"] = float(rng.uniform(*BOX_MASS_DRAW[self._box_kind]))
        if opts["box_friction"] is None:
            opts["box_friction"] = float(rng.uniform(*BOX_FRICTION_DRAW[self._box_kind]))
        if opts["sponge_stiffness"] is None:
            lo, hi = np.log(SPONGE_STIFFNESS_DRAW)
            opts["sponge_stiffness"] = float(np.exp(rng.uniform(lo, hi)))
        cal = opts["calibration"]
        if isinstance(cal, str | os.PathLike):
            cal = Calibration.load(cal)
        opts["calibration"] = cal
        return opts

    # ------------------------------------------------------------------ gym API
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Reset to a standing robot and a box on the table (options: see the class docstring)."""
        super().reset(seed=seed)
        opts = self._resolve_options(options)
        scene = SceneOptions(
            box=self._box_kind,
            box_width=opts["box_width"],
            size_scale=float(opts["size_scale"]),
            texture=opts["texture"],
        )
        if scene != self._scene or self.model is None:
            self._load_scene(scene)
        self._set_box_physics(opts["box_mass"], opts["box_friction"], opts["sponge_stiffness"])
        params = WholeBodyControllerParams(
            admittance=AdmittanceParams(enabled=bool(opts["admittance"])),
            dt=1.0 / self.control_hz,
            ik_backend=self.ik_backend,
            **(WALKING_MODE if self.walking_mode else {}),
        )
        self.controller = WholeBodyController(
            self.model, robot_only_model(), params, opts["calibration"], skin=self.skin
        )
        m, d = self.model, self.data
        mujoco.mj_resetDataKeyframe(m, d, m.key(names.KEYFRAME_STAND).id)
        root = names.BAG_JOINT if self._box_kind == "bag" else names.BOX_JOINT
        box_adr = m.jnt_qposadr[m.joint(root).id]
        d.qpos[box_adr + 1] = opts["box_position"]
        mujoco.mj_forward(m, d)
        self.controller.reset(d)
        for _ in range(round(SETTLE_TIME * self.control_hz)):
            d.ctrl[:] = self.controller.tick(d)
            for _ in range(self._physics_per_tick):
                mujoco.mj_step(m, d)
        self.task.reset()
        self._walk_started = False
        self.episode_options = {k: v for k, v in opts.items() if k != "calibration"}
        self._clip_count = 0
        self._last_action = self.controller.rest_action.copy()
        obs = self._observation()
        info = {"is_success": False, "episode_options": dict(self.episode_options)}
        return obs, info

    def step(self, action):
        """Apply human arm poses for 0.1 s (``control_hz / 10`` controller ticks: 50 at 500 Hz)."""
        if self.controller is None:
            raise TactError("call reset() before step()")
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (ACTION_DIM,):
            raise ValueError(
                f"action has shape {a.shape}; expected ({ACTION_DIM},) (see lerobot_tact.features)"
            )
        if not np.all(np.isfinite(a)):
            bad = np.flatnonzero(~np.isfinite(a)).tolist()
            raise ValueError(f"action contains NaN or inf at indices {bad}; all 26 values must be finite")
        clipped = np.clip(a, self.action_space.low, self.action_space.high)
        n_clipped = int(np.sum(clipped != a))
        self._clip_count += n_clipped
        held = 0
        for sl in (ACT_L_WRIST_ROT6D, ACT_R_WRIST_ROT6D):
            if _degenerate_rot6d(clipped[sl]):
                clipped[sl] = self._last_action[sl]
                held += 1
        self._last_action = clipped
        self.controller.set_action(clipped)
        m, d = self.model, self.data
        unstable = False
        guarded = False
        for _ in range(self._ticks_per_step):
            d.ctrl[:] = self.controller.tick(d)
            guarded = guarded or self.controller.arm_guard_active
            for _ in range(self._physics_per_tick):
                mujoco.mj_step(m, d)
            # MuJoCo checks qpos, qvel and qacc inside mj_step and, on a NaN or a huge value, warns and
            # resets the data to qpos0 (which is finite): the warning counters are what tells.
            if any(w.number for w in self._divergence_counters):
                unstable = True
                break
        unstable = unstable or not (np.all(np.isfinite(d.qpos)) and np.all(np.isfinite(d.qvel)))
        if unstable:
            mujoco.mj_resetDataKeyframe(m, d, m.key(names.KEYFRAME_STAND).id)
            mujoco.mj_forward(m, d)
            status = TaskStatus(False, True, "sim_unstable", {}, {"reward_failure": -1.0})
        else:
            status = self.task.evaluate(m, d, ENV_DT)
            if self.task_name == "carry":
                status = self._carry(status)
        obs = self._observation()
        reward = float(sum(status.rewards.values()))
        terminated = bool(status.success or status.failed)
        info = {
            "is_success": bool(status.success),
            "fall": bool(status.flags.get("fall", False)),
            "failure_reason": status.reason,
            "sim_unstable": unstable,
            "action_clipped": n_clipped,
            "rot6d_held": held,
            "arm_guarded": guarded,
            **status.flags,
            **status.rewards,
            **{f"ctrl_{k}": v for k, v in self._scalar_diagnostics().items()},
        }
        return obs, reward, terminated, False, info

    def _carry(self, status: TaskStatus) -> TaskStatus:
        """Carry: start the walk once the box is held; succeed when the walk is over and it is still held."""
        held = status.flags.get("box_height", 0.0) > 0.10
        if not self._walk_started and self.task.held_time >= CARRY_START_HOLD:
            self.controller.walk_to(*CARRY_WALK)
            self._walk_started = True
        walking = self._walk_started and self.controller.is_walking
        status.flags["walking"] = walking
        done = self._walk_started and not walking and held
        status.success = bool(done and not status.failed)
        status.rewards["reward_success"] = 1.0 if status.success else 0.0
        return status

    def render(self):
        """Viewer-camera RGB frame (H, W, 3) uint8 for videos, the skin's discs drawn iff ``render_skin``."""
        if self.model is None:
            raise TactError("call reset() before render()")
        r = self._renderer(self.render_size)
        r.update_scene(self.data, names.VIEWER_CAMERA, scene_option=self._render_option)
        return r.render().copy()

    def render_head(self) -> np.ndarray:
        """The head camera's RGB frame (H, W, 3) uint8 at ``image_size``: the observation's ``pixels``.

        Of the current state, without the skin's discs (as the policy sees it).
        """
        if self.model is None:
            raise TactError("call reset() before render_head()")
        r = self._renderer(self.image_size)
        r.update_scene(self.data, names.HEAD_CAMERA, scene_option=self._head_option)
        return r.render().copy()

    def head_view(self) -> dict[str, int]:
        """What the head camera's frame shows: pixels of the task object and of the arms, and the frame's.

        The observation's view (``render_head``'s camera, size and options) rendered as a segmentation.
        ``object``: the box, or the bag's lobes; ``arms``: every geom from the shoulders out (upper arms,
        forearms, wrists, hands); ``frame``: all pixels. What the policy can see of the object and of the
        arms that hold it (the paper's bag is "out of view or occluded"). Costs one more head render.
        """
        if self.model is None:
            raise TactError("call reset() before head_view()")
        m = self.model
        arms = np.flatnonzero(arm_sides(m)[m.geom_bodyid] >= 0)
        r = self._renderer(self.image_size)
        r.update_scene(self.data, names.HEAD_CAMERA, scene_option=self._head_option)
        r.enable_segmentation_rendering()
        try:
            seg = r.render()
        finally:
            r.disable_segmentation_rendering()
        ids = np.where(seg[..., 1] == mujoco.mjtObj.mjOBJ_GEOM, seg[..., 0], -1)
        return {
            "object": int(np.count_nonzero(np.isin(ids, object_geoms(m)))),
            "arms": int(np.count_nonzero(np.isin(ids, arms))),
            "frame": int(ids.size),
        }

    def close(self):
        """Free the renderers (OpenGL contexts)."""
        for r in self._renderers.values():
            r.close()
        self._renderers = {}

    # ------------------------------------------------------------------ internals
    @property
    def rest_action(self) -> np.ndarray:
        """(26,) action of the operator's neutral pose (arms at rest): holds the robot still."""
        if self.controller is not None:
            return self.controller.rest_action.astype(np.float32)
        from lerobot_tact.controllers.retargeting import Retargeter
        from lerobot_tact.controllers.whole_body_controller import robot_arm_models, stand_arm_targets

        model = robot_only_model()
        q = model.key_qpos[0]
        retargeter = Retargeter(robot_arm_models(model, q), self._defaults["calibration"])
        return retargeter.inverse_map(stand_arm_targets(model, q)).astype(np.float32)

    def _load_scene(self, scene: SceneOptions) -> None:
        self.close()
        self._scene = scene
        self.model = _scene_model(scene)
        if self.model.opt.timestep != PHYSICS_DT:  # the tick and step counts are built on it
            raise TactError(f"the scene's timestep is {self.model.opt.timestep} s, expected {PHYSICS_DT} s")
        self.data = mujoco.MjData(self.model)
        # Live views of the divergence warning counters (indexing data.warning each tick costs 6 us).
        self._divergence_counters = [self.data.warning[w] for w in _DIVERGENCE_WARNINGS]
        self.skin = Skin(self.model, self.layout)
        self._state_qadr = np.array(
            [self.model.jnt_qposadr[self.model.joint(j).id] for j in names.ARM_JOINTS]
        )
        self._grip = [
            (
                self.model.jnt_qposadr[self.model.joint(j).id],
                self.model.jnt_range[self.model.joint(j).id].copy(),
            )
            for j in names.GRIPPER_JOINTS
        ]

    def _set_box_physics(self, mass: float, friction: float, stiffness: float) -> None:
        """Set this episode's box mass (solid-box inertia), sponge friction and sponge stiffness.

        Written into this env's model from the compiled scene's values each reset, so a reset always gives
        the box the episode's values. The stiffness scales the sponge's contact stiffness: MuJoCo's ``solref``
        time constant goes as ``1 / sqrt(stiffness)`` at a fixed damping ratio (a mass-spring's period).
        """
        m = self.model
        ref = _compiled_scene(self._scene)
        if self._box_kind == "bag":
            self._set_bag_physics(ref, mass, friction, stiffness)
            return
        b = m.body(names.BOX_BODY).id
        g = m.geom(names.BOX_GEOM).id
        m.body_mass[b] = mass
        m.body_inertia[b] = ref.body_inertia[b] * (mass / ref.body_mass[b])
        m.geom_friction[g, 0] = friction
        m.geom_solref[g, 0] = SPONGE_SOLREF[0] / math.sqrt(stiffness)
        mujoco.mj_setConst(m, self.data)

    def _set_bag_physics(self, ref: mujoco.MjModel, mass: float, friction: float, stiffness: float) -> None:
        """The bag's share of ``_set_box_physics``.

        Every body of the bag (core and lobes) scaled to the total ``mass``, the film's friction on every
        lobe, the lobes' springs scaled by ``stiffness`` and their damping by the square root of stiffness
        times mass, so the damping ratio stays ``soft_bag.LOBE_DAMPING_RATIO``.
        """
        m = self.model
        lobes = bag_lobes(m)
        bodies = np.r_[m.body(names.BAG_BODY).id, m.geom_bodyid[lobes.geoms]]
        scale = mass / ref.body_mass[bodies].sum()
        m.body_mass[bodies] = ref.body_mass[bodies] * scale
        m.body_inertia[bodies] = ref.body_inertia[bodies] * scale
        m.geom_friction[lobes.geoms, 0] = friction
        m.jnt_stiffness[lobes.joints] = ref.jnt_stiffness[lobes.joints] * stiffness
        dofs = m.jnt_dofadr[lobes.joints]
        m.dof_damping[dofs] = ref.dof_damping[dofs] * math.sqrt(stiffness * scale)
        mujoco.mj_setConst(m, self.data)

    def _renderer(self, size):
        if size not in self._renderers:
            self._renderers[size] = gl_backend.renderer(self.model, *size)
        return self._renderers[size]

    def _observation(self) -> dict:
        d = self.data
        grips = [np.clip((d.qpos[a] - r[0]) / (r[1] - r[0]), 0.0, 1.0) for a, r in self._grip]
        state = np.concatenate([d.qpos[self._state_qadr], grips]).astype(np.float32)
        img = self.render_head()
        tactile = np.clip(
            self.skin.read(d, self.tactile_mode), 0.0, self.observation_space[ENV_TACTILE_KEY].high
        )
        return {ENV_STATE_KEY: state, ENV_PIXELS_KEY: {ENV_CAMERA: img}, ENV_TACTILE_KEY: tactile}

    def _scalar_diagnostics(self) -> dict:
        out = {}
        for k, v in self.controller.diagnostics.items():
            if np.isscalar(v) and not isinstance(v, str):
                out[k] = float(v)
        return out


def _init_signature() -> inspect.Signature:
    """``KaleidoBoxEnv.__init__``'s signature with the options spelled out (``help``, ``inspect``)."""
    kw = inspect.Parameter.KEYWORD_ONLY
    params = list(inspect.signature(KaleidoBoxEnv.__init__).parameters.values())[:-1]  # without **options
    params += [
        inspect.Parameter(f.name, kw, default=f.default, annotation=f.type) for f in OPTION_FIELDS.values()
    ]
    return inspect.Signature(params)


KaleidoBoxEnv.__init__.__signature__ = _init_signature()
if KaleidoBoxEnv.__doc__ is not None:  # None under python -OO
    KaleidoBoxEnv.__doc__ = KaleidoBoxEnv.__doc__.replace("<options table>", "\n    ".join(options_table()))


def _degenerate_rot6d(r: np.ndarray) -> bool:
    a1, a2 = r[:3], r[3:]
    n1 = float(np.linalg.norm(a1))
    return n1 < ROT6D_EPS or float(np.linalg.norm(a2 - (a1 @ a2) / n1**2 * a1)) < ROT6D_EPS
