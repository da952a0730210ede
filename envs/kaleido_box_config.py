"""LeRobot ``EnvConfig`` for the box envs, registered as ``kaleido_box``.

Selected with ``lerobot-eval --env.type=kaleido_box``. Its fields are the env's options
(``lerobot_tact.envs.options.EnvOptions``, with the same names and defaults; the image sizes as two fields
each, :data:`SIZE_FIELDS`), the gym task and LeRobot's own (``fps``, ``episode_length``, the features);
:attr:`KaleidoBoxEnvConfig.gym_kwargs` passes every env option on to ``gym.make``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from lerobot.configs import FeatureType, PolicyFeature
from lerobot.envs.configs import EnvConfig

from lerobot_tact.envs.registration import GYM_TASKS, NAMESPACE, TASK_GYM_IDS, register_envs
from lerobot_tact.envs.timing import DEFAULT_CONTROL_HZ, check_control_hz
from lerobot_tact.errors import TactError
from lerobot_tact.features import (
    ACTION,
    ACTION_DIM,
    ENV_CAMERA,
    ENV_PIXELS_KEY,
    ENV_STATE_KEY,
    ENV_TACTILE_KEY,
    IMAGE_SHAPE,
    OBS_IMAGE_HEAD,
    OBS_STATE,
    OBS_TACTILE,
    STATE_DIM,
    TACTILE_MODES,
    tactile_dim,
)

SIZE_FIELDS = {
    "image_size": ("image_height", "image_width"),
    "render_size": ("render_height", "render_width"),
}
"""Env options that are (height, width) pairs [px]: two int fields each here (``--env.image_height``)."""

NOT_FROM_CONFIG = {
    "task": "the config's ``task`` is the gym task (``gym_id``), which names the env's task",
    "render_mode": "left at the env's default, ``rgb_array``: LeRobot's evaluation videos need its frames",
}
"""The env's constructor arguments that are not config fields of the same name, and why."""


@EnvConfig.register_subclass("kaleido_box")
@dataclass
class KaleidoBoxEnvConfig(EnvConfig):
    """The Kaleido stand-in humanoid with an e-skin and box tasks (TACT paper)."""

    task: str | None = TASK_GYM_IDS["reorient"]  # gym task: KaleidoBox{Reorient,Lift,Carry}-v8
    fps: int = 10  # policy rate [Hz] (one env step = 0.1 s of control at control_hz)
    episode_length: int = 300  # max env steps per episode
    tactile_mode: str = "touch_proximity"  # touch_proximity (326 values) or touch (163)
    image_height: int = IMAGE_SHAPE[0]  # head camera height [px]
    image_width: int = IMAGE_SHAPE[1]  # head camera width [px]
    box_position: float | None = None  # lateral box position p [m]; None samples U(-0.2, 0.2) per episode
    size_scale: float = 1.0  # box size scale, 0.92..1.08
    box_width: float | None = None  # lift box width [m]; None samples 0.21/0.27/0.44
    box_mass: float | None = None  # box mass [kg], 0.05..3; None: drawn per episode (the env's BOX_MASS_DRAW)
    box_friction: float | None = None  # sponge friction coefficient, 0.3..1.5; None: drawn U(0.8, 1.2)
    sponge_stiffness: float | None = None  # sponge stiffness scale, 0.5..2; None: drawn log-U(0.7, 1.4)
    texture: str = "sponge"  # box texture: sponge, checker_yellow, checker_red
    admittance: bool = True  # tactile admittance in the controller
    calibration: str | None = None  # operator calibration JSON (None: HRC defaults)
    render_width: int = 320  # video frame width [px]
    render_height: int = 240  # video frame height [px]
    render_skin: bool = False  # video frames draw the skin's cells (static discs; a 4x dearer frame)
    ik_backend: str = "fast"  # whole-body IK: fast (mink's QP from MuJoCo Jacobians) or mink
    walking_mode: bool | None = None  # the controller's walking mode; None: on for carry only
    control_hz: int = DEFAULT_CONTROL_HZ  # whole-body controller rate [Hz]: 500 (the paper's), 250, 100, 50
    features: dict[str, PolicyFeature] = field(default_factory=dict)
    features_map: dict[str, str] = field(
        default_factory=lambda: {
            ACTION: ACTION,
            ENV_STATE_KEY: OBS_STATE,
            f"{ENV_PIXELS_KEY}/{ENV_CAMERA}": OBS_IMAGE_HEAD,
            ENV_TACTILE_KEY: OBS_TACTILE,
        }
    )

    def __post_init__(self):
        name = (self.task or "").split("/", 1)[-1]
        if name not in GYM_TASKS:
            raise TactError(f"unknown kaleido_box task {self.task!r}; valid: {', '.join(GYM_TASKS)}")
        if self.tactile_mode not in TACTILE_MODES:
            raise TactError(f"unknown tactile_mode {self.tactile_mode!r}; valid: {', '.join(TACTILE_MODES)}")
        check_control_hz(self.control_hz)
        self.task = name
        self.features[ACTION] = PolicyFeature(type=FeatureType.ACTION, shape=(ACTION_DIM,))
        self.features[ENV_STATE_KEY] = PolicyFeature(type=FeatureType.STATE, shape=(STATE_DIM,))
        self.features[f"{ENV_PIXELS_KEY}/{ENV_CAMERA}"] = PolicyFeature(
            type=FeatureType.VISUAL, shape=(self.image_height, self.image_width, 3)
        )
        self.features[ENV_TACTILE_KEY] = PolicyFeature(
            type=FeatureType.STATE, shape=(tactile_dim(self.tactile_mode),)
        )
        register_envs()

    @property
    def package_name(self) -> str:
        """Package LeRobot imports if ``gym_id`` is not yet registered: the gym namespace ``lerobot_tact``."""
        return NAMESPACE

    @property
    def gym_id(self) -> str:
        """Gym id LeRobot passes to ``gym.make``: ``lerobot_tact/<task>``."""
        return f"{NAMESPACE}/{self.task}"

    @property
    def gym_kwargs(self) -> dict:
        """Keyword arguments LeRobot passes to ``gym.make``: every env option and the episode length.

        One entry per field of ``EnvOptions``, from the config field of that name (or the two of
        :data:`SIZE_FIELDS`), and ``max_episode_steps``.
        """
        # Imported here: the options module imports MuJoCo and the controllers, which importing the plugin
        # (LeRobot does, for every command) should not.
        from lerobot_tact.envs.options import OPTION_FIELDS

        kwargs = {}
        for name in OPTION_FIELDS:
            pair = SIZE_FIELDS.get(name)
            kwargs[name] = tuple(getattr(self, f) for f in pair) if pair else getattr(self, name)
        return {**kwargs, "max_episode_steps": self.episode_length}
