"""The Gymnasium env: API conformance, determinism, rewards, bad input, LeRobot features, scripted success."""

import gymnasium as gym
import numpy as np
import pytest

import lerobot_tact  # noqa: F401  (registers the gym ids)
from lerobot_tact.envs.kaleido_box_config import KaleidoBoxEnvConfig
from lerobot_tact.envs.kaleido_box_env import KaleidoBoxEnv
from lerobot_tact.envs.scene import LIFT_NOSLIP_ITERATIONS
from lerobot_tact.errors import TactError


@pytest.fixture(scope="module")
def env():
    e = gym.make("lerobot_tact/KaleidoBoxReorient-v8", max_episode_steps=20)
    yield e
    e.close()


@pytest.mark.parametrize("task", ["reorient", "lift", "carry", "bag_hug"])
def test_check_env_passes(task):
    from gymnasium.utils.env_checker import check_env

    e = KaleidoBoxEnv(task=task)
    check_env(e, skip_render_check=True)
    e.close()


def test_walking_mode_is_on_for_carry_only_unless_asked():
    """Carry walks, so its controller runs in the walking mode; the other tasks keep the measured base."""
    modes = {}
    for task, kw in (("reorient", {}), ("lift", {}), ("carry", {}), ("lift", {"walking_mode": True})):
        e = KaleidoBoxEnv(task=task, **kw)
        e.reset(seed=0)
        p = e.controller.params
        modes[(task, bool(kw))] = (p.base_mode, p.leg_feedforward)
        e.close()
    assert modes[("reorient", False)] == modes[("lift", False)] == ("measured", False)
    assert modes[("carry", False)] == modes[("lift", True)] == ("integrated", True)
    with pytest.raises(TactError, match="walking_mode must be None, True or False, got 'yes'"):
        KaleidoBoxEnv(task="carry", walking_mode="yes")


def test_spaces_contain_observations_and_rewards_sum(env):
    obs, info = env.reset(seed=3, options={"box_position": 0.05})
    assert env.observation_space.contains(obs)
    assert info["episode_options"]["box_position"] == pytest.approx(0.05)
    a = env.unwrapped.rest_action
    for _ in range(3):
        obs, reward, term, trunc, info = env.step(a)
        assert env.observation_space.contains(obs)
        terms = {k: v for k, v in info.items() if k.startswith("reward_")}
        assert terms and reward == pytest.approx(sum(terms.values()))


def test_reset_is_deterministic():
    e1, e2 = KaleidoBoxEnv(), KaleidoBoxEnv()
    o1, _ = e1.reset(seed=11)
    o2, _ = e2.reset(seed=11)
    rng = np.random.default_rng(0)
    for _ in range(5):
        a = e1.rest_action + rng.normal(0, 0.01, 26).astype(np.float32)
        o1, *_ = e1.step(a)
        o2, *_ = e2.step(a)
    for k in ("agent_pos", "tactile"):
        np.testing.assert_array_equal(o1[k], o2[k])
    np.testing.assert_array_equal(o1["pixels"]["head"], o2["pixels"]["head"])
    assert e1.episode_options["box_position"] == e2.episode_options["box_position"]
    o3, _ = e1.reset(seed=12)
    assert e1.episode_options["box_position"] != e2.episode_options["box_position"]


def test_render_head_gives_the_observations_camera_frame(env):
    obs, _ = env.reset(seed=0, options={"box_position": 0.0})
    frame = env.unwrapped.render_head()
    assert frame.shape == (96, 128, 3) and frame.dtype == np.uint8
    np.testing.assert_array_equal(frame, obs["pixels"]["head"])
    with pytest.raises(TactError, match=r"call reset\(\) before render_head\(\)"):
        KaleidoBoxEnv().render_head()
    # The box in that frame: its pixels are those the segmentation gives it, a part of the frame.
    view = env.unwrapped.head_view()
    assert view["frame"] == 96 * 128 and 0.01 * 96 * 128 < view["object"] < 0.5 * 96 * 128
    with pytest.raises(TactError, match=r"call reset\(\) before head_view\(\)"):
        KaleidoBoxEnv().head_view()


def test_render_draws_the_skin_cells_only_when_asked(env):
    """``render()`` leaves the skin's discs out by default (a 4x cheaper frame) and draws them on request."""
    env.reset(seed=0)
    plain = env.render()
    skinned = KaleidoBoxEnv(render_skin=True)
    try:
        skinned.reset(seed=0)
        with_discs = skinned.render()
    finally:
        skinned.close()
    assert plain.shape == with_discs.shape == (*env.unwrapped.render_size, 3)

    def green(img):  # the discs' colour (0.35, 0.75, 0.55) under the scene's light
        r, g, b = (img[..., i].astype(int) for i in range(3))
        return int(np.sum((g > r + 40) & (g > b + 20)))

    assert green(with_discs) > green(plain) + 50


def test_bad_actions_raise_clear_errors(env):
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"shape \(25,\)"):
        env.step(np.zeros(25, np.float32))
    bad = env.unwrapped.rest_action.copy()
    bad[4] = np.nan
    with pytest.raises(ValueError, match="NaN or inf at indices \\[4\\]"):
        env.step(bad)
    big = env.unwrapped.rest_action.copy()
    big[0] = 50.0
    _, _, _, _, info = env.step(big)
    assert info["action_clipped"] == 1


def test_unknown_task_option_texture_list_valid_ones():
    with pytest.raises(TactError, match="reorient, lift, carry"):
        KaleidoBoxEnv(task="juggle")
    with pytest.raises(TactError, match="sponge, checker_yellow, checker_red"):
        KaleidoBoxEnv(texture="plaid")
    e = KaleidoBoxEnv()
    with pytest.raises(TactError, match="box_position"):
        e.reset(seed=0, options={"box_pos": 0.1})


def test_lerobot_features_match_env_spaces():
    cfg = KaleidoBoxEnvConfig()
    e = gym.make(cfg.gym_id, **cfg.gym_kwargs)
    space = e.observation_space
    assert cfg.features["agent_pos"].shape == space["agent_pos"].shape
    assert cfg.features["tactile"].shape == space["tactile"].shape
    assert cfg.features["pixels/head"].shape == space["pixels"]["head"].shape
    assert cfg.features["action"].shape == e.action_space.shape
    assert set(cfg.features) <= set(cfg.features_map)
    touch = KaleidoBoxEnvConfig(tactile_mode="touch")
    assert touch.features["tactile"].shape == (163,)
    with pytest.raises(TactError, match="KaleidoBoxReorient-v8"):
        KaleidoBoxEnvConfig(task="Nope-v0")


def test_holding_still_keeps_robot_up_and_box_untouched():
    e = gym.make("lerobot_tact/KaleidoBoxReorient-v8", max_episode_steps=30)
    e.reset(seed=5, options={"box_position": 0.1})
    u = e.unwrapped
    box0 = u.data.body("box").xpos.copy()
    pelvis0 = u.data.body("pelvis").xpos.copy()
    for _ in range(30):
        obs, _, term, trunc, info = e.step(u.rest_action)
        assert not term
    assert not info["is_success"] and not info["fall"]
    np.testing.assert_allclose(u.data.body("box").xpos, box0, atol=2e-3)
    assert np.linalg.norm(u.data.body("pelvis").xpos[:2] - pelvis0[:2]) < 0.03
    assert np.all(obs["tactile"][:163] == 0)


@pytest.mark.slow
def test_scripted_operator_succeeds_at_training_positions():
    from lerobot_tact.teleop.scripted import ReorientOperator, run_episode

    e = KaleidoBoxEnv()
    wins = 0
    for i, p in enumerate((-0.1, 0.0, 0.1)):
        _, info = run_episode(e, ReorientOperator(e, np.random.default_rng(i)), i, {"box_position": p}, 120)
        wins += info["is_success"]
    assert wins == 3


def test_degenerate_rot6d_inside_the_action_space_holds_the_previous_wrist_orientation(env):
    """All zeros is inside the action space but encodes no rotation: the env must not crash on it."""
    env.reset(seed=0, options={"box_position": 0.0})
    rest = env.unwrapped.rest_action
    env.step(rest)
    before = env.unwrapped.controller.arm_targets()
    a = rest.copy()
    a[6:12] = 0.0  # left rot6d: zero first column
    a[18:24] = np.tile(a[18:21], 2)  # right rot6d: parallel columns
    assert env.action_space.contains(a)
    _, _, _, _, info = env.step(a)
    assert info["rot6d_held"] == 2
    after = env.unwrapped.controller.arm_targets()
    np.testing.assert_allclose(after.left.wrist_rot, before.left.wrist_rot, atol=1e-9)
    np.testing.assert_allclose(after.right.wrist_rot, before.right.wrist_rot, atol=1e-9)
    _, _, _, _, info = env.step(np.zeros(26, np.float32))
    assert info["rot6d_held"] == 2 and not info["fall"]


@pytest.mark.parametrize(
    ("field", "value"), [("qpos", np.nan), ("qvel", 1e12), ("qacc_warmstart", np.nan)], ids=str
)
def test_a_physics_divergence_ends_the_episode_with_finite_observations(env, field, value):
    """A NaN in the state or a blown-up velocity is caught: ``sim_unstable``, terminated, finite obs."""
    from lerobot_tact.envs import names

    env.reset(seed=0, options={"box_position": 0.0})
    m, d = env.unwrapped.model, env.unwrapped.data
    box = m.joint(names.BOX_JOINT).id
    getattr(d, field)[m.jnt_qposadr[box] if field == "qpos" else m.jnt_dofadr[box]] = value
    obs, reward, terminated, _, info = env.step(env.unwrapped.rest_action)
    assert info["sim_unstable"] and terminated and not info["is_success"]
    assert reward == info["reward_failure"] == -1.0
    assert all(np.all(np.isfinite(v)) for v in (obs["agent_pos"], obs["tactile"], obs["pixels"]["head"]))
    env.reset(seed=0)
    _, _, _, _, info = env.step(env.unwrapped.rest_action)
    assert not info["sim_unstable"]  # the next episode starts clean


def test_editing_one_envs_model_leaves_the_other_envs_alone():
    """Each env owns its model: a user's edit (here the table's friction) stays in that env, also across
    resets to the same scene (another seed, another box position), and does not reach another env of that
    scene, old or new. (The box's own mass, friction and stiffness are the episode's, set at every reset.)"""
    from lerobot_tact.envs import names

    a, b = KaleidoBoxEnv(), KaleidoBoxEnv()
    a.reset(seed=0, options={"box_position": 0.0})
    b.reset(seed=0, options={"box_position": 0.0})
    table = a.model.geom(names.TABLE_GEOM).id
    default = b.model.geom_friction[table].copy()
    a.model.geom_friction[table] = (0.1, 0.0, 0.0)
    for seed in range(1, 4):  # the lift width is sampled anew: the reorientation scene stays the same
        a.reset(seed=seed, options={"box_position": 0.1})
    c = KaleidoBoxEnv()
    c.reset(seed=0, options={"box_position": 0.0})
    assert a.model.geom_friction[table, 0] == 0.1
    np.testing.assert_array_equal(b.model.geom_friction[table], default)
    np.testing.assert_array_equal(c.model.geom_friction[table], default)
    for e in (a, b, c):
        e.close()


def test_box_physics_is_drawn_per_episode_within_the_documented_ranges_and_set_by_options():
    """Mass, sponge friction and stiffness: drawn from ``np_random`` when unset (seeded, in the documented
    ranges, kept in the episode options), set exactly when given; the box's contacts use them (priority)."""
    import math

    from lerobot_tact.envs import names
    from lerobot_tact.envs.scene import (
        BOX_FRICTION_DRAW,
        BOX_MASS_DRAW,
        SPONGE_SOLREF,
        SPONGE_STIFFNESS_DRAW,
    )

    e = KaleidoBoxEnv(task="lift", box_width=0.27)
    drawn = []
    for seed in range(6):
        _, info = e.reset(seed=seed)
        o = info["episode_options"]
        drawn.append((o["box_mass"], o["box_friction"], o["sponge_stiffness"]))
        assert BOX_MASS_DRAW["lift"][0] <= o["box_mass"] <= BOX_MASS_DRAW["lift"][1]
        assert BOX_FRICTION_DRAW["lift"][0] <= o["box_friction"] <= BOX_FRICTION_DRAW["lift"][1]
        assert SPONGE_STIFFNESS_DRAW[0] <= o["sponge_stiffness"] <= SPONGE_STIFFNESS_DRAW[1]
    assert len(set(drawn)) == 6  # they vary
    _, again = e.reset(seed=3)
    o = again["episode_options"]
    assert (o["box_mass"], o["box_friction"], o["sponge_stiffness"]) == drawn[3]  # seeded
    e.reset(seed=0, options={"box_mass": 0.45, "box_friction": 0.6, "sponge_stiffness": 2.0})
    m = e.model
    box_body, box_geom = m.body(names.BOX_BODY).id, m.geom(names.BOX_GEOM).id
    assert m.body_mass[box_body] == pytest.approx(0.45)
    assert m.geom_friction[box_geom, 0] == pytest.approx(0.6)
    assert m.geom_solref[box_geom, 0] == pytest.approx(SPONGE_SOLREF[0] / math.sqrt(2.0))
    assert m.geom_priority[box_geom] > 0  # the box's parameters, not a mix with the other geom's
    for bad in (
        {"box_friction": float("nan")},
        {"box_friction": 5.0},
        {"sponge_stiffness": 0.1},
        {"box_mass": "1"},
        {"admittance": "yes"},
        {"box_position": True},
        {"calibration": 3},
    ):
        with pytest.raises(TactError, match=next(iter(bad))):
            e.reset(seed=0, options=bad)
    e.close()


def test_controller_diagnostics_reach_plots_and_info(env):
    """What the controller computed on the step's last tick: in ``controller.diagnostics`` and, the scalars,
    in ``info`` as ``ctrl_*``; standing still, the measured sole wrenches carry the robot's weight."""
    env.reset(seed=0, options={"box_position": 0.0})
    _, _, _, _, info = env.step(env.unwrapped.rest_action)
    m, ctrl = env.unwrapped.model, env.unwrapped.controller
    diag = ctrl.diagnostics
    plotted = {"zmp_plan", "zmp_meas", "dcm_plan", "dcm_meas", "com_plan", "com_meas", "com_target"}
    assert plotted | {"t", "phase", "wrench_cmd", "wrench_meas"} <= diag.keys()
    assert info["ctrl_t"] == diag["t"] > 0.0
    assert all(np.all(np.isfinite(diag[k])) for k in plotted)
    weight = m.body_subtreemass[m.body("pelvis").id] * 9.81
    carried = sum(w[2] for w in diag["wrench_meas"].values())
    assert carried == pytest.approx(weight, rel=0.1)


def test_box_mass_option_sets_a_solid_box_of_that_mass_and_rejects_bad_values():
    """``box_mass`` (constructor or reset option) gives the box that mass and a solid box's inertia."""
    from lerobot_tact.envs import names
    from lerobot_tact.envs.scene import BOX_MASS_RANGE, LIFT_BOX_MASS

    def box_mass_and_inertia(e):
        b = e.model.body(names.BOX_BODY).id
        return float(e.model.body_mass[b]), np.sort(e.model.body_inertia[b])

    e = KaleidoBoxEnv(task="lift", box_width=0.27, box_mass=LIFT_BOX_MASS)
    e.reset(seed=0)
    m0, I0 = box_mass_and_inertia(e)
    assert m0 == pytest.approx(LIFT_BOX_MASS)
    e.reset(seed=0, options={"box_mass": 1.0})
    m1, I1 = box_mass_and_inertia(e)
    assert m1 == pytest.approx(1.0)
    np.testing.assert_allclose(I1, I0 * (1.0 / LIFT_BOX_MASS), rtol=1e-9)  # same shape, scaled
    sx, sy, sz = e.model.geom_size[e.model.geom(names.BOX_GEOM).id] * 2
    expected = np.sort([(sy**2 + sz**2) / 12, (sx**2 + sz**2) / 12, (sx**2 + sy**2) / 12])
    np.testing.assert_allclose(I1, expected, rtol=1e-6)
    e.reset(seed=0)  # the constructor's default again
    assert box_mass_and_inertia(e)[0] == pytest.approx(LIFT_BOX_MASS)
    for bad in (0.0, BOX_MASS_RANGE[1] + 0.5, float("nan")):
        with pytest.raises(TactError, match=r"box_mass .* outside \[0\.05, 3\.0\]"):
            e.reset(seed=0, options={"box_mass": bad})
    with pytest.raises(TactError, match="box_mass"):
        KaleidoBoxEnv(task="lift", box_mass=-1.0)
    e.close()


@pytest.mark.parametrize(
    ("task", "noslip"), [("reorient", 0), ("lift", LIFT_NOSLIP_ITERATIONS), ("carry", LIFT_NOSLIP_ITERATIONS)]
)
def test_noslip_runs_in_the_lift_scenes_only(task, noslip):
    """The lift box is held by friction alone, so its scenes remove MuJoCo's friction creep (v3)."""
    assert LIFT_NOSLIP_ITERATIONS > 0
    e = KaleidoBoxEnv(task=task)
    e.reset(seed=0)
    assert e.model.opt.noslip_iterations == noslip
    e.close()


def test_control_hz_ticks_the_controller_that_often_over_the_same_physics():
    """At 100 Hz the controller ticks 10 times per 0.1 s step, each tick's targets held over 5 physics steps:
    the sim time and the controller's clock advance as at 500 Hz; the motion is close but not the same."""
    runs = {}
    for hz in (500, 100):
        e = KaleidoBoxEnv(control_hz=hz)
        e.reset(seed=0, options={"box_position": 0.0})
        assert e.controller.params.dt == pytest.approx(1.0 / hz)
        tick_times, tick = [], e.controller.tick

        def counted(d, tick=tick, tick_times=tick_times):
            tick_times.append(d.time)
            return tick(d)

        e.controller.tick = counted
        t0 = e.data.time
        for _ in range(3):
            _, _, _, _, info = e.step(e.rest_action)
        runs[hz] = (np.array(tick_times), e.data.time - t0, info["ctrl_t"], e.data.qpos.copy())
        e.close()
    (ticks_500, dt_500, ct_500, q_500), (ticks_100, dt_100, ct_100, q_100) = runs[500], runs[100]
    assert len(ticks_500) == 150 and len(ticks_100) == 30
    np.testing.assert_allclose(np.diff(ticks_100), 0.01, atol=1e-9)
    assert dt_100 == pytest.approx(dt_500) == pytest.approx(0.3)
    assert ct_100 == pytest.approx(ct_500)
    assert not np.array_equal(q_100, q_500)
    assert np.linalg.norm(q_100[:3] - q_500[:3]) < 5e-3  # the pelvis: both stand still


@pytest.mark.parametrize("bad", [300, 100.5, True, "100", None])
def test_a_bad_control_hz_is_rejected_naming_the_allowed_rates(bad):
    with pytest.raises(TactError, match=r"control_hz .* is not allowed; valid: 500, 250, 100, 50 \[Hz\]"):
        KaleidoBoxEnv(control_hz=bad)
    with pytest.raises(TactError, match=r"control_hz .* is not allowed; valid: 500, 250, 100, 50 \[Hz\]"):
        KaleidoBoxEnvConfig(control_hz=bad)


def test_the_env_config_passes_control_hz_to_the_env():
    cfg = KaleidoBoxEnvConfig(control_hz=250)
    e = gym.make(cfg.gym_id, **cfg.gym_kwargs)
    assert e.unwrapped.control_hz == 250
    e.close()
    assert KaleidoBoxEnvConfig().gym_kwargs["control_hz"] == 500  # the paper's rate by default


@pytest.mark.parametrize("task", ["reorient", "carry"])
def test_the_scripted_operators_succeed_at_the_lowest_control_rate(task):
    """Reorienting and carrying a box 1 m with the controller at 50 Hz (the physics still at 500 Hz)."""
    from lerobot_tact.envs.timing import CONTROL_RATES
    from lerobot_tact.teleop.scripted import LiftOperator, ReorientOperator, run_episode

    e = KaleidoBoxEnv(task=task, control_hz=min(CONTROL_RATES))
    op = (ReorientOperator if task == "reorient" else LiftOperator)(e, np.random.default_rng(0))
    options = {"box_position": 0.0} | ({"box_width": 0.27} if task == "carry" else {})
    _, info = run_episode(e, op, 0, options, 300)
    assert info["is_success"], info.get("failure_reason")
    if task == "carry":
        assert e.data.body("pelvis").xpos[0] < -0.9  # walked the 1 m back
    e.close()
