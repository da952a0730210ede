"""The simulated e-skin: builds the cells into an MjSpec and reads touch, proximity and patch wrenches.

Three signals per the real e-skin and the controllers' needs:

* **Touch** (dense, per cell): MuJoCo's native ``tactile`` sensor on one taxel mesh per patch whose vertices
  are the cell centres moved ``TAXEL_OFFSET`` outward along the cell normal. A taxel reads the depth by which
  it lies inside the touching object, so a cell reads about ``TAXEL_OFFSET`` as soon as the object meets the
  skin surface over it and more as the soft object is pressed deeper. Unit of the touch intensity:
  **millimetres of virtual indentation** (0 = no contact). MuJoCo resolves a contact into a few points; the
  taxels give the contact *area* (28 of 30 cells under a pressed box face, not 4). The sensor is evaluated
  only while the cell's body has a contact, at no measurable cost.
* **Proximity** (per cell, once per env step): a ray along the outward normal (``mj_ray``), robot geoms
  excluded, mapped to ``1 - distance / PROXIMITY_RANGE`` clipped to [0, 1] (1 at contact, 0 beyond the range).
* **Patch wrench** (force-true, for admittance, balance and crush detection): the sum of MuJoCo's contact
  forces on the robot's skin-bearing links, each contact attributed to the patch of its nearest cell.
"""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np
from scipy.spatial import Delaunay

from lerobot_tact.envs import names
from lerobot_tact.envs.skin_layout import SkinLayout
from lerobot_tact.errors import TactError
from lerobot_tact.features import TACTILE_MODES

TAXEL_OFFSET = 0.004
"""Taxels sit this far outside the link surface [m] so a contact registers over an area, not at points."""

PROXIMITY_RANGE = 0.10
"""Proximity range [m]: intensity 1 at contact, 0 at and beyond this distance."""

PROXIMITY_RAY_START = 0.02
"""Rays start this far inside the link surface [m] (robot geoms are excluded), so a cell pressed into a soft
object sees the object's near face and reads 1, not the far face."""

CELL_SITE_THICKNESS = 0.001
"""Half thickness of the visual cell discs [m]."""

_RAY_GROUPS = np.array(
    [int(g not in (names.ROBOT_GEOM_GROUP, names.SKIN_MESH_GEOM_GROUP)) for g in range(6)], dtype=np.uint8
)


def _frame_z_to(normal: np.ndarray) -> list[float]:
    """Quaternion (w, x, y, z) rotating +z onto ``normal``."""
    q = np.zeros(4)
    mujoco.mju_quatZ2Vec(q, np.asarray(normal, dtype=np.float64))
    return q.tolist()


def _patch_faces(layout: SkinLayout, cells: np.ndarray) -> np.ndarray:
    """Triangles over the patch's cells, from a Delaunay triangulation of the unrolled lattice."""
    rc = layout.lattice_rc[cells].astype(float)
    uv = np.stack([rc[:, 1] + 0.5 * (rc[:, 0] % 2), rc[:, 0] * np.sqrt(3) / 2], axis=1)
    return Delaunay(uv).simplices


def add_skin_to_spec(spec: mujoco.MjSpec, layout: SkinLayout) -> None:
    """Add the cells (visual sites) and one taxel mesh + tactile sensor per patch to a robot spec.

    Args:
        spec: spec holding the robot bodies named in ``layout.bodies``.
        layout: the cell table.
    """
    for i, name in enumerate(layout.cell_names):
        body = spec.body(layout.bodies[i])
        if body is None:
            raise TactError(
                f"skin cell {name!r} needs body {layout.bodies[i]!r}, which the model does not have"
            )
        site = body.add_site()
        site.name = f"cell_{name}"
        site.type = mujoco.mjtGeom.mjGEOM_CYLINDER
        site.size = [0.42 * layout.pitches[i], CELL_SITE_THICKNESS, 0]
        site.pos = (layout.positions[i] + CELL_SITE_THICKNESS * layout.normals[i]).tolist()
        site.quat = _frame_z_to(layout.normals[i])
        site.rgba = [0.35, 0.75, 0.55, 1.0]
        site.group = 2
    for p, patch in enumerate(layout.patch_names):
        cells = np.flatnonzero(layout.patch_ids == p)
        body = spec.body(layout.bodies[cells[0]])
        verts = layout.positions[cells] + TAXEL_OFFSET * layout.normals[cells]
        mesh = spec.add_mesh()
        mesh.name = f"taxels_{patch}"
        mesh.uservert = verts.ravel().tolist()
        mesh.userface = _patch_faces(layout, cells).ravel().tolist()
        mesh.inertia = mujoco.mjtMeshInertia.mjMESH_INERTIA_SHELL
        geom = body.add_geom()
        geom.name = f"taxels_{patch}"
        geom.type = mujoco.mjtGeom.mjGEOM_MESH
        geom.meshname = mesh.name
        geom.contype = 0
        geom.conaffinity = 0
        geom.mass = 0
        geom.group = names.SKIN_MESH_GEOM_GROUP
        geom.rgba = [0.2, 0.8, 0.6, 0.3]
        sensor = spec.add_sensor()
        sensor.type = mujoco.mjtSensor.mjSENS_TACTILE
        sensor.name = f"tactile_{patch}"
        sensor.objtype = mujoco.mjtObj.mjOBJ_MESH
        sensor.objname = mesh.name
        sensor.reftype = mujoco.mjtObj.mjOBJ_GEOM
        sensor.refname = geom.name


@dataclasses.dataclass
class PatchWrench:
    """Contact wrench on one patch, world frame.

    Attributes:
        force: (3,) total contact force on the robot [N].
        torque: (3,) moment about ``point`` [N m].
        point: (3,) force-weighted centre of the contacts [m] (the patch centroid when no contact).
        normal: (3,) outward unit normal of the patch at ``point``.
        pressure: normal force pressing into the skin [N] (>= 0).
    """

    force: np.ndarray
    torque: np.ndarray
    point: np.ndarray
    normal: np.ndarray
    pressure: float


class Skin:
    """Reads the e-skin of a compiled model built with :func:`add_skin_to_spec`.

    Args:
        model: compiled model.
        layout: the layout used to build it.
        proximity_range: proximity range [m].
    """

    def __init__(self, model: mujoco.MjModel, layout: SkinLayout, proximity_range: float = PROXIMITY_RANGE):
        if proximity_range <= 0:
            raise TactError(f"proximity_range must be > 0 [m], got {proximity_range}")
        self.model = model
        self.layout = layout
        self.proximity_range = float(proximity_range)
        n = layout.n_cells
        self._body_ids = np.array([model.body(b).id for b in layout.bodies])
        # Per patch: its cells, and the (P, N) matrix averaging the cells of each patch.
        self._patch_cells = [layout.patch_cells(patch) for patch in layout.patch_names]
        self._patch_mean = np.zeros((len(self._patch_cells), n))
        for p, cells in enumerate(self._patch_cells):
            self._patch_mean[p, cells] = 1.0 / len(cells)
        self._tactile_slices = []
        for patch, cells in zip(layout.patch_names, self._patch_cells, strict=True):
            sid = model.sensor(f"tactile_{patch}").id
            if model.sensor_dim[sid] != 3 * len(cells):
                raise TactError(
                    f"tactile sensor of {patch!r} has {model.sensor_dim[sid]} values, "
                    f"expected {3 * len(cells)}"
                )
            self._tactile_slices.append((cells, model.sensor_adr[sid]))
        self._touch = np.zeros(n)
        self._prox = np.zeros(n)
        self._geomid = np.zeros(1, dtype=np.int32)
        # Contact attribution: which geoms belong to skin-bearing bodies, and their cells.
        robot_geom = model.geom_group == names.ROBOT_GEOM_GROUP
        self._is_robot_geom = robot_geom
        self._skin_body_cells = {
            int(b): np.flatnonzero(self._body_ids == b) for b in np.unique(self._body_ids)
        }
        self._geom_skin_body = np.full(model.ngeom, -1)
        for g in range(model.ngeom):
            b = int(model.geom_bodyid[g])
            if robot_geom[g] and b in self._skin_body_cells:
                self._geom_skin_body[g] = b
        self._force6 = np.zeros(6)

    @property
    def n_cells(self) -> int:
        """Number of cells."""
        return self.layout.n_cells

    def cell_frames(self, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
        """World positions (N, 3) and outward normals (N, 3) of the cells."""
        xmat = data.xmat[self._body_ids].reshape(-1, 3, 3)
        pos = data.xpos[self._body_ids] + np.einsum("nij,nj->ni", xmat, self.layout.positions)
        nrm = np.einsum("nij,nj->ni", xmat, self.layout.normals)
        return pos, nrm

    def touch(self, data: mujoco.MjData) -> np.ndarray:
        """(N,) touch intensity [mm of virtual indentation], >= 0, from the last computed sensordata."""
        for cells, adr in self._tactile_slices:
            self._touch[cells] = data.sensordata[adr : adr + len(cells)]
        return np.maximum(self._touch, 0.0) * 1000.0

    def proximity(self, data: mujoco.MjData) -> np.ndarray:
        """(N,) proximity intensity in [0, 1]: 1 at contact, 0 beyond ``proximity_range``.

        Robot geoms are ignored.
        """
        pos, nrm = self.cell_frames(data)
        r = self.proximity_range
        start = pos - PROXIMITY_RAY_START * nrm
        for i in range(self.n_cells):
            d = mujoco.mj_ray(self.model, data, start[i], nrm[i], _RAY_GROUPS, 1, -1, self._geomid)
            d = max(d - PROXIMITY_RAY_START, 0.0) if d >= 0 else -1.0
            self._prox[i] = 0.0 if d < 0 or d >= r else 1.0 - d / r
        return self._prox.copy()

    def read(self, data: mujoco.MjData, mode: str = "touch_proximity") -> np.ndarray:
        """The tactile observation: (326,) touch then proximity or (163,) touch in ``touch`` mode, float32."""
        if mode not in TACTILE_MODES:
            raise TactError(f"unknown tactile mode {mode!r}; valid: {', '.join(TACTILE_MODES)}")
        touch = self.touch(data)
        if mode == "touch":
            return touch.astype(np.float32)
        return np.concatenate([touch, self.proximity(data)]).astype(np.float32)

    def contact_forces(self, data: mujoco.MjData):
        """Yield (cell index, world point, world force on the robot) for every robot-skin / object contact."""
        m = self.model
        for i in range(data.ncon):
            c = data.contact[i]
            g1, g2 = c.geom1, c.geom2
            b1, b2 = self._geom_skin_body[g1], self._geom_skin_body[g2]
            if b1 >= 0 and not self._is_robot_geom[g2]:
                body, sign = b1, -1.0
            elif b2 >= 0 and not self._is_robot_geom[g1]:
                body, sign = b2, 1.0
            else:
                continue
            mujoco.mj_contactForce(m, data, i, self._force6)
            frame = c.frame.reshape(3, 3)
            force = sign * (frame.T @ self._force6[:3])  # force on geom2 is +, on geom1 is -
            cells = self._skin_body_cells[body]
            xmat = data.xmat[body].reshape(3, 3)
            local = xmat.T @ (c.pos - data.xpos[body])
            nearest = cells[np.argmin(np.sum((self.layout.positions[cells] - local) ** 2, axis=1))]
            yield nearest, c.pos.copy(), force

    def patch_wrenches(self, data: mujoco.MjData) -> dict[str, PatchWrench]:
        """Force-true contact wrench per patch (world frame); zero wrench for untouched patches."""
        pos, nrm = self.cell_frames(data)
        hits: dict[int, list] = {}
        for cell, point, force in self.contact_forces(data):
            hits.setdefault(int(self.layout.patch_ids[cell]), []).append((cell, point, force))
        centroids = self._patch_mean @ pos
        mean_normals = self._patch_mean @ nrm
        lengths = np.linalg.norm(mean_normals, axis=1)
        out = {}
        for p, patch in enumerate(self.layout.patch_names):
            contacts = hits.get(p, [])
            if not contacts:
                # A full wrap's normals cancel: then the first cell's.
                cells = self._patch_cells[p]
                n = mean_normals[p] / lengths[p] if lengths[p] > 1e-6 else nrm[cells[0]]
                out[patch] = PatchWrench(np.zeros(3), np.zeros(3), centroids[p], n, 0.0)
                continue
            w = np.array([max(np.linalg.norm(f), 1e-9) for _, _, f in contacts])
            point = np.sum([wi * pt for wi, (_, pt, _) in zip(w, contacts, strict=True)], axis=0) / w.sum()
            normal = np.sum([wi * nrm[c] for wi, (c, _, _) in zip(w, contacts, strict=True)], axis=0)
            normal /= np.linalg.norm(normal)
            force = np.sum([f for _, _, f in contacts], axis=0)
            torque = np.sum([np.cross(pt - point, f) for _, pt, f in contacts], axis=0)
            pressure = float(max(0.0, -np.dot(force, normal)))
            out[patch] = PatchWrench(force, torque, point, normal, pressure)
        return out
