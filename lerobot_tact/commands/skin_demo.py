"""``lerobot-tact skin-demo``: stand the robot, press the box on its forearms and chest, and picture the skin.

MuJoCo physics all the way: the robot holds the ``stand`` keyframe with its PD position actuators alone
(no balance controller yet) while its arm targets move from the rest posture to a hug posture; the box is
moved only by an external wrench (``xfrc_applied``), a virtual hand that carries its weight, pushes it back
against the chest and damps its motion. Nothing is teleported once the simulation runs. Timeline [s]:

* 0.0-0.8: the arms open forward at chest height; the box floats in front of the robot.
* 0.8-1.6: the virtual hand pushes the box back against the chest.
* 1.6-2.4: the arm targets close in, so the forearms squeeze the box's sides against the chest.
* 2.4-3.0: hold; then the skin is read and the pictures are rendered.

Writes ``head_camera.png`` (the 96x128 head camera, upscaled 4x for viewing), ``head_camera_raw.png`` (96x128,
what the policy sees), ``overview.png`` (640x480 viewer camera, skin cells shown) and ``skin.png`` (touch and
proximity of the 163 cells on an unrolled body map) to the output folder, and prints a one-line summary.
"""

from __future__ import annotations

import argparse
import dataclasses
import pathlib

import numpy as np

ARM_JOINTS = ("shoulder_pitch", "shoulder_roll", "shoulder_yaw", "elbow")
"""The arm joints posed by the demo (the wrist joints stay at 0: hands straight ahead)."""

FOREARM_HEIGHT = 1.18
"""Height of the forearm axes in the hug [m]: below the box's middle, at the lower rows of the chest."""

ELBOW_BEHIND_CHEST = 0.015
"""The elbows sit this far behind the chest skin [m], so the forearm skin starts at the box's back edge."""

ARM_OPEN_CLEARANCE = 0.065
"""Gap between the forearms and the box's sides with the arms open [m]."""

SQUEEZE_DEPTH = 0.015
"""The hug targets put the forearm surfaces this far inside the box's side faces [m]: the position servos then
squeeze the box (with the shoulder gains, some tens of newtons per arm)."""

BOX_HEIGHT = 1.25
"""Height at which the virtual hand holds the box's centre [m]: the box then covers the chest lattice."""

BOX_START_GAP = 0.12
"""Initial gap between the box's back face and the chest [m]."""

PUSH_FORCE = 15.0
"""Force with which the virtual hand pushes the box back against the chest [N]."""

HOLD_STIFFNESS = 300.0
HOLD_DAMPING = 30.0
"""Virtual hand's spring [N/m] and damper [N s/m] holding the box's height and lateral position."""

ROT_STIFFNESS = 3.0
ROT_DAMPING = 0.3
"""Virtual hand's rotational spring [N m/rad] and damper [N m s/rad] keeping the box upright."""

PHASES = (0.8, 1.6, 2.4, 3.0)
"""End times of the four phases [s]: open the arms, push the box in, close the arms, hold."""

HEAD_UPSCALE = 4
"""Upscaling of the saved head camera picture for viewing."""


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Add the ``skin-demo`` subcommand."""
    p = subparsers.add_parser(
        "skin-demo",
        help="press the box against the robot and picture the skin",
        description="Stand the robot, press the box against its forearms and chest, and picture the skin.",
    )
    p.add_argument("--out", default="outputs/skin_demo", help="output folder (default: outputs/skin_demo)")
    return p


def run(args: argparse.Namespace) -> int:
    """Run the demo into ``args.out``."""
    result = run_demo(pathlib.Path(args.out))
    print(result.summary())
    for path in result.files:
        print(f"wrote {path}")
    return 0


@dataclasses.dataclass
class DemoResult:
    """What the demo measured and wrote.

    Attributes:
        patch_names: (P,) patch names.
        active_touch: (P,) touching cells per patch.
        patch_cells: (P,) cells per patch.
        wrench_norms: (P,) norm of each patch's contact force [N].
        active_proximity: cells with a proximity reading.
        pelvis_shift: horizontal pelvis displacement since the start [m].
        soles_flat: both soles flat on the floor at the end (at least 3 floor contacts each).
        files: paths written.
    """

    patch_names: tuple[str, ...]
    active_touch: np.ndarray
    patch_cells: np.ndarray
    wrench_norms: np.ndarray
    active_proximity: int
    pelvis_shift: float
    soles_flat: bool
    files: list[pathlib.Path]

    def summary(self) -> str:
        """One line: touching cells per patch and patch force norms (patches with contact only)."""
        parts = [
            f"{n} {a}/{c} {f:.1f}N"
            for n, a, c, f in zip(
                self.patch_names, self.active_touch, self.patch_cells, self.wrench_norms, strict=True
            )
            if a or f > 0
        ]
        return (
            f"demo: touch cells {int(self.active_touch.sum())}/{int(self.patch_cells.sum())} "
            f"[{', '.join(parts) or 'none'}], proximity cells {self.active_proximity}, "
            f"pelvis moved {1000 * self.pelvis_shift:.1f} mm, "
            f"soles {'flat' if self.soles_flat else 'NOT flat'}"
        )


def _smoothstep(s: float) -> float:
    s = min(max(s, 0.0), 1.0)
    return s * s * (3.0 - 2.0 * s)


def _arm_pose(model, data, elbow: np.ndarray, wrist: np.ndarray) -> dict[str, float]:
    """Left-arm joint angles putting the elbow and the forearm's far end at the given world points (IK).

    A small least-squares position IK over ``ARM_JOINTS`` within their joint ranges, from the current state.
    """
    import mujoco
    from scipy.optimize import least_squares

    joints = [model.joint(f"l_{j}") for j in ARM_JOINTS]
    adr = [j.qposadr[0] for j in joints]
    scratch = mujoco.MjData(model)
    scratch.qpos[:] = data.qpos
    forearm, wrist_body = model.body("l_forearm").id, model.body("l_wrist").id

    def residual(x):
        scratch.qpos[adr] = x
        mujoco.mj_kinematics(model, scratch)
        return np.concatenate([scratch.xpos[forearm] - elbow, scratch.xpos[wrist_body] - wrist])

    lo = np.array([j.range[0] for j in joints])
    hi = np.array([j.range[1] for j in joints])
    x0 = np.clip([-0.4, 0.0, 0.0, -1.2], lo, hi)
    sol = least_squares(residual, x0, bounds=(lo, hi))
    return dict(zip(ARM_JOINTS, sol.x.tolist(), strict=True))


def _arm_targets(model, pose: dict[str, float]) -> dict[int, float]:
    """Actuator index -> target for both arms from a left-arm pose (the right arm mirrored)."""
    from lerobot_tact.envs.scene import _MIRRORED_ARM

    out = {}
    for side in ("l", "r"):
        for j, v in pose.items():
            out[model.actuator(f"{side}_{j}").id] = -v if (side == "r" and j in _MIRRORED_ARM) else v
    return out


def run_demo(out: pathlib.Path) -> DemoResult:
    """Simulate the press, render the pictures and write them to ``out``."""
    import mujoco
    from PIL import Image

    from lerobot_tact.envs import names
    from lerobot_tact.envs.scene import compile_scene
    from lerobot_tact.envs.skin import Skin
    from lerobot_tact.envs.skin_layout import default_skin_layout
    from lerobot_tact.features import IMAGE_SHAPE
    from lerobot_tact.skin_plot import plot_skin

    out.mkdir(parents=True, exist_ok=True)
    model = compile_scene()
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key(names.KEYFRAME_STAND).id)
    layout = default_skin_layout()
    skin = Skin(model, layout)

    # Initial condition (before any step): the box floats upright in front of the chest.
    mujoco.mj_forward(model, data)
    torso = model.body(names.TORSO_BODY).id
    chest = layout.patch_cells("chest")
    chest_x = float(skin.cell_frames(data)[0][chest, 0].mean())
    box = model.body(names.BOX_BODY).id
    box_q = model.jnt_qposadr[model.joint(names.BOX_JOINT).id]
    box_v = model.jnt_dofadr[model.joint(names.BOX_JOINT).id]
    half_depth = float(model.geom(names.BOX_GEOM).size[0])
    data.qpos[box_q : box_q + 3] = [chest_x + half_depth + BOX_START_GAP, data.xpos[torso][1], BOX_HEIGHT]
    data.qpos[box_q + 3 : box_q + 7] = [1, 0, 0, 0]
    mujoco.mj_forward(model, data)
    box_mass = float(model.body_subtreemass[box])
    gravity = -model.opt.gravity[2]
    pelvis0 = data.body(names.BASE_BODY).xpos.copy()

    # Arm targets: forearms horizontal along the box's sides, open, then squeezing.
    half_width = float(model.geom(names.BOX_GEOM).size[1])
    radius = float(model.geom("l_forearm").size[0])
    length = float(np.linalg.norm(model.body("l_wrist").pos))
    elbow_x = chest_x - ELBOW_BEHIND_CHEST
    poses = {}
    for name, y in (
        ("open", half_width + radius + ARM_OPEN_CLEARANCE),
        ("hug", half_width + radius - SQUEEZE_DEPTH),
    ):
        elbow = np.array([elbow_x, y, FOREARM_HEIGHT])
        poses[name] = _arm_pose(model, data, elbow, elbow + [length, 0.0, 0.0])
    open_t, hug_t = _arm_targets(model, poses["open"]), _arm_targets(model, poses["hug"])
    rest = {a: data.ctrl[a] for a in open_t}
    hold_yz = data.qpos[box_q + 1 : box_q + 3].copy()
    t_open, t_push, t_close, t_end = PHASES
    while data.time < t_end:
        t = data.time
        if t < t_open:
            s = _smoothstep(t / t_open)
            targets = {a: (1 - s) * rest[a] + s * open_t[a] for a in rest}
        else:
            s = _smoothstep((t - t_push) / (t_close - t_push))
            targets = {a: (1 - s) * open_t[a] + s * hug_t[a] for a in rest}
        for a, v in targets.items():
            data.ctrl[a] = v
        # The virtual hand: weight carried, height and lateral position held, pushed back from t_open on.
        vel = data.qvel[box_v : box_v + 6]  # linear (world), angular (body frame)
        pos = data.qpos[box_q : box_q + 3]
        f = np.zeros(3)
        f[1:] = HOLD_STIFFNESS * (hold_yz - pos[1:]) - HOLD_DAMPING * vel[1:3]
        f[2] += box_mass * gravity
        f[0] = (-PUSH_FORCE if t >= t_open else 0.0) - HOLD_DAMPING * vel[0]
        quat_err = np.zeros(3)
        mujoco.mju_subQuat(quat_err, np.array([1.0, 0, 0, 0]), data.qpos[box_q + 3 : box_q + 7])
        rot = data.xmat[box].reshape(3, 3)
        torque = rot @ (ROT_STIFFNESS * quat_err - ROT_DAMPING * vel[3:6])
        data.xfrc_applied[box, :3] = f
        data.xfrc_applied[box, 3:] = torque
        mujoco.mj_step(model, data)
    mujoco.mj_forward(model, data)  # sensors at the final state

    touch = skin.touch(data)
    proximity = skin.proximity(data)
    wrenches = skin.patch_wrenches(data)
    files = _render(model, data, out, IMAGE_SHAPE, Image)
    skin_png = out / "skin.png"
    plot_skin(
        layout,
        touch,
        proximity,
        str(skin_png),
        title=f"e-skin at t = {data.time:.1f} s: box pressed against the forearms and chest",
    )
    files.append(skin_png)
    counts = np.array([len(layout.patch_cells(p)) for p in layout.patch_names])
    active = np.array([int(np.count_nonzero(touch[layout.patch_cells(p)] > 0)) for p in layout.patch_names])
    norms = np.array([float(np.linalg.norm(wrenches[p].force)) for p in layout.patch_names])
    shift = float(np.linalg.norm((data.body(names.BASE_BODY).xpos - pelvis0)[:2]))
    floor = model.geom(names.FLOOR_GEOM).id
    flat = all(
        sum(
            {c.geom1, c.geom2} == {model.geom(names.SOLE_GEOMS[s]).id, floor}
            for c in data.contact[: data.ncon]
        )
        >= 3
        for s in names.SIDES
    )
    return DemoResult(
        layout.patch_names, active, counts, norms, int(np.count_nonzero(proximity > 0)), shift, flat, files
    )


def _render(model, data, out: pathlib.Path, image_shape, Image) -> list[pathlib.Path]:
    """Head camera (skin sites hidden, as in the env) and overview (skin sites shown) pictures."""
    import mujoco

    from lerobot_tact.envs import names
    from lerobot_tact.errors import TactError

    h, w, _ = image_shape
    head_opt = mujoco.MjvOption()
    head_opt.sitegroup[2] = 0  # skin cell discs: invisible to the robot's own camera, and much cheaper
    try:
        head_renderer = mujoco.Renderer(model, h, w)
    except Exception as e:  # no OpenGL backend
        raise TactError(
            f"cannot render ({type(e).__name__}: {e}); run headless with MUJOCO_GL=egl (or osmesa)"
        ) from e
    with head_renderer as r:
        r.update_scene(data, camera=names.HEAD_CAMERA, scene_option=head_opt)
        head = r.render()
    with mujoco.Renderer(model, 480, 640) as r:
        r.update_scene(data, camera=names.VIEWER_CAMERA)
        overview = r.render()
    paths = [out / "head_camera_raw.png", out / "head_camera.png", out / "overview.png"]
    Image.fromarray(head).save(paths[0])
    Image.fromarray(head).resize((w * HEAD_UPSCALE, h * HEAD_UPSCALE), Image.NEAREST).save(paths[1])
    Image.fromarray(overview).save(paths[2])
    return paths
