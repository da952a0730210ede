import mujoco
import numpy as np
import pytest

from lerobot_tact.envs.scene import build_spec


def pressing_model(box_pos, box_size=(0.1, 0.1, 0.1), soft=True):
    """Robot with skin, base welded (no free joint), gravity off, a free box at box_pos (world)."""
    spec = build_spec(world=False)
    pelvis = spec.body("pelvis")
    spec.delete(pelvis.first_joint())
    spec.option.gravity = [0, 0, 0]
    body = spec.worldbody.add_body(name="probe", pos=list(box_pos))
    body.add_freejoint(name="probe_root")
    g = body.add_geom(name="probe", type=mujoco.mjtGeom.mjGEOM_BOX, size=[s / 2 for s in box_size], mass=1.0)
    g.contype, g.conaffinity, g.group = 1, 3, 0
    if soft:
        g.solref = [0.05, 1.0]
        g.solimp = [0.0, 0.95, 0.02, 0.5, 2.0]
    model = spec.compile()
    return model


def press(model, force, steps=600):
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    bid = model.body("probe").id
    for _ in range(steps):
        data.xfrc_applied[bid, :3] = force
        data.qvel[-6:] *= 0.98  # light damping on the probe
        mujoco.mj_step(model, data)
    return data


@pytest.fixture(scope="module")
def rng():
    return np.random.default_rng(0)
