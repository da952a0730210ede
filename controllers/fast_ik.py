r"""Whole-body IK of :mod:`~lerobot_tact.controllers.whole_body_ik` without mink's per-task overhead.

:class:`FastWholeBodyIK` solves, every tick, *the same quadratic program* that ``mink.solve_ik`` builds for
the task set of :class:`~lerobot_tact.controllers.whole_body_ik.WholeBodyIK` (a ``ComTask``, two sole
``FrameTask`` s, a pelvis orientation ``FrameTask``, elbow and wrist ``RelativeFrameTask`` s w.r.t. the
pelvis, a ``PostureTask``, a ``ConfigurationLimit`` on the IK's joint ranges and a ``VelocityLimit``), with
the same solver, daqp. Only the assembly
differs: mink goes through per-task Python objects (frame-id look-ups, ``SE3`` objects, a Jacobian allocation
per task, a ``vstack``, qpsolvers' problem conversion), which costs ~0.4-0.6 ms per tick, more than the
~0.2 ms budget of a whole 500 Hz control tick. Here the QP is assembled from MuJoCo calls into preallocated
arrays, with one ``mj_kinematics`` + ``mj_comPos`` per tick and one batched matrix product for all frame
tasks, and handed to ``daqp.solve`` directly.

The QP (mink 1.3: ``solve_ik.py``, ``tasks/task.py``, ``limits/configuration_limit.py``) over the tangent
displacement :math:`\Delta q \in \mathbb{R}^{n_v}` (free-base dofs included) is

.. math::

    \min_{\Delta q} \tfrac12 \sum_i \| w_i \odot (J_i \Delta q + \alpha_i e_i) \|^2
        + \tfrac12 \big(\lambda + \textstyle\sum_i \mu_i\big) \|\Delta q\|^2
    \quad \text{s.t.} \quad \gamma (q_{min} - q) \le \Delta q \le \gamma (q_{max} - q),
    \ |\Delta q| \le v_{max} \, dt \ \text{on the limited dofs,}

where the weight :math:`w_i` is the task's cost vector itself (mink's ``Task._weighted_residual``: weighted
Jacobian ``cost[:, None] * J``, weighted error ``cost * (-gain * e)``; no square root, and ``dt`` is not in
the objective), the gains :math:`\alpha_i` are 1 (mink's default),
:math:`\mu_i = \text{lm\_damping}_i \|w_i \odot \alpha_i e_i\|^2` are the per-task Levenberg-Marquardt terms,
:math:`\lambda` is ``IKParams.damping`` and :math:`\gamma = 0.95` the ``ConfigurationLimit`` gain (per-dof
bounds) and :math:`v_{max}` the ``VelocityLimit`` (``whole_body_ik.velocity_limits``), both given to daqp
as simple bounds (their intersection: the same feasible set as mink's inequality rows). The joint ranges are
``whole_body_ik.limited_ranges`` (the waist's narrowed), and a joint state outside them is clipped into them
before the solve, as :class:`~lerobot_tact.controllers.whole_body_ik.WholeBodyIK` does. The velocity is
:math:`v = \Delta q / dt`; its free-base part is zeroed (the base is re-seeded from the simulation every tick)
before it is integrated with ``mj_integratePos``.

Task errors and Jacobians, as mink defines them (:math:`J_b = \mathrm{diag}(R^T, R^T) J_w` is the body
Jacobian: MuJoCo's world-aligned ``[jacp; jacr]`` rotated into the frame, as
``mink.Configuration.get_frame_jacobian``):

* CoM: :math:`e = c_{subtree(1)} - c^*`, :math:`J` = ``mj_jacSubtreeCom`` of body 1.
* Frame task (soles, pelvis): :math:`e = \log(T_{0b}^{-1} T_{0t})`,
  :math:`J = -\mathrm{jlog}(T_{0t}^{-1} T_{0b}) \, J_b`.
* Relative frame task (elbows, wrists; root r = pelvis): :math:`e = \log(T_{rt}^{-1} T_{rf})`,
  :math:`J = \mathrm{jlog}(T_{rt}^{-1} T_{rf}) \, (J_{b,f} - \mathrm{Ad}(T_{rf}^{-1}) J_{b,r})`. Since
  :math:`\mathrm{Ad}(T_{fr}) \mathrm{diag}(R_r^T, R_r^T)
  = \mathrm{diag}(R_f^T, R_f^T) [[I, [p_r - p_f]_\times], [0, I]]`, the bracket is
  :math:`\mathrm{diag}(R_f^T, R_f^T) (J_{w,f} - J_{w,r}(p_f))`, with :math:`J_{w,r}(p_f)` the Jacobian of
  the pelvis at the point :math:`p_f`. The pelvis moves only through its free joint, which carries every
  robot frame rigidly, so :math:`J_{w,r}(p_f)` is exactly the free-joint columns of :math:`J_{w,f}`: the
  bracket is :math:`J_{b,f}` with its free-joint columns zeroed.
* Posture: :math:`e = q \ominus q^*` with the free-joint dofs zeroed and :math:`J = I` with the free-joint
  columns zeroed, so its Hessian is the diagonal :math:`w^2` and it is added to the diagonal directly.

The SE(3) kernels are mink's own (its compiled ``_lie_ops_c`` when mink uses it, else ``mink.SE3``), so the
errors and ``jlog`` s are those mink computes; only the order of floating-point operations differs, and the
velocities agree with :class:`WholeBodyIK` to ~1e-14 relative (``tests/controllers/test_fast_ik.py``).
"""

from __future__ import annotations

import math
import os
from ctypes import c_int

import daqp
import mujoco
import numpy as np
from mink import SE3, SO3

from lerobot_tact.controllers.ik_tasks import FRAME_TASKS, check_ik_model, ik_task
from lerobot_tact.controllers.whole_body_ik import (
    SIDES,
    IKParams,
    IKTargets,
    limited_ranges,
    posture_costs,
    velocity_limits,
)
from lerobot_tact.envs import names
from lerobot_tact.errors import TactError

__all__ = ["FastWholeBodyIK"]

try:  # the native Lie-group kernels mink itself uses (same import rule as mink/tasks/frame_task.py)
    if os.environ.get("MINK_DISABLE_NATIVE", ""):
        raise ImportError
    from mink.lie import _lie_ops_c as _lie
except ImportError:  # mink without its C extension: its pure-Python SE3, as mink then does
    _lie = None


def _pose_py(xmat: np.ndarray, xpos: np.ndarray) -> np.ndarray:
    return SE3.from_rotation_and_translation(SO3.from_matrix(xmat.reshape(3, 3)), xpos).wxyz_xyz


def _inverse_multiply_py(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return (SE3(wxyz_xyz=a).inverse() @ SE3(wxyz_xyz=b)).wxyz_xyz


def _rminus_py(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return SE3(wxyz_xyz=a).rminus(SE3(wxyz_xyz=b))


def _jlog_py(t: np.ndarray) -> np.ndarray:
    return SE3(wxyz_xyz=t).jlog()


if _lie is None:
    _pose, _inverse_multiply, _rminus, _jlog = _pose_py, _inverse_multiply_py, _rminus_py, _jlog_py
else:
    _pose = _lie.xmat_xpos_to_wxyz_xyz  # (xmat (9,), xpos (3,)) -> wxyz_xyz (7,)
    _inverse_multiply = _lie.se3_inverse_multiply  # (a, b) -> a^-1 b
    _rminus = _lie.se3_rminus  # (a, b) -> log(b^-1 a)
    _jlog = _lie.se3_jlog  # T -> inverse right Jacobian of log at T, (6, 6)

_INF = 1e30  # daqp's infinity: a +-1e30 simple bound is no bound (free-base dofs, unlimited joints)

# Slots of the batched frame tasks (ik_tasks.FRAME_TASKS, reordered): the world frame tasks of sites (the
# soles), the relative frame tasks (root: the pelvis), then the pelvis frame task, so that the site frames and
# the relative tasks are contiguous.
_SOLE_TASKS = tuple(t.name for t in FRAME_TASKS if t.kind == "frame" and t.frame_type == "site")
_RELATIVE_TASKS = tuple(t.name for t in FRAME_TASKS if t.kind == "relative")
_BODY_TASKS = tuple(t for t in FRAME_TASKS if t.frame_type == "body")
if (
    len(_BODY_TASKS) != 1
    or _BODY_TASKS[0].kind != "frame"
    or _BODY_TASKS[0].frame != names.BASE_BODY
    or any(t.frame_type != "site" for t in FRAME_TASKS if t.kind == "relative")
):
    raise TactError(
        "FastWholeBodyIK needs the IK task table to hold site frame tasks, relative site tasks and one "
        f"body frame task, on the base {names.BASE_BODY!r}; got {FRAME_TASKS}"
    )
_SLOTS = (*_SOLE_TASKS, *_RELATIVE_TASKS, _BODY_TASKS[0].name)
_PELVIS_SLOT = len(_SLOTS) - 1


# ------------------------------------------------------------------------------------------------------------
# One function per task type: its error and Jacobian, exactly as the mink task defines them.
# ------------------------------------------------------------------------------------------------------------


def com_task(
    model: mujoco.MjModel, data: mujoco.MjData, target: np.ndarray, jac_out: np.ndarray
) -> np.ndarray:
    """``mink.ComTask``: returns the error ``subtree_com[1] - target`` (3,), its Jacobian into ``jac_out``."""
    mujoco.mj_jacSubtreeCom(model, data, jac_out, 1)
    return data.subtree_com[1] - target


def frame_task(target: np.ndarray, frame: np.ndarray, error_out: np.ndarray, factor_out: np.ndarray) -> None:
    """``mink.FrameTask``: error ``log(T_0b^-1 T_0t)`` (6,) and Jacobian ``factor @ J_b``, factor (6, 6).

    Args:
        target: (7,) target pose ``T_0t`` in the world (wxyz_xyz).
        frame: (7,) current frame pose ``T_0b`` (wxyz_xyz).
        error_out: (6,) receives the error.
        factor_out: (6, 6) receives ``-jlog(T_0t^-1 T_0b)``, the Jacobian being ``factor_out @ J_b(frame)``.
    """
    error_out[:] = _rminus(target, frame)
    np.negative(_jlog(_inverse_multiply(target, frame)), out=factor_out)


def relative_frame_task(
    target: np.ndarray, frame: np.ndarray, root: np.ndarray, error_out: np.ndarray, factor_out: np.ndarray
) -> None:
    """``mink.RelativeFrameTask``: error ``log(T_rt^-1 T_rf)`` (6,), Jacobian ``F (J_bf - Ad(T_fr) J_br)``.

    Args:
        target: (7,) target pose ``T_rt`` in the root frame (wxyz_xyz).
        frame: (7,) current frame pose ``T_0f`` in the world.
        root: (7,) current root pose ``T_0r`` in the world.
        error_out: (6,) receives the error.
        factor_out: (6, 6) receives ``F = jlog(T_rt^-1 T_rf)``. (With the pelvis as the root, the bracket is
            the frame's body Jacobian with its free-joint columns zeroed: see the module docstring.)
    """
    t_rf = _inverse_multiply(root, frame)
    error_out[:] = _rminus(t_rf, target)
    factor_out[:] = _jlog(_inverse_multiply(target, t_rf))


def posture_task(
    model: mujoco.MjModel, q: np.ndarray, target: np.ndarray, free_dofs: slice | np.ndarray
) -> np.ndarray:
    """``mink.PostureTask``: error ``q - q*`` (nv,), free-joint dofs zeroed (Jacobian: I, likewise)."""
    error = np.empty(model.nv)
    mujoco.mj_differentiatePos(model, error, 1.0, target, q)
    error[free_dofs] = 0.0
    return error


def _index(ids: list[int]) -> slice | np.ndarray:
    """A slice for contiguous ids (cheaper indexing), else an index array."""
    if ids and ids == list(range(ids[0], ids[0] + len(ids))):
        return slice(ids[0], ids[0] + len(ids))
    return np.array(ids, dtype=int)


class FastWholeBodyIK:
    """Drop-in replacement of :class:`~lerobot_tact.controllers.whole_body_ik.WholeBodyIK`: the same QP.

    See the module docstring for the QP. ``data`` (the IK model's ``MjData``) holds the integrated
    configuration after :meth:`solve`; its kinematics are refreshed lazily (next :meth:`solve`,
    :meth:`residuals`).

    Args:
        model: robot-only model, robot as body 1 named ``pelvis`` with the free joint, with sites
            ``<side>_sole``, ``<side>_elbow``, ``<side>_wrist``.
        q_init: (nq,) initial configuration (e.g. the ``stand`` keyframe); also the posture target.
        params: task weights (``params.solver`` must be ``"daqp"``: this class calls daqp directly).
        gripper_joints: side -> gripper joint name (set directly from the opening command).
        base_mode: ``"measured"`` (default): :meth:`solve` re-seeds the floating base with the simulated one
            every tick and discards the QP's base velocity. ``"integrated"``: the IK keeps and integrates its
            own floating base (mc_rtc's "control robot"; ``solve(None, ...)``), so the legs get the whole
            correction (see ``whole_body_ik.BASE_MODES``).
    """

    LIMIT_GAIN = 0.95  # mink.ConfigurationLimit's default gain

    def __init__(
        self,
        model: mujoco.MjModel,
        q_init: np.ndarray,
        params: IKParams | None = None,
        gripper_joints: dict[str, str] | None = None,
        base_mode: str = "measured",
    ):
        self.params = p = IKParams() if params is None else params
        q_init = np.asarray(q_init, dtype=float)
        check_ik_model(model, q_init, base_mode)
        self.base_mode = base_mode
        if not np.isfinite(q_init).all():
            raise TactError("q_init must be finite")
        if p.solver != "daqp":
            raise TactError(f"FastWholeBodyIK solves with daqp only, got IKParams.solver={p.solver!r}")
        if (
            model.njnt == 0
            or model.jnt_type[0] != mujoco.mjtJoint.mjJNT_FREE
            or model.jnt_bodyid[0] != 1
            or model.body_dofnum[1] != 6
        ):
            raise TactError(
                "the IK model's pelvis must have the free joint (qpos[:7], the base) and no other joint"
            )
        self.model = model
        self.data = mujoco.MjData(model)
        nv = model.nv

        def site_id(name: str) -> int:
            i = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, name)
            if i < 0:
                raise TactError(f"the IK model has no site {name!r}")
            if model.body_rootid[model.site_bodyid[i]] != 1:
                raise TactError(f"site {name!r} must be on the robot (a descendant of the pelvis)")
            return i

        self._pelvis = 1
        site_of = {t.name: site_id(t.frame) for t in FRAME_TASKS if t.frame_type == "site"}
        self._slot = {t: i for i, t in enumerate(_SLOTS)}
        self._site_ids = np.array([site_of[t] for t in _SLOTS[:_PELVIS_SLOT]], dtype=int)
        n_frame = len(_SLOTS)

        # Preallocated per-tick buffers.
        # World-aligned [jacp; jacr] of every frame (for the relative tasks: relative to the pelvis).
        self._jw = np.zeros((n_frame, 6, nv))
        self._jw_rel = self._jw[self._slot[_RELATIVE_TASKS[0]] : self._slot[_RELATIVE_TASKS[-1]] + 1]
        self._xmat = np.zeros((n_frame, 9))  # frame rotations R_wf
        self._rt = self._xmat.reshape(n_frame, 3, 3).transpose(0, 2, 1)  # R_wf^T (a view)
        self._err = np.zeros((n_frame, 6))
        self._factor = np.zeros((n_frame, 6, 6))
        self._factor_body = np.zeros((n_frame, 6, 6))
        self._jac_com = np.zeros((3, nv))
        self._targets = np.tile([1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0], (n_frame, 1))  # mink's wxyz_xyz layout
        self._com_target = np.zeros(3)
        self._has_targets = False
        # Per-frame views into those buffers and into MjData (its arrays never move), fetched once.
        d, jw = self.data, self._jw
        self._site_jac_args = [(jw[i, :3], jw[i, 3:], site_of[t]) for i, t in enumerate(_SLOTS[:-1])]
        self._pelvis_jac = (jw[-1, :3], jw[-1, 3:])
        self._pelvis_pose = (d.xmat[self._pelvis], d.xpos[self._pelvis])

        def task_args(t: str) -> tuple:
            i = self._slot[t]
            return (
                self._targets[i],
                (d.site_xmat[site_of[t]], d.site_xpos[site_of[t]]),
                self._err[i],
                self._factor[i],
            )

        tv = {t: self._targets[i] for t, i in self._slot.items()}
        self._target_views = {
            s: (
                tv[f"{s}_foot"][:4],
                tv[f"{s}_foot"][4:],
                tv[f"{s}_elbow"][4:],
                tv[f"{s}_wrist"][:4],
                tv[f"{s}_wrist"][4:],
            )
            for s in SIDES
        }
        self._sole_task_args = [task_args(t) for t in _SOLE_TASKS]
        self._relative_task_args = [task_args(t) for t in _RELATIVE_TASKS]
        self._pelvis_task_args = (self._targets[-1], self._err[-1], self._factor[-1])
        # Stacked weighted residual: rows 0:3 CoM, then 6 rows per frame slot (zero-cost rows stay zero).
        n_rows = 3 + 6 * n_frame
        self._W = np.zeros((n_rows, nv))
        self._W_frames = self._W[3:].reshape(n_frame, 6, nv)
        self._e = np.zeros(n_rows)
        self._e_frames = self._e[3:].reshape(n_frame, 6)
        # Per-axis costs and lm_damping of each slot, from the table WholeBodyIK builds its mink tasks from.
        tasks = [ik_task(t) for t in _SLOTS]
        cost = np.array([[t.costs(p)[0]] * 3 + [t.costs(p)[1]] * 3 for t in tasks])
        self._cost_col = cost[:, :, None].copy()
        self._neg_cost = -cost
        self._lm_rows = np.r_[np.zeros(3), np.repeat([t.lm_damping for t in tasks], 6)]  # per-row lm_damping

        # Posture task: free-joint dofs are skipped (mink.utils.get_freejoint_dims).
        free = [
            d
            for j in range(model.njnt)
            if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE
            for d in range(model.jnt_dofadr[j], model.jnt_dofadr[j] + 6)
        ]
        self._free_dofs = _index(free)
        mask = np.ones(nv)
        mask[self._free_dofs] = 0.0
        self._posture_w2 = posture_costs(model, p) ** 2
        self._posture_diag = self._posture_w2 * mask
        self._posture_target = q_init.copy()

        # ConfigurationLimit: box bounds on the dofs of the limited hinge/slide joints.
        ranges = limited_ranges(model, p)
        dof, qadr, lo, hi = [], [], [], []
        for j in range(model.njnt):
            jt = model.jnt_type[j]
            if jt == mujoco.mjtJoint.mjJNT_FREE or not model.jnt_limited[j]:
                continue
            if jt == mujoco.mjtJoint.mjJNT_BALL:
                raise TactError(
                    f"limited ball joint {model.joint(j).name!r}: not supported by FastWholeBodyIK"
                )
            dof.append(int(model.jnt_dofadr[j]))
            qadr.append(int(model.jnt_qposadr[j]))
            lo.append(ranges[j, 0])
            hi.append(ranges[j, 1])
        self._lim_dof, self._lim_qadr = _index(dof), _index(qadr)
        self._lim_lower, self._lim_upper = np.array(lo), np.array(hi)
        # VelocityLimit: |dq| <= v_max dt on its joints' dofs (no bound elsewhere: 1e30 / dt stays huge).
        self._vmax = np.full(nv, _INF)
        for j, v in velocity_limits(model, p).items():
            self._vmax[model.jnt_dofadr[model.joint(j).id]] = v
        self._vmax_lim = self._vmax[self._lim_dof].copy()
        self._vel_only = np.setdiff1d(np.flatnonzero(self._vmax < _INF), np.arange(nv)[self._lim_dof])
        self._lb = np.full(nv, -_INF)
        self._ub = np.full(nv, _INF)
        self._no_rows = np.zeros((0, nv))
        self._sense = np.zeros(nv, dtype=c_int)

        self._gripper = {}
        for s, j in (gripper_joints or {}).items():
            if s not in SIDES:
                raise TactError(f"gripper_joints keys must be in {SIDES}, got {s!r}")
            jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, j)
            if jid < 0:
                raise TactError(f"the IK model has no gripper joint {j!r}")
            self._gripper[s] = (
                int(model.jnt_qposadr[jid]),
                float(model.jnt_range[jid, 0]),
                float(model.jnt_range[jid, 1] - model.jnt_range[jid, 0]),
            )

        self._q_backup = np.empty(model.nq)
        self._last_v = np.zeros(nv)
        self.data.qpos[:] = q_init
        self._forward()

    # --------------------------------------------------------------------------------------------------------
    # Public API (as WholeBodyIK)
    # --------------------------------------------------------------------------------------------------------

    @property
    def q(self) -> np.ndarray:
        """Current IK configuration (nq,)."""
        return self.data.qpos.copy()

    def reset(self, q: np.ndarray) -> None:
        """Reset the IK state to a full configuration (nq,), which also becomes the posture target."""
        q = np.asarray(q, dtype=float)
        if q.shape != (self.model.nq,):
            raise TactError(f"q has shape {q.shape}, expected ({self.model.nq},)")
        if not np.isfinite(q).all():
            raise TactError("q must be finite")
        self.data.qpos[:] = q
        self._posture_target = q.copy()
        self._forward()

    def solve(self, base_qpos: np.ndarray | None, targets: IKTargets, dt: float) -> np.ndarray:
        """One IK tick.

        Args:
            base_qpos: (7,) simulated floating base (position, quaternion w x y z) to re-seed the IK with
                (``"measured"`` base mode); None in the ``"integrated"`` one.
            targets: this tick's targets.
            dt: control period [s].

        Returns:
            (nq - 7,) joint position commands in the model's joint order.

        Raises:
            TactError: for a bad ``dt``, base pose or targets (wrong shapes, missing sides, non-finite
                values), or when daqp finds no solution. The IK state is then left as it was.
        """
        if not (dt > 0.0 and math.isfinite(dt)):
            raise TactError(f"dt must be a finite number > 0 [s], got {dt}")
        integrated = self.base_mode == "integrated"
        if integrated and base_qpos is not None:
            raise TactError("base_mode 'integrated': the IK integrates its own base, call solve(None, ...)")
        if not integrated and getattr(base_qpos, "shape", None) != (7,):
            raise TactError(f"base_qpos must be a (7,) array, got shape {getattr(base_qpos, 'shape', None)}")
        self._set_targets(targets)
        d = self.data
        self._q_backup[:] = d.qpos
        if not integrated:
            d.qpos[:7] = base_qpos
        for s, (adr, lo, span) in self._gripper.items():
            d.qpos[adr] = lo + min(max(float(targets.grippers[s]), 0.0), 1.0) * span
        d.qpos[self._lim_qadr] = np.clip(d.qpos[self._lim_qadr], self._lim_lower, self._lim_upper)
        self._forward()
        try:
            H, c = self._objective()
            if not math.isfinite(c @ c):
                raise TactError(
                    "non-finite IK problem: check base_qpos, the targets and the gripper openings"
                )
            self._bounds(dt)
            x, _, exitflag, _ = daqp.solve(H, c, self._no_rows, self._ub, self._lb, self._sense)
            if exitflag <= 0:
                raise TactError(f"daqp found no IK solution (exitflag {exitflag})")
        except TactError:
            d.qpos[:] = self._q_backup
            self._forward()
            raise
        v = x / dt
        if not integrated:
            v[:6] = 0.0  # the base is not actuated: its motion comes from the simulation
        self._last_v = v
        mujoco.mj_integratePos(self.model, d.qpos, v, dt)
        self._stale = True  # refreshed lazily: the next tick re-seeds the base and recomputes anyway
        return d.qpos[7:].copy()

    def sole_poses(self) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """Sole site poses ``{side: (pos (3,), R (3, 3))}`` of the current IK configuration (copies)."""
        if self._stale:
            self._forward()
        d = self.data
        return {
            s: (d.site_xpos[self._site_ids[i]].copy(), d.site_xmat[self._site_ids[i]].reshape(3, 3).copy())
            for i, s in enumerate(SIDES)
        }

    def residuals(self) -> dict[str, float]:
        """Position errors of the arm and foot tasks at the current IK state [m], and the CoM error."""
        if not self._has_targets:
            raise TactError("residuals() needs targets: call solve() first")
        if self._stale:
            self._forward()
        com_error = com_task(self.model, self.data, self._com_target, self._jac_com)
        self._frame_tasks()
        out = {"com": float(np.linalg.norm(com_error))}
        for s in SIDES:
            for k in ("foot", "elbow", "wrist"):
                out[f"{s}_{k}"] = float(np.linalg.norm(self._err[self._slot[f"{s}_{k}"], :3]))
        return out

    # --------------------------------------------------------------------------------------------------------
    # QP assembly
    # --------------------------------------------------------------------------------------------------------

    def _forward(self) -> None:
        """Frame poses and Jacobian prerequisites (what ``mink.Configuration.update`` computes)."""
        mujoco.mj_kinematics(self.model, self.data)
        mujoco.mj_comPos(self.model, self.data)
        self._stale = False

    def _set_targets(self, tg: IKTargets) -> None:
        """Check the targets and copy them into the wxyz_xyz buffers (as the mink tasks' ``set_target``)."""
        try:
            if tg.com.shape != (3,):
                raise TactError(f"targets.com has shape {tg.com.shape}, expected (3,)")
            for s in SIDES:
                for what, arr, shape in (
                    ("feet", tg.feet[s], (4, 4)),
                    ("elbows", tg.elbows[s], (3,)),
                    ("wrists", tg.wrists[s], (3,)),
                    ("wrist_rotations", tg.wrist_rotations[s], (3, 3)),
                ):
                    if arr.shape != shape:
                        raise TactError(f"targets.{what}[{s!r}] has shape {arr.shape}, expected {shape}")
                if s in self._gripper:
                    float(tg.grippers[s])
            yaw = float(tg.pelvis_yaw)
        except (KeyError, AttributeError, TypeError, ValueError) as exc:
            raise TactError(
                f"bad IK targets ({type(exc).__name__}: {exc}); every side in {SIDES} needs array targets"
            ) from exc
        # Only now write the buffers, so that rejected targets leave the previous ones in place.
        self._com_target[:] = tg.com
        for s, (foot_q, foot_p, elbow_p, wrist_q, wrist_p) in self._target_views.items():
            mujoco.mju_mat2Quat(foot_q, tg.feet[s][:3, :3].ravel())  # as mink.SO3.from_matrix
            foot_p[:] = tg.feet[s][:3, 3]
            elbow_p[:] = tg.elbows[s]  # the rotation stays the identity: a position-only target
            mujoco.mju_mat2Quat(wrist_q, tg.wrist_rotations[s].ravel())
            wrist_p[:] = tg.wrists[s]
        pelvis = self._targets[_PELVIS_SLOT]  # pure yaw rotation, zero translation (position cost 0)
        pelvis[0] = math.cos(yaw / 2)
        pelvis[3] = math.sin(yaw / 2)
        self._has_targets = True

    def _frame_tasks(self) -> None:
        """World-aligned Jacobians, errors and jlog factors of all frame and relative frame tasks."""
        m, d = self.model, self.data
        for jacp, jacr, sid in self._site_jac_args:
            mujoco.mj_jacSite(m, d, jacp, jacr, sid)
        mujoco.mj_jacBody(m, d, *self._pelvis_jac, self._pelvis)
        # Minus the pelvis' motion at the frame = zeroing the free-joint columns (module docstring).
        self._jw_rel[:, :, :6] = 0.0
        np.take(d.site_xmat, self._site_ids, axis=0, out=self._xmat[:_PELVIS_SLOT])
        self._xmat[_PELVIS_SLOT] = d.xmat[self._pelvis]
        root = _pose(*self._pelvis_pose)
        for target, pose, err, factor in self._sole_task_args:
            frame_task(target, _pose(*pose), err, factor)
        frame_task(self._pelvis_task_args[0], root, *self._pelvis_task_args[1:])
        for target, pose, err, factor in self._relative_task_args:
            relative_frame_task(target, _pose(*pose), root, err, factor)

    def _objective(self) -> tuple[np.ndarray, np.ndarray]:
        """QP Hessian and linear term, as ``mink.solve_ik._compute_qp_objective``."""
        nv = self.model.nv
        W, e = self._W, self._e
        # CoM rows.
        com_error = com_task(self.model, self.data, self._com_target, self._jac_com)
        w_com = self.params.com_cost
        np.multiply(self._jac_com, w_com, out=W[:3])
        np.multiply(com_error, -w_com, out=e[:3])
        # Frame rows, batched: W_i = cost_i * (F_i diag(R_i^T, R_i^T)) Jw_i, e_i = -cost_i * err_i.
        self._frame_tasks()
        fb = self._factor_body
        np.matmul(self._factor.reshape(-1, 12, 3), self._rt, out=fb.reshape(-1, 12, 3))  # F diag(R^T, R^T)
        fb *= self._cost_col
        np.matmul(fb, self._jw, out=self._W_frames)
        np.multiply(self._neg_cost, self._err, out=self._e_frames)
        mu = float((self._lm_rows * e) @ e)  # sum of the tasks' lm_damping * |weighted error|^2
        H = W.T @ W
        c = -(e @ W)
        # Posture task (masked identity Jacobian): Hessian cost^2 on the diagonal, linear term cost^2 * e.
        H.flat[:: nv + 1] += self._posture_diag + (self.params.damping + mu)
        c += self._posture_w2 * posture_task(
            self.model, self.data.qpos, self._posture_target, self._free_dofs
        )
        return H, c

    def _bounds(self, dt: float) -> None:
        """``mink.ConfigurationLimit`` and ``VelocityLimit`` as daqp simple bounds (their intersection).

        ``gain (q_min - q) <= dq <= gain (q_max - q)`` and ``|dq| <= v_max dt``.
        """
        q = self.data.qpos[self._lim_qadr]
        g = self.LIMIT_GAIN
        step = self._vmax_lim * dt
        self._ub[self._lim_dof] = np.minimum(g * (self._lim_upper - q), step)
        self._lb[self._lim_dof] = np.maximum(-(g * (q - self._lim_lower)), -step)
        if self._vel_only.size:
            self._ub[self._vel_only] = self._vmax[self._vel_only] * dt
            self._lb[self._vel_only] = -self._vmax[self._vel_only] * dt
