"""The compiled scene: named elements, actuation, physical size, solver settings, standing, head camera."""

import mujoco
import numpy as np
import pytest

from lerobot_tact.envs import names
from lerobot_tact.envs.scene import SceneOptions, compile_scene
from lerobot_tact.features import IMAGE_SHAPE

# Constant-name suffix (or prefix) -> MuJoCo element type the names must exist as.
ELEMENT_OF_SUFFIX = {
    "_BODY": mujoco.mjtObj.mjOBJ_BODY,
    "_BODIES": mujoco.mjtObj.mjOBJ_BODY,
    "_JOINT": mujoco.mjtObj.mjOBJ_JOINT,
    "_JOINTS": mujoco.mjtObj.mjOBJ_JOINT,
    "_SITE": mujoco.mjtObj.mjOBJ_SITE,
    "_SITES": mujoco.mjtObj.mjOBJ_SITE,
    "_SENSOR": mujoco.mjtObj.mjOBJ_SENSOR,
    "_SENSORS": mujoco.mjtObj.mjOBJ_SENSOR,
    "_CAMERA": mujoco.mjtObj.mjOBJ_CAMERA,
    "_GEOM": mujoco.mjtObj.mjOBJ_GEOM,
    "_GEOMS": mujoco.mjtObj.mjOBJ_GEOM,
}
ELEMENT_OF_PREFIX = {"KEYFRAME_": mujoco.mjtObj.mjOBJ_KEY}
NOT_ELEMENT_NAMES = {
    "SIDES",
    "SIDE_NAMES",
    "SIDE_KEYS",
    "SIDE_PREFIXES",
    "ARM_JOINT_NAMES",
    "LEG_JOINT_NAMES",
    "BAG_LOBE",
}
"""String constants of `names` that are not model element names (side prefixes and names, joint and lobe
stems)."""

BAG_SCENE_ONLY = "BAG_"
"""Constants whose elements only the bag scene has (``SceneOptions(box="bag")``)."""

STAND_SECONDS = 10.0


@pytest.fixture(scope="module")
def model():
    return compile_scene()


@pytest.fixture(scope="module")
def stand_run(model):
    """10 s from the `stand` keyframe with the keyframe's PD targets only."""
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key(names.KEYFRAME_STAND).id)
    mujoco.mj_forward(model, data)
    pelvis = model.body(names.BASE_BODY).id
    start = data.xpos[pelvis].copy()
    path = []
    while data.time < STAND_SECONDS - 1e-9:
        mujoco.mj_step(model, data)
        path.append(data.xpos[pelvis].copy())
    return data, start, np.array(path)


def _element_type(const: str):
    for suffix, obj in ELEMENT_OF_SUFFIX.items():
        if const.endswith(suffix):
            return obj
    for prefix, obj in ELEMENT_OF_PREFIX.items():
        if const.startswith(prefix):
            return obj
    return None


def _named_constants():
    """(constant name, element name) for every str constant, dict value and tuple entry of `names`."""
    out = []
    for const in dir(names):
        if not const.isupper() or const in NOT_ELEMENT_NAMES:
            continue
        value = getattr(names, const)
        if isinstance(value, str):
            out.append((const, value))
        elif isinstance(value, dict):
            out += [(const, v) for v in value.values() if isinstance(v, str)]
        elif isinstance(value, tuple):
            out += [(const, v) for v in value if isinstance(v, str)]
    return out


def _robot_bodies(model):
    root = model.body(names.BASE_BODY).id
    return [b for b in range(model.nbody) if model.body_rootid[b] == root]


def test_every_name_exists_as_the_right_element(model):
    consts = _named_constants()
    assert len(consts) > 50
    bag_model = compile_scene(SceneOptions(box="bag"))
    missing = []
    for const, name in consts:
        obj = _element_type(const)
        assert obj is not None, (
            f"names.{const} = {name!r}: cannot tell its element type; end the constant's "
            f"name with one of {sorted(ELEMENT_OF_SUFFIX)} or add it to NOT_ELEMENT_NAMES"
        )
        scene = bag_model if const.startswith(BAG_SCENE_ONLY) else model
        if mujoco.mj_name2id(scene, obj, name) < 0:
            missing.append(f"names.{const}: {obj.name} {name!r}")
    assert not missing, "not in the compiled scene: " + ", ".join(missing)
    lobe = f"{names.BAG_LOBE}0"
    for obj in (mujoco.mjtObj.mjOBJ_BODY, mujoco.mjtObj.mjOBJ_JOINT, mujoco.mjtObj.mjOBJ_GEOM):
        assert mujoco.mj_name2id(bag_model, obj, lobe) >= 0, f"the bag scene has no {obj.name} {lobe!r}"


def test_each_actuated_joint_has_a_position_actuator_and_a_jointpos_sensor(model):
    assert len(set(names.ROBOT_JOINTS)) == len(names.ROBOT_JOINTS)
    for j in names.ROBOT_JOINTS:
        jid = model.joint(j).id
        acts = [
            a
            for a in range(model.nu)
            if model.actuator_trntype[a] == mujoco.mjtTrn.mjTRN_JOINT and model.actuator_trnid[a, 0] == jid
        ]
        assert len(acts) == 1, f"joint {j!r} has {len(acts)} actuators, expected 1"
        a = acts[0]
        kp = model.actuator_gainprm[a, 0]
        assert model.actuator_gaintype[a] == mujoco.mjtGain.mjGAIN_FIXED and kp > 0, j
        assert model.actuator_biastype[a] == mujoco.mjtBias.mjBIAS_AFFINE, j
        assert model.actuator_biasprm[a, 1] == pytest.approx(-kp), f"{j!r} is not a position servo"
        assert model.actuator_biasprm[a, 2] < 0, f"{j!r} position servo has no damping"
        sensor = model.sensor(f"jointpos_{j}")
        assert sensor.type[0] == mujoco.mjtSensor.mjSENS_JOINTPOS and sensor.objid[0] == jid, j
    # ... and nothing else is actuated.
    assert model.nu == len(names.ROBOT_JOINTS)
    robot = set(_robot_bodies(model))
    hinges = {
        model.joint(j).name
        for j in range(model.njnt)
        if model.jnt_bodyid[j] in robot and model.jnt_type[j] != mujoco.mjtJoint.mjJNT_FREE
    }
    assert hinges == set(names.ROBOT_JOINTS)


def test_every_servo_is_torque_limited_and_saturates_at_its_limit(model):
    """Each servo has a symmetric torque limit; one driven far from its joint gives exactly that torque."""
    for a in range(model.nu):
        lo, hi = model.actuator_forcerange[a]
        assert model.actuator_forcelimited[a] and hi > 0 and lo == -hi, model.actuator(a).name
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key(names.KEYFRAME_STAND).id)
    elbow = model.actuator("l_elbow")
    jnt = model.joint("l_elbow")
    limit = elbow.forcerange[1]
    data.ctrl[elbow.id] = jnt.range[1]  # a target at the end of the range, far from the stand pose
    mujoco.mj_forward(model, data)
    unclamped = elbow.gainprm[0] * (data.ctrl[elbow.id] - data.qpos[jnt.qposadr[0]])
    assert unclamped > 2 * limit
    assert data.actuator_force[elbow.id] == limit
    assert data.qfrc_actuator[jnt.dofadr[0]] == pytest.approx(limit)


def test_joints_have_armature_and_limits(model):
    for j in names.ROBOT_JOINTS:
        jnt = model.joint(j)
        assert model.dof_armature[jnt.dofadr[0]] > 0, f"{j!r} has no armature"
        assert jnt.limited[0] and jnt.range[0] < jnt.range[1], f"{j!r} has no joint range"


def test_mass_and_height(model):
    mass = sum(model.body_mass[b] for b in _robot_bodies(model))
    assert 70.0 <= mass <= 85.0, mass
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key(names.KEYFRAME_STAND).id)
    mujoco.mj_forward(model, data)
    robot = set(_robot_bodies(model))
    top = -np.inf
    for g in range(model.ngeom):
        if model.geom_bodyid[g] not in robot or model.geom_contype[g] == model.geom_conaffinity[g] == 0:
            continue  # skin taxel meshes and other non-colliding geoms do not count
        size, rot, z = model.geom_size[g], data.geom_xmat[g].reshape(3, 3), data.geom_xpos[g][2]
        match model.geom_type[g]:
            case mujoco.mjtGeom.mjGEOM_SPHERE:
                top = max(top, z + size[0])
            case mujoco.mjtGeom.mjGEOM_CAPSULE:
                top = max(top, z + abs(rot[2, 2]) * size[1] + size[0])
            case mujoco.mjtGeom.mjGEOM_BOX:
                top = max(top, z + np.abs(rot[2]) @ size)
            case _:
                top = max(top, z + model.geom_rbound[g])
    assert 1.70 <= top <= 1.80, f"standing height (head top) {top:.3f} m"


def test_solver_settings(model):
    assert model.opt.timestep == pytest.approx(0.002)
    assert model.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    assert model.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC
    assert model.vis.quality.shadowsize == 0 and model.vis.quality.offsamples == 0


def test_stand_keyframe_targets_its_own_pose(model):
    key = model.key(names.KEYFRAME_STAND)
    for a in range(model.nu):
        qadr = model.jnt_qposadr[model.actuator_trnid[a, 0]]
        assert key.ctrl[a] == pytest.approx(key.qpos[qadr]), model.actuator(a).name


def test_no_warnings_after_one_second(model):
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key(names.KEYFRAME_STAND).id)
    while data.time < 1.0:
        mujoco.mj_step(model, data)
    warnings = {mujoco.mjtWarning(i).name: w.number for i, w in enumerate(data.warning) if w.number}
    assert not warnings, warnings
    assert np.all(np.isfinite(data.qpos)) and np.all(np.isfinite(data.qacc))


def test_stands_ten_seconds_under_pd(model, stand_run):
    data, start, path = stand_run
    drift = np.linalg.norm(path[-1] - start)
    assert drift < 0.01, f"pelvis moved {1000 * drift:.1f} mm in {STAND_SECONDS} s (limit 10 mm)"
    assert np.linalg.norm(data.qvel[:3]) < 0.01, "the base is still moving at the end"
    assert not [w.number for w in data.warning if w.number]
    floor = model.geom(names.FLOOR_GEOM).id
    for side in names.SIDES:
        sole = model.geom(names.SOLE_GEOMS[side]).id
        tilt = np.degrees(np.arccos(np.clip(data.geom_xmat[sole].reshape(3, 3)[2, 2], -1, 1)))
        assert tilt < 0.5, f"{side} sole tilted {tilt:.2f} deg"
        z = data.site(names.SOLE_SITES[side]).xpos[2]
        assert abs(z) < 0.002, f"{side} sole at z = {1000 * z:.1f} mm"
        n_contacts = sum({c.geom1, c.geom2} == {sole, floor} for c in data.contact[: data.ncon])
        assert n_contacts >= 3, f"{side} sole has {n_contacts} floor contacts: not flat on the floor"


def test_head_camera_renders(model):
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key(names.KEYFRAME_STAND).id)
    mujoco.mj_forward(model, data)
    h, w, _ = IMAGE_SHAPE
    try:
        renderer = mujoco.Renderer(model, h, w)
    except Exception as e:  # no GL backend here (e.g. MUJOCO_GL unset or no EGL/OSMesa)
        pytest.skip(f"cannot render (set MUJOCO_GL=egl or osmesa): {type(e).__name__}: {e}")
    opt = mujoco.MjvOption()
    opt.sitegroup[2] = 0  # skin cells hidden from the head camera
    with renderer:
        renderer.update_scene(data, camera=names.HEAD_CAMERA, scene_option=opt)
        img = renderer.render()
    assert img.shape == IMAGE_SHAPE and img.dtype == np.uint8
    assert img.std() > 10 and len(np.unique(img.reshape(-1, 3), axis=0)) > 50, "blank head camera image"
