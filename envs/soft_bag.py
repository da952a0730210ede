"""A soft, bulky object: a filled plastic bag, built as a radial-spring soft body of rigid lobes.

The paper's second object (Sec. V, "Holding up a large plastic bag") is a large plastic bag the robot holds
with both arms and the chest. We model a bag filled with soft, light contents (clothes, packing foam) as the
soft body of MuJoCo 2.x's ``composite type="ellipsoid"``: a rigid core with a free joint, and ``n_lobes``
sphere lobes spread over a rounded box around it (``BAG_SHAPE_EXPONENT``), each on a slide joint along its
outward direction with a spring that pushes it back out. A press moves the lobes under it inward, so the
bag yields where it is squeezed and keeps its bulk elsewhere; tendon springs between neighbouring lobes
spread a dent over its neighbours, as the film and the contents do.

Why lobes and not MuJoCo's flex: a flex's contacts have no geom (``mjContact.geom == -1``), and the e-skin's
touch model (``lerobot_tact.envs.skin``) spreads each contact's force over the cells by the signed distance
to the object's geom; the proximity rays (``mj_ray``) hit geoms too. Every lobe is a sphere geom, so the skin
reads the bag as it reads the box, with exact distances, and nothing in the skin changes.

What it leaves out: the film's wrinkles and the contents' flow (a lobe moves only along its own ray, so the
bag's volume is not conserved: a hard squeeze flattens it rather than bulging it elsewhere).
"""

from __future__ import annotations

import dataclasses
import math

import mujoco
import numpy as np

from lerobot_tact.envs import names
from lerobot_tact.errors import TactError

BAG_SIZE = (0.34, 0.44, 0.56)
"""Bag extents (depth x, width y, height z) [m]: a 60-80 l bin bag loosely filled, standing upright, about as
wide as the robot's shoulders (0.46 m), so the arms close around it from both sides. Standing on the table,
its widest part (mid-height, 1.04 m) is where the leaning robot's forearms reach, and its top is at the
height of the chest's skin once it is lifted."""

BAG_MASS = 1.0
"""Total bag mass [kg]: a large bag of clothes or packing material (the paper does not give it)."""

BAG_SHAPE_EXPONENT = 8.0
"""The lobes lie on the superellipsoid ``sum |x_i / h_i|^e = 1`` of this exponent: a box with rounded edges.
A filled bag takes the shape of its contents and stands on a flat bottom. On an ellipsoid (e = 2) the bag
stood on a few lobes and rolled toward the robot (2 cm in 0.4 s); at e = 4 the 0.56 m tall bag tipped over
against the robot (27 deg); at 8 it stands (1 deg)."""

BAG_LOBES = 64
"""Number of lobes over the bag: their centres 4.6-11 cm apart (median 7 cm), each lobe 13 cm across, so
neighbours overlap and no limb (the forearm is 9 cm across) slips between them."""

LOBE_RADIUS = 0.065
"""Radius of each lobe sphere [m]: neighbouring lobes overlap, so the surface is closed."""

LOBE_STIFFNESS = 250.0
"""Radial spring of each lobe [N/m]: a 10 N press of a forearm across 3-4 lobes dents the bag by about 1 cm,
a 40 N hug by 4-5 cm, as a loosely filled bag of clothes gives."""

LOBE_TRAVEL = 0.08
"""How far a lobe can be pressed in [m] (its joint range): the contents' thickness under the film."""

LOBE_DAMPING_RATIO = 0.7
"""Damping of each lobe's spring as a fraction of critical (soft contents dissipate: a poke does not ring)."""

NEIGHBOUR_STIFFNESS = 100.0
"""Spring on the difference of two neighbouring lobes' travel [N/m] (fixed tendon): a dent spreads."""

BAG_FRICTION = 0.6
"""Sliding friction of the bag's polyethylene film on the robot's plastic shell and on the table (PE film
on ABS or lacquered wood: 0.4-0.7)."""

BAG_SOLREF = (0.02, 1.0)
"""Contact softness of the film on a lobe (``solref``): stiff, the lobe springs give the bag's softness."""

BAG_CONTYPE, BAG_CONAFFINITY = 4, 3
"""Collision bits of the lobes: they collide with the robot (contype 2, conaffinity 1) and the world
(1, 3), not with each other."""

BAG_RGBA = (0.15, 0.17, 0.20, 1.0)
"""A black bin bag."""


def lobe_directions(n: int) -> np.ndarray:
    """(n, 3) unit vectors spread evenly over the sphere (the Fibonacci lattice)."""
    if n < 8:
        raise TactError(f"n_lobes must be >= 8, got {n}")
    k = np.arange(n) + 0.5
    z = 1.0 - 2.0 * k / n
    phi = k * math.pi * (3.0 - math.sqrt(5.0))
    r = np.sqrt(1.0 - z * z)
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)


@dataclasses.dataclass(frozen=True)
class BagParams:
    """The bag's build parameters (validated).

    Attributes:
        size: extents (x, y, z) [m] of the lobes' outer surface.
        mass: total mass [kg].
        n_lobes: number of lobes.
        lobe_radius: lobe sphere radius [m].
        stiffness: radial spring of each lobe [N/m].
        friction: sliding friction of the film.
    """

    size: tuple[float, float, float] = BAG_SIZE
    mass: float = BAG_MASS
    n_lobes: int = BAG_LOBES
    lobe_radius: float = LOBE_RADIUS
    stiffness: float = LOBE_STIFFNESS
    friction: float = BAG_FRICTION

    def __post_init__(self):
        if len(self.size) != 3 or not all(math.isfinite(s) and 0.15 <= s <= 0.8 for s in self.size):
            raise TactError(f"bag size {self.size} [m]: expected three extents in [0.15, 0.8]")
        if not (math.isfinite(self.mass) and 0.1 <= self.mass <= 5.0):
            raise TactError(f"bag mass {self.mass} [kg] outside [0.1, 5.0]")
        if not 8 <= self.n_lobes <= 400:
            raise TactError(f"n_lobes {self.n_lobes} outside [8, 400]")
        if not 0.01 <= self.lobe_radius < 0.5 * min(self.size):
            raise TactError(f"lobe_radius {self.lobe_radius} [m] outside [0.01, {0.5 * min(self.size)})")
        if not (math.isfinite(self.stiffness) and self.stiffness > 0):
            raise TactError(f"lobe stiffness {self.stiffness} [N/m] must be > 0")
        if not (math.isfinite(self.friction) and 0.1 <= self.friction <= 2.0):
            raise TactError(f"bag friction {self.friction} outside [0.1, 2.0]")

    def lobe_centres(self) -> np.ndarray:
        """(n, 3) rest centres of the lobes in the core's frame.

        On a rounded box (the superellipsoid of exponent ``BAG_SHAPE_EXPONENT``) inset by a lobe radius.
        """
        d = lobe_directions(self.n_lobes)
        half = np.asarray(self.size) / 2.0 - self.lobe_radius
        e = BAG_SHAPE_EXPONENT
        return d / (np.sum(np.abs(d / half) ** e, axis=1, keepdims=True) ** (1.0 / e))

    def neighbours(self) -> list[tuple[int, int]]:
        """Pairs of neighbouring lobes: each lobe with its 4 nearest (on the unit sphere), once per pair."""
        d = lobe_directions(self.n_lobes)
        dist = np.linalg.norm(d[:, None] - d[None], axis=2)
        pairs = set()
        for i in range(self.n_lobes):
            for j in np.argsort(dist[i])[1:5]:
                pairs.add((min(i, int(j)), max(i, int(j))))
        return sorted(pairs)


def add_bag_to_spec(spec: mujoco.MjSpec, pos, params: BagParams | None = None, material: str = "") -> None:
    """Add the bag (core body ``names.BAG_BODY`` with its free joint, lobes ``bag_lobe<i>``) to a spec.

    Args:
        spec: the scene spec.
        pos: (3,) world position of the core [m].
        params: build parameters (default ``BagParams()``).
        material: a material name for the lobes ("" for the plain ``BAG_RGBA``).
    """
    p = BagParams() if params is None else params
    centres = p.lobe_centres()
    lobe_mass = 0.9 * p.mass / p.n_lobes
    core = spec.worldbody.add_body(name=names.BAG_BODY, pos=list(pos))
    core.add_freejoint(name=names.BAG_JOINT)
    # The core: a small massive sphere that collides with nothing (the contents' centre of mass).
    g = core.add_geom(name=names.BAG_CORE_GEOM, type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.03, 0, 0])
    g.mass, g.contype, g.conaffinity, g.rgba = 0.1 * p.mass, 0, 0, [0, 0, 0, 0]
    omega = math.sqrt(p.stiffness / lobe_mass)
    damping = 2.0 * LOBE_DAMPING_RATIO * lobe_mass * omega
    for i, c in enumerate(centres):
        axis = c / np.linalg.norm(c)
        lobe = core.add_body(name=f"{names.BAG_LOBE}{i}", pos=c.tolist())
        j = lobe.add_joint(name=f"{names.BAG_LOBE}{i}", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=axis.tolist())
        j.range = [-LOBE_TRAVEL, 0.0]
        j.limited = mujoco.mjtLimited.mjLIMITED_TRUE
        j.stiffness = [p.stiffness, 0.0, 0.0]  # linear term; MuJoCo 4's higher-order terms 0
        j.damping = [damping, 0.0, 0.0]
        geom = lobe.add_geom(
            name=f"{names.BAG_LOBE}{i}",
            type=mujoco.mjtGeom.mjGEOM_SPHERE,
            size=[p.lobe_radius, 0, 0],
            friction=[p.friction, 0.02, 0.001],
            solref=list(BAG_SOLREF),
            priority=1,
            condim=3,
        )
        geom.mass = lobe_mass
        geom.contype, geom.conaffinity, geom.group = BAG_CONTYPE, BAG_CONAFFINITY, 0
        if material:
            geom.material = material
        else:
            geom.rgba = list(BAG_RGBA)
    for a, b in p.neighbours():
        t = spec.add_tendon(name=f"bag_film{a}_{b}")
        t.stiffness = [NEIGHBOUR_STIFFNESS, 0.0, 0.0]
        t.wrap_joint(f"{names.BAG_LOBE}{a}", 1.0)
        t.wrap_joint(f"{names.BAG_LOBE}{b}", -1.0)
