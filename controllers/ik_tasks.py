"""The whole-body IK's task table and backend interface, shared by the mink and the fast backend.

:data:`FRAME_TASKS` lists the frame tasks of the IK (both soles, the pelvis orientation, the elbows and the
wrists relative to the pelvis) with their model frames, the :class:`~lerobot_tact.controllers.whole_body_ik.
IKParams` fields that weight them and their Levenberg-Marquardt damping.
:class:`~lerobot_tact.controllers.whole_body_ik.WholeBodyIK` builds its mink tasks from it and
:class:`~lerobot_tact.controllers.fast_ik.FastWholeBodyIK` its QP rows, so the two solve the same problem by
construction. The CoM and posture tasks, the limits and the solver are in ``whole_body_ik``.

:class:`IKBackend` is what the whole-body controller needs of an IK (``whole_body_controller.IK_BACKENDS``).
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING, Protocol, runtime_checkable

import mujoco
import numpy as np

from lerobot_tact.envs import names
from lerobot_tact.errors import TactError

if TYPE_CHECKING:
    from lerobot_tact.controllers.whole_body_ik import IKParams, IKTargets

__all__ = [
    "BASE_MODES",
    "FRAME_TASKS",
    "FRAME_TASK_KINDS",
    "IKBackend",
    "IKFrameTask",
    "check_ik_model",
    "ik_task",
]

BASE_MODES = ("measured", "integrated")
"""How the IK's floating base evolves. ``"measured"``: re-seeded from the simulated base every tick, the QP's
base velocity discarded (the default; the arms and standing balance were tuned with it). ``"integrated"``: the
IK integrates its own base (mc_rtc's "control robot", as the authors' BaselineWalkingController does), so the
joints get the whole correction the QP computes; needed for walking (with the measured base, the correction
went into the base dofs and was thrown away, and the support leg sagged)."""

FRAME_TASK_KINDS = ("frame", "relative")
"""``frame``: a pose in the world (``mink.FrameTask``); ``relative``: a pose in the pelvis frame
(``mink.RelativeFrameTask``, root :data:`~lerobot_tact.envs.names.BASE_BODY`)."""

_FRAME_TYPES = ("site", "body")


@dataclasses.dataclass(frozen=True)
class IKFrameTask:
    """One frame task of the whole-body IK.

    Attributes:
        name: Task name (``l_foot``, ``pelvis``, ``r_wrist``, ...), the key of the IKs' residuals.
        role: ``foot``, ``pelvis``, ``elbow`` or ``wrist`` (which :class:`IKTargets` field sets it).
        side: Side prefix (:data:`~lerobot_tact.envs.names.SIDES`), or None for the pelvis.
        kind: One of :data:`FRAME_TASK_KINDS`.
        frame: Name of the model element the task moves.
        frame_type: ``site`` or ``body``.
        position_cost: ``IKParams`` field of the position cost (per axis), or None for cost 0.
        orientation_cost: ``IKParams`` field of the orientation cost (per axis), or None for cost 0.
        lm_damping: Levenberg-Marquardt damping of the task [-] (mink's ``lm_damping``).
    """

    name: str
    role: str
    side: str | None
    kind: str
    frame: str
    frame_type: str
    position_cost: str | None
    orientation_cost: str | None
    lm_damping: float

    def __post_init__(self) -> None:
        if self.kind not in FRAME_TASK_KINDS:
            raise TactError(f"kind={self.kind!r} is not allowed: expected one of {FRAME_TASK_KINDS}")
        if self.frame_type not in _FRAME_TYPES:
            raise TactError(f"frame_type={self.frame_type!r} is not allowed: expected one of {_FRAME_TYPES}")
        if self.side is not None and self.side not in names.SIDES:
            raise TactError(f"side={self.side!r} is not allowed: expected None or one of {names.SIDES}")
        if not self.lm_damping >= 0:
            raise TactError(f"lm_damping={self.lm_damping!r} is not allowed: it must be a number >= 0")

    def costs(self, params: IKParams) -> tuple[float, float]:
        """``(position cost, orientation cost)`` of the task under ``params``."""
        return (
            0.0 if self.position_cost is None else getattr(params, self.position_cost),
            0.0 if self.orientation_cost is None else getattr(params, self.orientation_cost),
        )


FOOT_LM_DAMPING = 1.0
"""``lm_damping`` of the sole tasks [-]."""

ARM_LM_DAMPING = 0.1
"""``lm_damping`` of the elbow and wrist tasks [-]."""

FRAME_TASKS: tuple[IKFrameTask, ...] = (
    *(
        IKFrameTask(
            f"{s}_foot",
            "foot",
            s,
            "frame",
            names.SOLE_SITES[s],
            "site",
            "foot_position_cost",
            "foot_orientation_cost",
            FOOT_LM_DAMPING,
        )
        for s in names.SIDES
    ),
    IKFrameTask(
        "pelvis", "pelvis", None, "frame", names.BASE_BODY, "body", None, "pelvis_orientation_cost", 0.0
    ),
    *(
        IKFrameTask(
            f"{s}_elbow",
            "elbow",
            s,
            "relative",
            names.ELBOW_SITES[s],
            "site",
            "elbow_cost",
            None,
            ARM_LM_DAMPING,
        )
        for s in names.SIDES
    ),
    *(
        IKFrameTask(
            f"{s}_wrist",
            "wrist",
            s,
            "relative",
            names.WRIST_SITES[s],
            "site",
            "wrist_position_cost",
            "wrist_orientation_cost",
            ARM_LM_DAMPING,
        )
        for s in names.SIDES
    ),
)
"""The frame tasks, in the order of mink's task list (after the CoM task, before the posture task)."""

_BY_NAME = {t.name: t for t in FRAME_TASKS}


def ik_task(name: str) -> IKFrameTask:
    """The task of :data:`FRAME_TASKS` called ``name`` (e.g. ``l_foot``)."""
    try:
        return _BY_NAME[name]
    except KeyError:
        raise TactError(f"unknown IK frame task {name!r}; valid: {', '.join(_BY_NAME)}") from None


def check_ik_model(model: mujoco.MjModel, q_init: np.ndarray, base_mode: str) -> None:
    """The checks both backends make of their model, initial configuration and base mode.

    Args:
        model: The robot-only IK model (robot as body 1, the pelvis).
        q_init: Initial configuration (nq,).
        base_mode: The requested base mode, one of :data:`BASE_MODES`.

    Raises:
        TactError: If ``base_mode`` is not allowed, body 1 is not the pelvis or ``q_init`` is not (nq,).
    """
    if base_mode not in BASE_MODES:
        raise TactError(f"base_mode must be one of {BASE_MODES}, got {base_mode!r}")
    if model.body(1).name != names.BASE_BODY:
        raise TactError(
            f"the IK model's body 1 must be the robot base {names.BASE_BODY!r}, got {model.body(1).name!r}"
        )
    if q_init.shape != (model.nq,):
        raise TactError(f"q_init has shape {q_init.shape}, expected ({model.nq},)")


@runtime_checkable
class IKBackend(Protocol):
    """What the whole-body controller uses of an IK backend (``WholeBodyIK``, ``FastWholeBodyIK``).

    Attributes:
        model: The robot-only IK model.
        params: The task weights.
        base_mode: One of :data:`BASE_MODES`.
    """

    model: mujoco.MjModel
    params: IKParams
    base_mode: str

    def __init__(
        self,
        model: mujoco.MjModel,
        q_init: np.ndarray,
        params: IKParams | None = None,
        gripper_joints: dict[str, str] | None = None,
        base_mode: str = "measured",
    ) -> None: ...

    @property
    def q(self) -> np.ndarray:
        """Current IK configuration (nq,)."""
        ...

    def reset(self, q: np.ndarray) -> None:
        """Reset the IK state (and the posture target) to a full configuration (nq,)."""
        ...

    def solve(self, base_qpos: np.ndarray | None, targets: IKTargets, dt: float) -> np.ndarray:
        """One IK tick: re-seed the base (``measured``; None when ``integrated``), solve, integrate.

        Returns:
            (nq - 7,) joint position commands.
        """
        ...

    def sole_poses(self) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """Sole site poses ``{side: (pos (3,), R (3, 3))}`` of the current configuration (copies)."""
        ...

    def residuals(self) -> dict[str, float]:
        """Position errors of the arm and foot tasks [m] and the CoM error, keyed by task name and ``com``."""
        ...
