"""The env options, declared once (``envs/options.py``): the env, its docstring and the EnvConfig follow."""

import dataclasses
import inspect
import re

import draccus
import gymnasium as gym
import pytest
from lerobot.envs.configs import EnvConfig

import lerobot_tact  # noqa: F401  (registers the gym ids and the env config)
from lerobot_tact.controllers.whole_body_controller import IK_BACKENDS
from lerobot_tact.envs.kaleido_box_config import NOT_FROM_CONFIG, SIZE_FIELDS, KaleidoBoxEnvConfig
from lerobot_tact.envs.kaleido_box_env import KaleidoBoxEnv
from lerobot_tact.envs.options import (
    OPTION_FIELDS,
    RESET_DEFAULTS,
    RESET_OPTIONS,
    EnvOptions,
    check_option,
    check_reset_options,
)
from lerobot_tact.errors import TactError

ENV_ARGUMENTS = ("task", "render_mode", *OPTION_FIELDS)


def test_the_reset_options_and_their_defaults_are_unchanged():
    assert RESET_OPTIONS == (
        "box_position",
        "size_scale",
        "box_width",
        "box_mass",
        "box_friction",
        "sponge_stiffness",
        "texture",
        "admittance",
        "calibration",
    )
    assert RESET_DEFAULTS == {
        "box_position": None,
        "size_scale": 1.0,
        "box_width": None,
        "box_mass": None,
        "box_friction": None,
        "sponge_stiffness": None,
        "texture": "sponge",
        "admittance": True,
        "calibration": None,
    }
    defaults = {f.name: f.default for f in dataclasses.fields(EnvOptions)}
    assert {k: defaults[k] for k in ("tactile_mode", "image_size", "render_size", "ik_backend")} == {
        "tactile_mode": "touch_proximity",
        "image_size": (96, 128),
        "render_size": (240, 320),
        "ik_backend": "fast",
    }
    assert (defaults["walking_mode"], defaults["control_hz"]) == (None, 500)
    assert OPTION_FIELDS["ik_backend"].metadata["allowed"].values == tuple(IK_BACKENDS)


def test_the_env_signature_is_task_render_mode_and_the_options_with_their_defaults():
    params = inspect.signature(KaleidoBoxEnv).parameters
    assert tuple(params) == ENV_ARGUMENTS
    assert params["task"].default == "reorient" and params["render_mode"].default == "rgb_array"
    for name, f in OPTION_FIELDS.items():
        assert params[name].default == f.default, name
    e = KaleidoBoxEnv(task="lift", box_friction=0.6, walking_mode=True, control_hz=250.0, image_size=[48, 64])
    assert e.options.box_friction == 0.6 and e.walking_mode is True
    assert e.control_hz == 250 and type(e.control_hz) is int and e.image_size == (48, 64)
    assert e._defaults == {**RESET_DEFAULTS, "box_friction": 0.6}
    with pytest.raises(
        TypeError, match=r"unknown arguments \['box_pos'\]; valid: task, render_mode, tactile_mode"
    ):
        KaleidoBoxEnv(box_pos=0.1)


def test_the_docstring_table_lists_exactly_the_env_arguments():
    doc = KaleidoBoxEnv.__doc__
    section = doc[doc.index("## Arguments") : doc.index("## Version history")]
    rows = re.findall(r"^\s*\| ``(\w+)`` \|", section, flags=re.M)
    assert tuple(rows) == ENV_ARGUMENTS
    assert "<options table>" not in doc
    assert (
        "| ``box_mass`` | None: drawn, U(0.8, 1.2) (reorient), U(0.3, 0.5) (lift), U(0.7, 1.3) (bag) "
        "| box mass [kg]: 0.05..3" in doc
    )


def test_every_env_argument_is_reachable_from_the_env_config_with_the_same_default():
    fields = {f.name: f for f in dataclasses.fields(KaleidoBoxEnvConfig)}
    params = inspect.signature(KaleidoBoxEnv).parameters
    for name in ENV_ARGUMENTS:
        if name in NOT_FROM_CONFIG:
            continue
        if name in SIZE_FIELDS:
            assert tuple(fields[f].default for f in SIZE_FIELDS[name]) == params[name].default, name
        else:
            assert fields[name].default == params[name].default, name
    assert set(NOT_FROM_CONFIG) == {"task", "render_mode"}
    cfg = KaleidoBoxEnvConfig()
    assert set(cfg.gym_kwargs) == {*OPTION_FIELDS, "max_episode_steps"}
    e = gym.make(cfg.gym_id, **cfg.gym_kwargs)
    assert e.unwrapped.options == EnvOptions()
    e.close()
    cfg = KaleidoBoxEnvConfig(
        task="KaleidoBoxLift-v8", walking_mode=True, box_friction=0.6, sponge_stiffness=1.5, image_width=64
    )
    e = gym.make(cfg.gym_id, **cfg.gym_kwargs)
    o = e.unwrapped.options
    assert (o.walking_mode, o.box_friction, o.sponge_stiffness, o.image_size) == (True, 0.6, 1.5, (96, 64))
    assert e.unwrapped.walking_mode is True
    e.close()


def test_draccus_parses_the_env_options_from_the_command_line():
    @dataclasses.dataclass
    class Cli:
        env: EnvConfig | None = None

    args = ["--env.type=kaleido_box", "--env.task=KaleidoBoxLift-v8", "--env.walking_mode=true"]
    args += ["--env.box_friction=0.6", "--env.sponge_stiffness=1.5", "--env.box_position=0.05"]
    cfg = draccus.parse(config_class=Cli, args=args).env
    assert isinstance(cfg, KaleidoBoxEnvConfig) and cfg.task == "KaleidoBoxLift-v8"
    kw = cfg.gym_kwargs
    assert (kw["walking_mode"], kw["box_friction"], kw["sponge_stiffness"], kw["box_position"]) == (
        True,
        0.6,
        1.5,
        0.05,
    )
    assert (
        draccus.parse(config_class=Cli, args=["--env.type=kaleido_box"]).env.gym_kwargs["walking_mode"]
        is None
    )


def test_the_option_checks_name_the_bad_value_and_what_is_allowed():
    check_reset_options({"box_position": None, "lerobot_new_rollout": True, "texture": "checker_red"})
    for options, message in (
        ({"box_pos": 0.1}, r"unknown reset options \['box_pos'\]; valid: box_position, size_scale"),
        ({"texture": "plaid"}, "unknown texture 'plaid'; valid: sponge, checker_yellow, checker_red"),
        ({"box_width": 0.6}, r"box_width 0.6 \[m\] outside \[0.15, 0.5\]"),
        ({"size_scale": "1"}, r"size_scale = '1' \(str\); valid: a number in \[0.92, 1.08\]$"),
        ({"box_mass": True}, r"box_mass = True \(bool\); valid: a number in \[0.05, 3.0\] \[kg\]"),
        ({"admittance": 1}, r"admittance = 1 \(int\); valid: True or False"),
        ({"calibration": 3}, r"calibration = 3 \(int\); valid: a Calibration, a JSON path or None"),
    ):
        with pytest.raises(TactError, match=message):
            check_reset_options(options)
    assert check_option("control_hz", 100.0) == 100
    for name, value, message in (
        ("tactile_mode", "smell", "unknown tactile_mode 'smell'; valid: touch_proximity, touch"),
        ("ik_backend", "slow", "unknown ik_backend 'slow'; valid: fast, mink"),
        ("walking_mode", "yes", "walking_mode must be None, True or False, got 'yes'"),
        ("control_hz", None, r"control_hz None is not allowed; valid: 500, 250, 100, 50 \[Hz\]"),
    ):
        with pytest.raises(TactError, match=message):
            EnvOptions(**{name: value})
