"""The e-skin layout stored beside a dataset, and the skin graph TACT-GCN convolves over.

The recorder writes ``<dataset root>/meta/skin_layout.json``::

    {"n_cells": 163,
     "neighbors": [[1, 12], [0, 2, 13], ...],      # neighbour lists, cell order = tactile vector order
     "positions": [[x, y, z], ...],                 # cell centres in their link frame [m]
     "normals": [[nx, ny, nz], ...],                # outward unit normals in their link frame
     "patch_ids": [0, 0, ..., 10],                  # patch index of each cell
     "patch_names": ["chest", "l_upper_arm", ...]}  # name of each patch index

Edges are undirected: ``j in neighbors[i]`` or ``i in neighbors[j]`` both join cells i and j.
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from lerobot_tact.errors import TactError

SKIN_LAYOUT_FILENAME = "skin_layout.json"
"""File name of the skin layout inside a dataset's ``meta/`` folder."""


@dataclass(frozen=True)
class SkinLayout:
    """Geometry and graph of the e-skin cells, in the cell order of the tactile vector.

    Attributes:
        n_cells: number of cells N.
        neighbors: (N,) neighbour lists.
        positions: (N, 3) cell centres in their link frame [m].
        normals: (N, 3) outward unit normals in their link frame.
        patch_ids: (N,) patch index of each cell.
        patch_names: name of each patch index.
    """

    n_cells: int
    neighbors: list[list[int]]
    positions: list[list[float]]
    normals: list[list[float]]
    patch_ids: list[int]
    patch_names: list[str]

    def __post_init__(self):
        if len(self.neighbors) != self.n_cells:
            raise TactError(f"skin layout: n_cells={self.n_cells} but {len(self.neighbors)} neighbour lists")
        for name in ("positions", "normals", "patch_ids"):
            n = len(getattr(self, name))
            if n != self.n_cells:
                raise TactError(f"skin layout: n_cells={self.n_cells} but {n} {name}")
        for i, row in enumerate(self.neighbors):
            for j in row:
                if not 0 <= int(j) < self.n_cells:
                    raise TactError(
                        f"skin layout: neighbors[{i}] holds {j}; indices must be in [0, {self.n_cells})"
                    )

    def save(self, dataset_root: str | Path) -> Path:
        """Write the layout to ``<dataset_root>/meta/skin_layout.json`` and return that path."""
        path = Path(dataset_root) / "meta" / SKIN_LAYOUT_FILENAME
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(asdict(self)))
        return path

    @classmethod
    def load(cls, dataset_root_or_meta: Any) -> SkinLayout:
        """Read the layout of a dataset.

        Args:
            dataset_root_or_meta: the dataset root, its ``meta`` folder, the json file itself, or an object
                with a ``root`` attribute (``LeRobotDatasetMetadata``, ``LeRobotDataset``).

        Raises:
            TactError: if the file is missing or malformed.
        """
        path = _layout_path(dataset_root_or_meta)
        try:
            data = json.loads(path.read_text())
        except FileNotFoundError:
            raise TactError(
                f"no skin layout at {path}; the recorder writes meta/{SKIN_LAYOUT_FILENAME} (needed by "
                "TACT-GCN). Give policy.skin_adjacency explicitly, or use a variant without GCN."
            ) from None
        except json.JSONDecodeError as e:
            raise TactError(f"skin layout {path} is not valid JSON: {e}") from None
        missing = [
            k
            for k in ("n_cells", "neighbors", "positions", "normals", "patch_ids", "patch_names")
            if k not in data
        ]
        if missing:
            raise TactError(f"skin layout {path} lacks the keys {missing}")
        return cls(
            n_cells=int(data["n_cells"]),
            neighbors=[[int(j) for j in row] for row in data["neighbors"]],
            positions=[[float(v) for v in p] for p in data["positions"]],
            normals=[[float(v) for v in p] for p in data["normals"]],
            patch_ids=[int(p) for p in data["patch_ids"]],
            patch_names=[str(p) for p in data["patch_names"]],
        )


def _layout_path(where: Any) -> Path:
    # Paths have a ``root`` attribute too ("/"): only non-path objects are asked for theirs.
    root = where if isinstance(where, (str, os.PathLike)) else getattr(where, "root", None)
    if root is None:
        raise TactError(f"cannot locate a skin layout from {where!r}: no dataset root")
    path = Path(root)
    if path.suffix == ".json":
        return path
    if path.name == "meta":
        return path / SKIN_LAYOUT_FILENAME
    return path / "meta" / SKIN_LAYOUT_FILENAME


def load_skin_adjacency(dataset_root_or_meta: Any) -> list[list[int]]:
    """Neighbour lists of a dataset's skin graph, as stored in ``TACTConfig.skin_adjacency``.

    Args:
        dataset_root_or_meta: see ``SkinLayout.load``.
    """
    return SkinLayout.load(dataset_root_or_meta).neighbors


def adjacency_matrix(neighbors: Sequence[Sequence[int]]) -> np.ndarray:
    """Symmetric 0/1 adjacency matrix (N, N) of neighbour lists, without self loops."""
    n = len(neighbors)
    a = np.zeros((n, n), dtype=np.float32)
    for i, row in enumerate(neighbors):
        for j in row:
            if j != i:
                a[i, j] = a[j, i] = 1.0
    return a


def normalized_adjacency(neighbors: Sequence[Sequence[int]]) -> np.ndarray:
    """GCN propagation matrix D^-1/2 (A + I) D^-1/2 (N, N) (Kipf & Welling 2017), float32.

    An isolated cell gets a row that is the unit vector on itself.
    """
    a = adjacency_matrix(neighbors) + np.eye(len(neighbors), dtype=np.float32)
    d = 1.0 / np.sqrt(a.sum(axis=1))
    return (d[:, None] * a * d[None, :]).astype(np.float32)


def permute_neighbors(neighbors: Sequence[Sequence[int]], perm: Sequence[int]) -> list[list[int]]:
    """Neighbour lists after reordering the cells so that new cell i is old cell ``perm[i]``."""
    inv = np.argsort(np.asarray(perm))
    return [sorted(int(inv[j]) for j in neighbors[p]) for p in perm]
