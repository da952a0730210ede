"""The box envs' options, each declared once: :class:`EnvOptions`.

``KaleidoBoxEnv``'s keyword arguments are the fields of :class:`EnvOptions`; those marked ``reset`` are
reset options too (``env.reset(options=...)``, :data:`RESET_OPTIONS`), and the constructor's value is their
default. From the fields come the env's constructor signature and defaults, the checks of every value
(:func:`check_option`, :func:`check_reset_options`), the table of the env's docstring (:func:`options_table`)
and the keyword arguments that the LeRobot ``EnvConfig`` (``kaleido_box``) passes to ``gym.make``. A new
option is a new field here (and a field of ``KaleidoBoxEnvConfig``, which a test asks for).
"""

from __future__ import annotations

import dataclasses
import math
import numbers
import os
from collections.abc import Mapping
from typing import Any

import numpy as np

from lerobot_tact.controllers.retargeting import Calibration
from lerobot_tact.controllers.whole_body_controller import IK_BACKENDS
from lerobot_tact.envs.scene import (
    BOX_FRICTION_DRAW,
    BOX_FRICTION_RANGE,
    BOX_MASS_DRAW,
    BOX_MASS_RANGE,
    LIFT_BOX_WIDTHS,
    SIZE_SCALE_RANGE,
    SPONGE_STIFFNESS_DRAW,
    SPONGE_STIFFNESS_RANGE,
    TEXTURES,
)
from lerobot_tact.envs.timing import CONTROL_RATES, DEFAULT_CONTROL_HZ, check_control_hz
from lerobot_tact.errors import TactError
from lerobot_tact.features import IMAGE_SHAPE, TACTILE_MODES

BOX_POSITION_RANGE = (-0.2, 0.2)
"""Range of the lateral box position p sampled when unset [m] (the paper's evaluation range)."""

BOX_POSITION_LIMITS = (-0.3, 0.3)
"""Allowed lateral box positions p [m]."""

BOX_WIDTH_LIMITS = (0.15, 0.50)
"""Allowed lift box widths [m]."""

FRAMEWORK_OPTION_PREFIX = "lerobot_"
"""Reset options with this prefix are signals between LeRobot's own wrappers (``lerobot-eval`` passes
``lerobot_new_rollout``); the env ignores them."""


# ---------------------------------------------------------------------------------------------------- checks
@dataclasses.dataclass(frozen=True)
class Interval:
    """A real number in ``[low, high]`` (within 1e-9); bools and non-finite numbers are not allowed."""

    low: float
    high: float

    def check(self, name: str, value: Any, unit: str) -> Any:
        """``value``, or a ``TactError`` naming it and the interval."""
        u = f" [{unit}]" if unit else ""
        if isinstance(value, bool) or not isinstance(value, numbers.Real):
            valid = f"a number in [{self.low}, {self.high}]{u}"
            raise TactError(f"{name} = {value!r} ({type(value).__name__}); valid: {valid}")
        if not (math.isfinite(value) and self.low - 1e-9 <= value <= self.high + 1e-9):
            raise TactError(f"{name} {value}{u} outside [{self.low}, {self.high}]")
        return value

    def describe(self) -> str:
        """``low..high``."""
        return f"{self.low:g}..{self.high:g}"


@dataclasses.dataclass(frozen=True)
class OneOf:
    """One of a few names."""

    values: tuple[str, ...]

    def check(self, name: str, value: Any, unit: str) -> Any:
        """``value``, or a ``TactError`` naming it and the allowed names."""
        if value not in self.values:
            raise TactError(f"unknown {name} {value!r}; valid: {', '.join(self.values)}")
        return value

    def describe(self) -> str:
        """The names, as ``a``, ``b`` or ``c``."""
        names = [f"``{v}``" for v in self.values]
        return names[0] if len(names) == 1 else f"{', '.join(names[:-1])} or {names[-1]}"


class Flag:
    """True or False (numpy's bools too)."""

    def check(self, name: str, value: Any, unit: str) -> Any:
        """``value``, or a ``TactError`` naming it."""
        if not isinstance(value, bool | np.bool_):
            raise TactError(f"{name} = {value!r} ({type(value).__name__}); valid: True or False")
        return value

    def describe(self) -> str:
        """``True or False``."""
        return "True or False"


class OptionalFlag:
    """None, True or False."""

    def check(self, name: str, value: Any, unit: str) -> Any:
        """``value``, or a ``TactError`` naming it."""
        if value not in (None, True, False):
            raise TactError(f"{name} must be None, True or False, got {value!r}")
        return value

    def describe(self) -> str:
        """``None, True or False``."""
        return "None, True or False"


class CalibrationSource:
    """An operator ``Calibration``, the path of its JSON file, or None."""

    def check(self, name: str, value: Any, unit: str) -> Any:
        """``value``, or a ``TactError`` naming it."""
        if value is not None and not isinstance(value, Calibration | str | os.PathLike):
            raise TactError(
                f"{name} = {value!r} ({type(value).__name__}); valid: a Calibration, a JSON path or None"
            )
        return value

    def describe(self) -> str:
        """What is allowed."""
        return "a ``Calibration``, a JSON path or None"


class ControlRate:
    """One of the controller rates of ``timing.CONTROL_RATES`` [Hz] (as an int)."""

    def check(self, name: str, value: Any, unit: str) -> Any:
        """``value`` as an int, or ``timing.check_control_hz``'s ``TactError``."""
        return check_control_hz(value)

    def describe(self) -> str:
        """The rates."""
        rates = [str(r) for r in CONTROL_RATES]
        return f"{', '.join(rates[:-1])} or {rates[-1]}"


class PixelSize:
    """A (height, width) pair [px], taken as two ints."""

    def check(self, name: str, value: Any, unit: str) -> Any:
        """``value`` as a tuple of two ints."""
        return tuple(int(v) for v in value)

    def describe(self) -> str:
        """``(H, W)``."""
        return "(H, W)"


def option(
    default: Any,
    doc: str,
    allowed,
    *,
    unit: str = "",
    reset: bool = False,
    default_doc: str | None = None,
    note: str = "",
):
    """A field of :class:`EnvOptions`.

    Args:
        default: the default value.
        doc: what the option is, for the docstring table (without unit and allowed values).
        allowed: the check (:class:`Interval`, :class:`OneOf`, ...), with ``check(name, value, unit)`` and
            ``describe()``.
        unit: the unit of a number (``m``, ``kg``, ``Hz``; empty: none).
        reset: a reset option too; None at a reset leaves the constructor's value.
        default_doc: how the docstring table writes the default (else its ``repr``).
        note: more text for the docstring table, after the allowed values.
    """
    metadata = {
        "doc": doc,
        "allowed": allowed,
        "unit": unit,
        "reset": reset,
        "default_doc": default_doc,
        "note": note,
    }
    return dataclasses.field(default=default, metadata=metadata)


def _draw(r: tuple[float, float]) -> str:
    return f"U({r[0]:g}, {r[1]:g})"


@dataclasses.dataclass(frozen=True)
class EnvOptions:
    """The keyword arguments of ``KaleidoBoxEnv`` (after ``task`` and ``render_mode``), checked when made.

    Each field's ``metadata`` holds ``doc``, ``unit``, ``allowed`` (its check), ``reset`` (a reset option
    too), ``default_doc`` and ``note`` (see :func:`option`). The docstring of ``KaleidoBoxEnv`` lists them
    (:func:`options_table`).

    Raises:
        TactError: for a value that is not allowed (naming it and what is allowed); a reset option may also
            be None (unset: drawn per episode, or the constructor's value at a reset).
    """

    tactile_mode: str = option(
        "touch_proximity",
        "tactile observation",
        OneOf(TACTILE_MODES),
        default_doc='``"touch_proximity"``',
        note="326 values: touch then proximity; ``touch``: the 163 touch values",
    )
    image_size: tuple[int, int] = option(
        tuple(IMAGE_SHAPE[:2]), "head camera image size", PixelSize(), unit="px"
    )
    box_position: float | None = option(
        None,
        "lateral box position p",
        Interval(*BOX_POSITION_LIMITS),
        unit="m",
        reset=True,
        default_doc=f"None: sampled {_draw(BOX_POSITION_RANGE)}",
    )
    size_scale: float = option(1.0, "box size scale", Interval(*SIZE_SCALE_RANGE), reset=True)
    box_width: float | None = option(
        None,
        "lift box width",
        Interval(*BOX_WIDTH_LIMITS),
        unit="m",
        reset=True,
        default_doc="None: sampled from the paper's "
        + " / ".join(f"{w:g}" for w in sorted(LIFT_BOX_WIDTHS.values()))
        + " m",
    )
    box_mass: float | None = option(
        None,
        "box mass",
        Interval(*BOX_MASS_RANGE),
        unit="kg",
        reset=True,
        default_doc=f"None: drawn, {_draw(BOX_MASS_DRAW['reorient'])} (reorient), "
        f"{_draw(BOX_MASS_DRAW['lift'])} (lift), {_draw(BOX_MASS_DRAW['bag'])} (bag)",
        note="``scene.BOX_MASS_DRAW``",
    )
    box_friction: float | None = option(
        None,
        "sponge (bag: film) friction coefficient",
        Interval(*BOX_FRICTION_RANGE),
        reset=True,
        default_doc=f"None: drawn, {_draw(BOX_FRICTION_DRAW['lift'])} (boxes), "
        f"{_draw(BOX_FRICTION_DRAW['bag'])} (bag)",
        note="``scene.BOX_FRICTION_DRAW``",
    )
    sponge_stiffness: float | None = option(
        None,
        "scale of the sponge's contact stiffness (bag: of its lobes' springs)",
        Interval(*SPONGE_STIFFNESS_RANGE),
        reset=True,
        default_doc=f"None: drawn, log-{_draw(SPONGE_STIFFNESS_DRAW)}",
        note="``scene.SPONGE_STIFFNESS_DRAW``",
    )
    texture: str = option("sponge", "box texture", OneOf(TEXTURES), reset=True, default_doc='``"sponge"``')
    admittance: bool = option(True, "tactile admittance on/off", Flag(), reset=True)
    calibration: Calibration | str | os.PathLike | None = option(
        None, "operator calibration", CalibrationSource(), reset=True, default_doc="None: HRC defaults"
    )
    render_size: tuple[int, int] = option((240, 320), "``render()`` frame size", PixelSize(), unit="px")
    render_skin: bool = option(
        False,
        "``render()`` draws the skin's cells",
        Flag(),
        note="static discs that mark where the skin is (touch is not drawn); off, a frame costs about a "
        "quarter (7 vs 28 ms at 320 x 240, 2-core CPU, Mesa llvmpipe): with them a ``lerobot-eval`` video "
        "frame cost about as much as the env step",
    )
    ik_backend: str = option(
        "fast",
        "whole-body IK",
        OneOf(tuple(IK_BACKENDS)),
        default_doc='``"fast"``',
        note="``fast``: mink's QP from MuJoCo Jacobians, ~3x faster",
    )
    walking_mode: bool | None = option(
        None,
        "the controller's walking mode (``WALKING_MODE``)",
        OptionalFlag(),
        default_doc="None: on for ``carry``",
        note="on: IK with its own floating base, leg torque feedforward; off: IK re-seeded with the measured "
        "pelvis",
    )
    control_hz: int = option(
        DEFAULT_CONTROL_HZ,
        "whole-body controller rate",
        ControlRate(),
        unit="Hz",
        note="the paper's is 500; the physics stays at 500 Hz, each tick's joint targets are held until the "
        "next",
    )

    def __post_init__(self):
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            checked = check_option(f.name, value)
            if checked is not value:
                object.__setattr__(self, f.name, checked)

    def reset_defaults(self) -> dict:
        """The reset options' values: ``{name: value}`` in :data:`RESET_OPTIONS` order."""
        return {name: getattr(self, name) for name in RESET_OPTIONS}


OPTION_FIELDS: dict[str, dataclasses.Field] = {f.name: f for f in dataclasses.fields(EnvOptions)}
"""The fields of :class:`EnvOptions` by name, in their order."""

RESET_OPTIONS: tuple[str, ...] = tuple(n for n, f in OPTION_FIELDS.items() if f.metadata["reset"])
"""The reset options' names."""


def check_option(name: str, value: Any) -> Any:
    """``value`` of option ``name`` as the env takes it, or a ``TactError`` naming it and what is allowed.

    A reset option may be None (unset). Ints and floats are returned as they are, ``control_hz`` as an int,
    the image sizes as tuples of ints.
    """
    f = OPTION_FIELDS[name]
    if value is None and f.metadata["reset"]:
        return value
    return f.metadata["allowed"].check(name, value, f.metadata["unit"])


def check_reset_options(options: Mapping) -> None:
    """Raise a ``TactError`` for a name that is not a reset option or a value that is not allowed.

    Names with :data:`FRAMEWORK_OPTION_PREFIX` are LeRobot's (ignored); a None value is allowed (unset).
    """
    unknown = {k for k in options if not k.startswith(FRAMEWORK_OPTION_PREFIX)} - set(RESET_OPTIONS)
    if unknown:
        raise TactError(f"unknown reset options {sorted(unknown)}; valid: {', '.join(RESET_OPTIONS)}")
    for name in RESET_OPTIONS:
        if name in options:
            check_option(name, options[name])


RESET_DEFAULTS: dict = EnvOptions().reset_defaults()
"""The reset options' defaults."""


def _default_text(f: dataclasses.Field) -> str:
    if f.metadata["default_doc"] is not None:
        return f.metadata["default_doc"]
    return repr(f.default)


def options_table() -> list[str]:
    """The rows of the markdown table of the options (``| argument | default | meaning |``), one per field."""
    rows = []
    for name, f in OPTION_FIELDS.items():
        md = f.metadata
        meaning = md["doc"] + (f" [{md['unit']}]" if md["unit"] else "")
        meaning += f": {md['allowed'].describe()}"
        notes = [n for n in (md["note"], "reset option too" if md["reset"] else "") if n]
        if notes:
            meaning += f" ({'; '.join(notes)})"
        rows.append(f"| ``{name}`` | {_default_text(f)} | {meaning} |")
    return rows
