"""How much of the e-skin a recording or a rollout uses, and how much contact the skin misses.

Two reports:

* :func:`dataset_skin_stats`: for a recorded LeRobotDataset, per patch, the fraction of frames with touch, the
  active cells per frame (mean, max) and the distinct cells that were ever active (touch at or above a
  threshold, by default ``skin.TOUCH_CONTACT_THRESHOLD``).
* :func:`rollout_skin_stats`: for live rollouts of a scripted operator, per skin-bearing link, the share of
  the frames in which the link pressed the box with >= ``min_force`` (MuJoCo's contact normal forces,
  wherever on the link) but none of its cells read touch; while the lifted box is held, the active cells of
  each forearm in contact; and the frames in which a skinned link pushed the box without any touch on it.

A frame is one env step (the observation the policy sees); the link forces are read from the same physics
state as that observation's touch.
"""

from __future__ import annotations

import dataclasses
import inspect
import json
import math
import pathlib

import numpy as np

from lerobot_tact.errors import TactError

SKIN_LINKS = ("torso", "l_upper_arm", "l_forearm", "l_wrist", "r_upper_arm", "r_forearm", "r_wrist")
"""The skin-bearing links (MuJoCo bodies), in report order."""

LIFT_HOLD_HEIGHT = 0.05
"""The lifted box is held once its centre is this far above where it started [m]."""


def _layout_arrays(root: pathlib.Path | None) -> tuple[list[str], np.ndarray]:
    """Patch names and (N,) patch ids: from ``meta/skin_layout.json`` when the dataset has one."""
    path = None if root is None else pathlib.Path(root) / "meta" / "skin_layout.json"
    if path is not None and path.is_file():
        d = json.loads(path.read_text())
        names, ids = list(d["patch_names"]), np.asarray(d["patch_ids"], dtype=int)
    else:
        from lerobot_tact.envs.skin_layout import default_skin_layout

        layout = default_skin_layout()
        names, ids = list(layout.patch_names), layout.patch_ids
    return names, ids


def touch_stats(touch: np.ndarray, patch_names: list[str], patch_ids: np.ndarray, threshold: float) -> dict:
    """Per-patch statistics of a (T, N) touch array (see :func:`dataset_skin_stats`)."""
    touch = np.asarray(touch, dtype=float)
    if touch.ndim != 2 or touch.shape[1] != len(patch_ids):
        raise TactError(f"touch must be (frames, {len(patch_ids)}); got {touch.shape}")
    if not (math.isfinite(threshold) and threshold > 0):
        raise TactError(f"threshold must be a finite number > 0, got {threshold}")
    active = touch >= threshold
    out = {}
    for p, name in enumerate(patch_names):
        cells = np.flatnonzero(patch_ids == p)
        per_frame = active[:, cells].sum(axis=1)
        out[name] = {
            "cells": int(len(cells)),
            "touch_frames": float(np.mean(per_frame > 0)) if len(touch) else 0.0,
            "active_mean": float(per_frame.mean()) if len(touch) else 0.0,
            "active_max": int(per_frame.max()) if len(touch) else 0,
            "distinct_cells": int(active[:, cells].any(axis=0).sum()),
        }
    out["all"] = {
        "cells": int(len(patch_ids)),
        "touch_frames": float(np.mean(active.any(axis=1))) if len(touch) else 0.0,
        "active_mean": float(active.sum(axis=1).mean()) if len(touch) else 0.0,
        "active_max": int(active.sum(axis=1).max()) if len(touch) else 0,
        "distinct_cells": int(active.any(axis=0).sum()),
        "constant_dims": int(np.sum(np.ptp(touch, axis=0) == 0)) if len(touch) else int(touch.shape[1]),
    }
    return out


def dataset_skin_stats(repo_id: str, root: str | None = None, threshold: float | None = None) -> dict:
    """Per-patch touch statistics of a recorded LeRobotDataset.

    Args:
        repo_id: dataset repo id.
        root: dataset folder (default: LeRobot's ``$HF_LEROBOT_HOME/<repo_id>``).
        threshold: a cell is active at or above this touch [the dataset's touch unit; default
            ``skin.TOUCH_CONTACT_THRESHOLD`` kPa].

    Returns:
        ``{"frames": T, "episodes": E, "patches": {patch: {cells, touch_frames, active_mean, active_max,
        distinct_cells}, ..., "all": {..., constant_dims}}}``; ``touch_frames`` is the fraction of frames
        with at least one active cell on the patch.
    """
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from lerobot_tact.envs.skin import TOUCH_CONTACT_THRESHOLD
    from lerobot_tact.features import OBS_TACTILE

    ds = LeRobotDataset(repo_id, root=root)
    table = ds.hf_dataset.with_format("numpy")
    if OBS_TACTILE not in table.column_names:
        raise TactError(
            f"dataset {repo_id!r} has no {OBS_TACTILE!r}; columns: {', '.join(table.column_names)}"
        )
    tactile = np.stack(table[OBS_TACTILE]).astype(float)
    names, ids = _layout_arrays(ds.root)
    if tactile.shape[1] not in (len(ids), 2 * len(ids)):
        raise TactError(
            f"{OBS_TACTILE!r} has {tactile.shape[1]} values; the skin layout has {len(ids)} cells "
            f"(valid: {len(ids)} touch or {2 * len(ids)} touch + proximity)"
        )
    touch = tactile[:, : len(ids)]
    stats = touch_stats(touch, names, ids, TOUCH_CONTACT_THRESHOLD if threshold is None else threshold)
    episodes = int(len(np.unique(table["episode_index"]))) if "episode_index" in table.column_names else 1
    if tactile.shape[1] > len(ids):
        stats["all"]["constant_dims_touch_proximity"] = int(np.sum(np.ptp(tactile, axis=0) == 0))
    return {"frames": int(len(touch)), "episodes": episodes, "patches": stats}


def _object_contacts(data, box_geom):
    """Each contact of the object's geoms (an id, or ids) with another geom: (contact index, that geom)."""
    objects = {int(g) for g in np.atleast_1d(box_geom)}
    for i in range(data.ncon):
        g1, g2 = (int(g) for g in data.contact.geom[i])
        if g1 in objects or g2 in objects:
            yield i, g2 if g1 in objects else g1


def link_box_forces(model, data, box_geom, link_ids: dict[str, int]) -> dict[str, float]:
    """Sum of the object's contact normal forces on each link [N] (anywhere on the link's geoms).

    ``box_geom``: the object's geom id, or its geom ids (the bag's lobes).
    """
    import mujoco

    out = dict.fromkeys(link_ids, 0.0)
    body_to_link = {b: name for name, b in link_ids.items()}
    f6 = np.zeros(6)
    for i, other in _object_contacts(data, box_geom):
        link = body_to_link.get(int(model.geom_bodyid[other]))
        if link is None:
            continue
        mujoco.mj_contactForce(model, data, i, f6)
        out[link] += max(float(f6[0]), 0.0)
    return out


def link_box_contacts(model, data, box_geom, link_id: int) -> list[tuple[float, np.ndarray]]:
    """The object's contacts on one link: (normal force [N], contact point in the link's body frame [m]).

    ``box_geom``: as in :func:`link_box_forces`.
    """
    import mujoco

    out = []
    f6 = np.zeros(6)
    rot, origin = data.xmat[link_id].reshape(3, 3), data.xpos[link_id]
    for i, other in _object_contacts(data, box_geom):
        if int(model.geom_bodyid[other]) != link_id:
            continue
        mujoco.mj_contactForce(model, data, i, f6)
        if f6[0] > 0.0:
            out.append((float(f6[0]), rot.T @ (data.contact.pos[i] - origin)))
    return out


@dataclasses.dataclass
class _LinkTally:
    frames: int = 0
    missed: int = 0
    missed_forces: list = dataclasses.field(default_factory=list)
    missed_points: list = dataclasses.field(default_factory=list)
    contact_force: float = 0.0
    felt_force: float = 0.0


def rollout_skin_stats(
    task: str,
    positions: tuple[float, ...],
    seeds: tuple[int, ...] = (0,),
    box_widths: tuple[float | None, ...] = (None,),
    max_steps: int = 150,
    min_force: float = 1.0,
    threshold: float | None = None,
    env_kwargs: dict | None = None,
    operator_factory=None,
    log_missed: bool = False,
) -> dict:
    """Skin coverage of the box contacts in rollouts of the scripted operators.

    Args:
        task: ``reorient`` (``ReorientOperator``), ``lift`` (``LiftOperator``) or ``bag_hug``
            (``BagHugOperator``: the object is the bag's lobes).
        positions: box positions p [m].
        seeds: operator seeds per position (episode seed ``10_000 + seed``, as in ``operator_sweep.py``).
        box_widths: lift box widths [m] (None: the env's default).
        max_steps: episode cap [env steps].
        min_force: a link presses the box in a frame when the box's normal force on it is >= this [N].
        threshold: a cell is active at or above this touch [kPa] (default ``skin.TOUCH_CONTACT_THRESHOLD``).
        env_kwargs: extra ``gym.make`` arguments.
        operator_factory: ``(env, rng) -> operator`` (default: the task's operator class); the operator's
            ``act(t, obs)`` is given the last observation when it takes one.
        log_missed: also list, per link, every missed frame's force and MuJoCo contact points in the link's
            body frame (where on the link the skin does not feel the box).

    Returns:
        ``links``: per link, ``frames`` (frames it pressed the box), ``missed`` (of those, frames without an
        active cell on it), ``missed_share``, ``missed_force_max`` [N], ``felt_share`` (in those frames, the
        share of the normal force of the link's object contacts that its cells carry; the rest presses its
        bare surface); ``missed_share`` over all links;
        ``hold`` (lift): per forearm, the active cells per held frame in contact (``mean``, ``min``, share
        ``>= 4``); ``push``: frames in which a skinned link pressed the box, and of those without any active
        cell; ``episodes`` and their ``successes``; with ``log_missed``, per link ``missed_contacts``: one
        ``{"force", "points": [[x, y, z, force], ...]}`` per missed frame (link frame [m], [N]).
    """
    import gymnasium as gym

    import lerobot_tact  # noqa: F401  (gym ids)
    from lerobot_tact.envs.registration import TASK_GYM_IDS
    from lerobot_tact.envs.skin import TOUCH_CONTACT_THRESHOLD
    from lerobot_tact.envs.tasks import object_geoms
    from lerobot_tact.teleop.scripted import BagHugOperator, LiftOperator, ReorientOperator

    operators = {"reorient": ReorientOperator, "lift": LiftOperator, "bag_hug": BagHugOperator}
    if task not in operators:
        raise TactError(f"unknown task {task!r}; valid: {', '.join(operators)}")
    for name, values in (("positions", positions), ("seeds", seeds), ("box_widths", box_widths)):
        if len(values) == 0:
            raise TactError(f"{name} is empty; valid: at least one value")
    if not (isinstance(max_steps, int) and max_steps >= 1):
        raise TactError(f"max_steps = {max_steps!r}; valid: an integer >= 1 [env steps]")
    if not (math.isfinite(min_force) and min_force > 0):
        raise TactError(f"min_force = {min_force!r}; valid: a finite number > 0 [N]")
    thr = TOUCH_CONTACT_THRESHOLD if threshold is None else float(threshold)
    if not (math.isfinite(thr) and thr > 0):
        raise TactError(f"threshold = {threshold!r}; valid: a finite number > 0 [kPa]")
    factory = operators[task] if operator_factory is None else operator_factory
    env = gym.make(f"lerobot_tact/{TASK_GYM_IDS[task]}", max_episode_steps=max_steps, **(env_kwargs or {}))
    base = env.unwrapped
    tallies = {name: _LinkTally() for name in SKIN_LINKS}
    hold = {s: [] for s in ("l_forearm", "r_forearm")}
    push_frames = push_missed = episodes = successes = 0
    for width in box_widths:
        for p in positions:
            for s in seeds:
                options = {"box_position": p} | ({"box_width": width} if width is not None else {})
                obs, info = env.reset(seed=10_000 + s, options=options)
                op = factory(base, np.random.default_rng(10_000 + s))
                op.reset()
                takes_obs = len(inspect.signature(op.act).parameters) >= 2
                model = base.model
                layout = base.layout
                box_geom = object_geoms(model)
                link_ids = {name: model.body(name).id for name in SKIN_LINKS}
                link_cells = {n: np.flatnonzero(np.asarray(layout.bodies) == n) for n in SKIN_LINKS}
                z0 = float(base.data.body("box").xpos[2]) if task == "lift" else 0.0
                for k in range(max_steps):
                    action = op.act(k * 0.1, obs) if takes_obs else op.act(k * 0.1)
                    obs, _, term, trunc, info = env.step(action)
                    touch = np.asarray(obs["tactile"][: layout.n_cells], dtype=float)
                    forces = link_box_forces(model, base.data, box_geom, link_ids)
                    pressing = [n for n, f in forces.items() if f >= min_force]
                    if pressing:
                        cell_forces = base.skin.cell_forces(base.data)
                        link_contact = dict.fromkeys(link_ids.values(), 0.0)
                        for (body, _), f in base.skin.felt_contacts(base.data).items():
                            link_contact[body] = link_contact.get(body, 0.0) + f
                    for n in pressing:
                        t = tallies[n]
                        t.frames += 1
                        t.contact_force += link_contact[link_ids[n]]
                        t.felt_force += float(cell_forces[link_cells[n]].sum())
                        if touch[link_cells[n]].max() < thr:
                            t.missed += 1
                            t.missed_forces.append(forces[n])
                            if log_missed:
                                pts = link_box_contacts(model, base.data, box_geom, link_ids[n])
                                t.missed_points.append(
                                    {
                                        "force": round(forces[n], 3),
                                        "points": [[*np.round(x, 4).tolist(), round(f, 3)] for f, x in pts],
                                    }
                                )
                    if pressing:
                        push_frames += 1
                        push_missed += int(touch.max() < thr)
                    if task == "lift" and base.data.body("box").xpos[2] - z0 >= LIFT_HOLD_HEIGHT:
                        for n in hold:
                            if forces[n] >= min_force:
                                hold[n].append(int(np.sum(touch[link_cells[n]] >= thr)))
                    if term or trunc:
                        break
                episodes += 1
                successes += int(bool(info.get("is_success", False)))
    env.close()
    links = {
        n: {
            "frames": t.frames,
            "missed": t.missed,
            "missed_share": t.missed / t.frames if t.frames else 0.0,
            "missed_force_max": max(t.missed_forces, default=0.0),
            "felt_share": t.felt_force / t.contact_force if t.contact_force > 0 else 0.0,
        }
        | ({"missed_contacts": t.missed_points} if log_missed else {})
        for n, t in tallies.items()
    }
    total = sum(t.frames for t in tallies.values())
    out = {
        "episodes": episodes,
        "successes": successes,
        "links": links,
        "missed_share": sum(t.missed for t in tallies.values()) / total if total else 0.0,
        "push": {"frames": push_frames, "without_touch": push_missed},
    }
    if task == "lift":
        out["hold"] = {
            n: {
                "frames": len(v),
                "active_mean": float(np.mean(v)) if v else 0.0,
                "active_min": int(min(v)) if v else 0,
                "share_ge_4": float(np.mean(np.asarray(v) >= 4)) if v else 0.0,
            }
            for n, v in hold.items()
        }
    return out


def format_patch_table(stats: dict) -> str:
    """The per-patch report of :func:`dataset_skin_stats` as text lines."""
    lines = [
        f"{'patch':16s} {'cells':>5s} {'touch frames':>12s} {'active mean':>11s} {'max':>4s} {'distinct':>8s}"
    ]
    for name, s in stats["patches"].items():
        lines.append(
            f"{name:16s} {s['cells']:5d} {100 * s['touch_frames']:11.1f}% {s['active_mean']:11.2f} "
            f"{s['active_max']:4d} {s['distinct_cells']:8d}"
        )
    return "\n".join(lines)
