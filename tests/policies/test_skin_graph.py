"""skin_graph: layout file, adjacency loader, GCN propagation matrix."""

from __future__ import annotations

import json

import numpy as np
import pytest

from lerobot_tact.errors import TactError
from lerobot_tact.policies.tact.skin_graph import (
    SkinLayout,
    load_skin_adjacency,
    normalized_adjacency,
    permute_neighbors,
)


def _layout(n=4, neighbors=None):
    return SkinLayout(
        n_cells=n,
        neighbors=neighbors or [[1], [0, 2], [1], []],
        positions=[[0.0, 0.0, float(i)] for i in range(n)],
        normals=[[0.0, 0.0, 1.0]] * n,
        patch_ids=[0, 0, 1, 1][:n],
        patch_names=["chest", "l_forearm"],
    )


def test_layout_round_trip_and_loader_accepts_root_meta_file_and_meta_object(tmp_path):
    path = _layout().save(tmp_path)
    assert path == tmp_path / "meta" / "skin_layout.json"
    assert set(json.loads(path.read_text())) == {
        "n_cells",
        "neighbors",
        "positions",
        "normals",
        "patch_ids",
        "patch_names",
    }
    assert SkinLayout.load(tmp_path) == _layout()
    meta = type("Meta", (), {"root": tmp_path})()
    for where in (tmp_path, tmp_path / "meta", path, str(path), meta):
        assert load_skin_adjacency(where) == [[1], [0, 2], [1], []]


def test_loader_errors(tmp_path):
    with pytest.raises(TactError, match="no skin layout at"):
        load_skin_adjacency(tmp_path)
    (tmp_path / "meta").mkdir()
    (tmp_path / "meta" / "skin_layout.json").write_text(json.dumps({"n_cells": 2}))
    with pytest.raises(TactError, match="lacks the keys"):
        load_skin_adjacency(tmp_path)
    with pytest.raises(TactError, match="n_cells=3 but 4 neighbour lists"):
        SkinLayout(3, [[], [], [], []], [[0, 0, 0]] * 3, [[0, 0, 1]] * 3, [0] * 3, ["a"])
    with pytest.raises(TactError, match=r"neighbors\[0\] holds 7"):
        _layout(neighbors=[[7], [], [], []])


def test_normalized_adjacency():
    a = normalized_adjacency([[1], [0, 2], [1], []])
    np.testing.assert_allclose(a, a.T)
    # Self loops; degrees with self loop: 2, 3, 2, 1.
    np.testing.assert_allclose(np.diag(a), [1 / 2, 1 / 3, 1 / 2, 1])
    assert a[0, 1] == pytest.approx(1 / np.sqrt(6))
    np.testing.assert_array_equal(a[3], [0, 0, 0, 1])  # isolated cell
    # One-sided neighbour lists still give an undirected edge.
    np.testing.assert_allclose(normalized_adjacency([[1], []]), normalized_adjacency([[1], [0]]))


def test_permute_neighbors():
    nb = [[1], [0, 2], [1], []]
    perm = [2, 0, 3, 1]  # new i = old perm[i]
    a = normalized_adjacency(nb)
    np.testing.assert_allclose(normalized_adjacency(permute_neighbors(nb, perm)), a[np.ix_(perm, perm)])
