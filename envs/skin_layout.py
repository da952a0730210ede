"""The e-skin layout: 163 hexagonal cells in 11 patches on chest, upper arms, forearms and wrists.

Pure geometry, no MuJoCo: the layout is a table of cells (name, patch, body, position and outward unit normal
in the body frame) plus the neighbour graph TACT-GCN uses. Cells sit on a true hexagonal lattice (row spacing
``sqrt(3)/2`` of the pitch, odd rows shifted by half a pitch) wrapped around the limb capsules or laid flat on
the chest. Each limb segment is one lattice; patches split it by rows, so neighbours cross patch borders on
the same limb, as on the real sheet-shaped e-skin.

Cell counts match the real RHP7 Kaleido (163 cells, 11 patches): chest 45, upper arms 2 x (15 + 10), forearms
2 x (12 + 12), wrists 2 x 10. The cell order is fixed: chest, then the left arm (upper arm a, b, forearm a, b,
wrist), then the right arm in the same order, and within a patch row by row.
"""

from __future__ import annotations

import dataclasses
import functools
import math

import numpy as np

from lerobot_tact.errors import TactError

ROW_SPACING = math.sqrt(3.0) / 2.0
"""Hex lattice row spacing as a fraction of the pitch."""


@dataclasses.dataclass(frozen=True)
class CylinderLattice:
    """A hex lattice wrapped around a limb whose axis is the body's local -z.

    Attributes:
        body: MuJoCo body carrying the cells.
        radius: limb radius [m]; cells sit on this surface.
        cols: cells around the limb (full wrap: the pitch is ``2 pi radius / cols``).
        rows: rings along the limb.
        z_start: local z of the first ring [m] (rings go towards -z).
        patches: (patch name, number of rings) from the first ring on; the counts add up to ``rows``.
        angle_offset: angle of the first cell about the limb axis, from the local +x axis [rad].
        mirror: mirror the angles (theta -> -theta) for a right-side limb so cells are mirror images.
    """

    body: str
    radius: float
    cols: int
    rows: int
    z_start: float
    patches: tuple[tuple[str, int], ...]
    angle_offset: float = 0.0
    mirror: bool = False

    def __post_init__(self):
        if self.radius <= 0 or self.cols < 3 or self.rows < 2:
            raise TactError(
                f"bad cylinder lattice on {self.body!r}: radius={self.radius}, cols={self.cols}, "
                f"rows={self.rows}; need radius > 0, cols >= 3, rows >= 2"
            )
        if sum(n for _, n in self.patches) != self.rows:
            raise TactError(f"patch rows {self.patches} on {self.body!r} do not add up to rows={self.rows}")

    @property
    def pitch(self) -> float:
        """Cell pitch along the surface [m]."""
        return 2.0 * math.pi * self.radius / self.cols


@dataclasses.dataclass(frozen=True)
class PlaneLattice:
    """A flat hex lattice on a body face.

    Attributes:
        body: MuJoCo body carrying the cells.
        patch: patch name.
        origin: local position of the lattice centre [m].
        normal: outward unit normal of the face (local frame).
        col_axis: unit vector along a row (local frame), orthogonal to ``normal``.
        pitch: cell pitch [m].
        cols: cells per row.
        rows: rows, stacked along ``normal x col_axis`` downwards.
    """

    body: str
    patch: str
    origin: tuple[float, float, float]
    normal: tuple[float, float, float]
    col_axis: tuple[float, float, float]
    pitch: float
    cols: int
    rows: int

    def __post_init__(self):
        if self.pitch <= 0 or self.cols < 2 or self.rows < 2:
            raise TactError(
                f"bad plane lattice {self.patch!r}: pitch={self.pitch}, cols={self.cols}, "
                f"rows={self.rows}; need pitch > 0, cols >= 2, rows >= 2"
            )
        if abs(float(np.dot(self.normal, self.col_axis))) > 1e-9:
            raise TactError(f"plane lattice {self.patch!r}: col_axis must be orthogonal to normal")


def _hex_neighbors(rows: int, cols: int, wrap: bool) -> list[list[int]]:
    """Neighbour lists of an odd-row-shifted hex lattice indexed ``k * cols + j``."""
    nbrs: list[list[int]] = []
    for k in range(rows):
        for j in range(cols):
            cand = [(k, j - 1), (k, j + 1)]
            shift = (-1, 0) if k % 2 == 0 else (0, 1)
            for dk in (-1, 1):
                cand += [(k + dk, j + shift[0]), (k + dk, j + shift[1])]
            out = []
            for kk, jj in cand:
                if not 0 <= kk < rows:
                    continue
                if wrap:
                    jj %= cols
                elif not 0 <= jj < cols:
                    continue
                idx = kk * cols + jj
                if idx != k * cols + j and idx not in out:
                    out.append(idx)
            nbrs.append(sorted(out))
    return nbrs


@dataclasses.dataclass(frozen=True)
class SkinLayout:
    """The cell table and neighbour graph of the whole skin.

    Attributes:
        cell_names: (N,) cell names, ``<patch>_<index>``.
        patch_names: (P,) patch names in order.
        patch_ids: (N,) patch index of each cell.
        bodies: (N,) body name of each cell.
        positions: (N, 3) cell centres on the link surface, body frame [m].
        normals: (N, 3) outward unit normals, body frame.
        pitches: (N,) lattice pitch of each cell's patch [m].
        lattice_rc: (N, 2) (row, col) of each cell in its limb lattice.
        neighbors: N neighbour lists (cell indices), symmetric.
    """

    cell_names: tuple[str, ...]
    patch_names: tuple[str, ...]
    patch_ids: np.ndarray
    bodies: tuple[str, ...]
    positions: np.ndarray
    normals: np.ndarray
    pitches: np.ndarray
    lattice_rc: np.ndarray
    neighbors: tuple[tuple[int, ...], ...]

    @property
    def n_cells(self) -> int:
        """Number of cells."""
        return len(self.cell_names)

    def adjacency(self) -> np.ndarray:
        """Dense symmetric (N, N) 0/1 adjacency matrix, no self loops."""
        a = np.zeros((self.n_cells, self.n_cells), dtype=np.float32)
        for i, nb in enumerate(self.neighbors):
            a[i, list(nb)] = 1.0
        return a

    def edge_index(self) -> np.ndarray:
        """(2, E) directed edge list (both directions), sorted."""
        edges = [(i, j) for i, nb in enumerate(self.neighbors) for j in nb]
        return np.array(edges, dtype=np.int64).T

    def patch_cells(self, patch: str) -> np.ndarray:
        """Indices of the cells of one patch."""
        if patch not in self.patch_names:
            raise TactError(f"unknown patch {patch!r}; valid: {', '.join(self.patch_names)}")
        return np.flatnonzero(self.patch_ids == self.patch_names.index(patch))

    def to_dict(self) -> dict:
        """JSON-ready description (stored with datasets so policies can read the graph)."""
        return {
            "n_cells": self.n_cells,
            "cell_names": list(self.cell_names),
            "patch_names": list(self.patch_names),
            "patch_ids": self.patch_ids.tolist(),
            "bodies": list(self.bodies),
            "positions": np.round(self.positions, 6).tolist(),
            "normals": np.round(self.normals, 6).tolist(),
            "pitches": np.round(self.pitches, 6).tolist(),
            "neighbors": [list(nb) for nb in self.neighbors],
            "frame": "body",
        }


def _cylinder_cells(lat: CylinderLattice):
    h = ROW_SPACING * lat.pitch
    step = 2.0 * math.pi / lat.cols
    sign = -1.0 if lat.mirror else 1.0
    pos, nrm, rc = [], [], []
    for k in range(lat.rows):
        for j in range(lat.cols):
            theta = sign * (lat.angle_offset + (j + 0.5 * (k % 2)) * step)
            n = np.array([math.cos(theta), math.sin(theta), 0.0])
            pos.append(lat.radius * n + np.array([0.0, 0.0, lat.z_start - k * h]))
            nrm.append(n)
            rc.append((k, j))
    patch_of_row = [name for name, n in lat.patches for _ in range(n)]
    patches = [patch_of_row[k] for k, _ in rc]
    return pos, nrm, rc, patches, _hex_neighbors(lat.rows, lat.cols, wrap=True), lat.pitch


def _plane_cells(lat: PlaneLattice):
    n = np.asarray(lat.normal, dtype=float)
    u = np.asarray(lat.col_axis, dtype=float)
    v = -np.cross(n, u)  # rows go "down" the face
    v = v if v[2] <= 0 else -v
    h = ROW_SPACING * lat.pitch
    pos, nrm, rc = [], [], []
    for k in range(lat.rows):
        for j in range(lat.cols):
            du = (j + 0.5 * (k % 2) - (lat.cols - 0.5) / 2.0) * lat.pitch
            dv = (k - (lat.rows - 1) / 2.0) * h
            pos.append(np.asarray(lat.origin) + du * u + dv * v)
            nrm.append(n)
            rc.append((k, j))
    patches = [lat.patch] * len(pos)
    return pos, nrm, rc, patches, _hex_neighbors(lat.rows, lat.cols, wrap=False), lat.pitch


def _limb_lattices(side: str) -> list[CylinderLattice]:
    mirror = side == "r"
    return [
        CylinderLattice(
            f"{side}_upper_arm",
            0.05,
            5,
            5,
            -0.03,
            ((f"{side}_upper_arm_a", 3), (f"{side}_upper_arm_b", 2)),
            mirror=mirror,
        ),
        CylinderLattice(
            f"{side}_forearm",
            0.045,
            6,
            4,
            -0.03,
            ((f"{side}_forearm_a", 2), (f"{side}_forearm_b", 2)),
            mirror=mirror,
        ),
        CylinderLattice(f"{side}_wrist", 0.04, 5, 2, -0.02, ((f"{side}_wrist", 2),), mirror=mirror),
    ]


def default_lattices() -> list[CylinderLattice | PlaneLattice]:
    """The Kaleido stand-in's skin: 163 cells in 11 patches."""
    chest = PlaneLattice(
        "torso",
        "chest",
        origin=(0.12, 0.0, 0.33),
        normal=(1.0, 0.0, 0.0),
        col_axis=(0.0, 1.0, 0.0),
        pitch=0.038,
        cols=9,
        rows=5,
    )
    return [chest, *_limb_lattices("l"), *_limb_lattices("r")]


def build_skin_layout(lattices: list[CylinderLattice | PlaneLattice] | None = None) -> SkinLayout:
    """Build the cell table and neighbour graph from lattice specs (default: the Kaleido stand-in's)."""
    lattices = default_lattices() if lattices is None else lattices
    names, patch_seq, bodies, pos, nrm, pitches, rc, nbrs = [], [], [], [], [], [], [], []
    for lat in lattices:
        p, n, r, patches, local_nbrs, pitch = (
            _cylinder_cells(lat) if isinstance(lat, CylinderLattice) else _plane_cells(lat)
        )
        base = len(pos)
        pos += p
        nrm += n
        rc += r
        pitches += [pitch] * len(p)
        bodies += [lat.body] * len(p)
        nbrs += [tuple(base + i for i in nb) for nb in local_nbrs]
        for patch in patches:
            if patch not in patch_seq:
                patch_seq.append(patch)
        names += patches
    patch_ids = np.array([patch_seq.index(p) for p in names], dtype=np.int64)
    counters: dict[str, int] = {}
    cell_names = []
    for p in names:
        cell_names.append(f"{p}_{counters.get(p, 0):02d}")
        counters[p] = counters.get(p, 0) + 1
    return SkinLayout(
        cell_names=tuple(cell_names),
        patch_names=tuple(patch_seq),
        patch_ids=patch_ids,
        bodies=tuple(bodies),
        positions=np.array(pos, dtype=np.float64),
        normals=np.array(nrm, dtype=np.float64),
        pitches=np.array(pitches, dtype=np.float64),
        lattice_rc=np.array(rc, dtype=np.int64),
        neighbors=tuple(nbrs),
    )


@functools.cache
def default_skin_layout() -> SkinLayout:
    """The default layout, built once."""
    return build_skin_layout()
