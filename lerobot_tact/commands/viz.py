"""``lerobot-tact viz``: a rerun recording (.rrd) of a dataset episode or of a live rollout, skin included.

``lerobot-dataset-viz`` shows a dataset's cameras, state and action, but the tactile vector only as 326 flat
scalar plots. This command writes what it needs to read the skin, in rerun (LeRobot's viewer):

* ``camera/head``: the head camera;
* ``state/<joint>`` and ``action/<name>``: one scalar plot per dimension, named as in the dataset;
* ``skin/touch`` and ``skin/proximity``: the skin cells as 3-D points on the robot's body, coloured by touch
  and by proximity (the proximity points sit ``PROXIMITY_OFFSET`` out along each cell's normal, so both
  show at once; each point also carries its raw value as the ``value`` component);
  ``skin/patch_touch/<patch>`` is the largest touch of each patch. In a rollout the cells are where the
  env's skin is (``Skin.cell_frames``); in a dataset episode, on the robot in its stand pose with the arm
  joints of each frame's state (the layout stored with the dataset, or the env's when the dataset has none);
* ``attention/<group>`` (TACT rollouts): the attention of the joint-position token over the token groups
  (``TACTPolicy.get_attention_weights``), and ``attention/image_tokens``: its attention over the image tokens
  as a heat map of the camera's feature grid.

Timelines: ``frame`` (index) and ``time`` (seconds). Open the file with ``rerun <file>.rrd``::

    lerobot-tact viz --repo-id=local/kaleido_box_reorient --episode=0 --output=episode0.rrd
    lerobot-tact viz --policy-path=outputs/train/tact/checkpoints/last/pretrained_model --output=rollout.rrd
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import pathlib
from typing import Any

import numpy as np

PROXIMITY_OFFSET = 0.02
"""The proximity points sit this far out along each cell's normal from the touch points [m]."""

TOUCH_COLORMAP = "inferno"
PROXIMITY_COLORMAP = "viridis"
"""Matplotlib colour maps of the touch (0 .. touch scale) and proximity (0 .. 1) values."""

APPLICATION_ID = "lerobot_tact_viz"
"""Rerun application id of the recordings."""


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Add the ``viz`` subcommand."""
    p = subparsers.add_parser(
        "viz",
        help="write a rerun recording (.rrd) of a dataset episode or a policy rollout, with the skin in 3-D",
        description=__doc__.split("\n\n")[0],
    )
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--repo-id", help="dataset repo id, e.g. local/kaleido_box_reorient")
    src.add_argument("--policy-path", help="checkpoint folder (pretrained_model) to roll out in the env")
    p.add_argument("--root", default=None, help="dataset folder (default: $HF_LEROBOT_HOME/<repo-id>)")
    p.add_argument("--episode", type=int, default=0, help="dataset episode index (default: 0)")
    p.add_argument("--task", default="reorient", help="rollout task: reorient, lift, carry or bag_hug")
    p.add_argument("--seed", type=int, default=0, help="rollout env seed")
    p.add_argument("--steps", type=int, default=100, help="rollout length limit [env steps]")
    p.add_argument("--device", default="cpu", help="torch device of the policy (rollout)")
    p.add_argument(
        "--touch-max",
        type=float,
        default=None,
        help="touch value drawn at full colour (default: the dataset's, or the checkpoint's, largest touch)",
    )
    p.add_argument("--output", required=True, help="the .rrd file to write")
    return p


def run(args) -> int:
    """Write the recording and print where it is."""
    if args.repo_id is not None:
        out = record_dataset_episode(args.repo_id, args.output, args.root, args.episode, args.touch_max)
    else:
        out = record_rollout(
            args.policy_path, args.output, args.task, args.seed, args.steps, args.device, args.touch_max
        )
    print(f"rerun recording written to {out} (open it with: rerun {out})")
    return 0


# ---------------------------------------------------------------------------------------------- the skin


@dataclasses.dataclass(frozen=True)
class SkinInfo:
    """What drawing the skin needs from a layout.

    Attributes:
        patch_names: (P,) patch names.
        patch_ids: (N,) patch index of each cell.
        radius: point radius [m]: half the median distance between neighbouring cells.
    """

    patch_names: tuple[str, ...]
    patch_ids: np.ndarray
    radius: float

    @property
    def n_cells(self) -> int:
        """Number of cells N."""
        return len(self.patch_ids)

    @classmethod
    def from_layout(cls, patch_names, patch_ids, neighbors, positions) -> SkinInfo:
        """From a layout's patches, neighbour lists and body-frame cell positions (N, 3) [m]."""
        pos = np.asarray(positions, dtype=np.float64)
        gaps = [np.linalg.norm(pos[i] - pos[j]) for i, row in enumerate(neighbors) for j in row]
        radius = 0.5 * float(np.median(gaps)) if gaps else 0.01
        return cls(tuple(patch_names), np.asarray(patch_ids, dtype=np.int64), radius)


def _colors(values: np.ndarray, vmax: float, cmap: str) -> np.ndarray:
    from matplotlib import colormaps

    x = np.clip(np.asarray(values, dtype=np.float64) / max(vmax, 1e-12), 0.0, 1.0)
    return (colormaps[cmap](x)[:, :3] * 255).astype(np.uint8)


class SkinLogger:
    """Logs one frame of the skin (cells in 3-D coloured by touch and proximity, per-patch touch).

    Args:
        skin: the layout's drawing data.
        touch_max: touch value drawn at full colour (in the tactile vector's unit).
    """

    def __init__(self, skin: SkinInfo, touch_max: float):
        if not touch_max > 0:
            from lerobot_tact.errors import TactError

            raise TactError(f"touch_max must be > 0 (the touch value drawn at full colour), got {touch_max}")
        self.skin = skin
        self.touch_max = float(touch_max)

    def split(self, tactile: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        """(C*N,) tactile vector -> touch (N,) and proximity (N,) (None for touch-only data)."""
        from lerobot_tact.errors import TactError

        tactile = np.asarray(tactile, dtype=np.float64).reshape(-1)
        n = self.skin.n_cells
        if tactile.size not in (n, 2 * n):
            raise TactError(
                f"tactile vector of {tactile.size} values for a skin of {n} cells (expected {n} or {2 * n})"
            )
        return tactile[:n], (tactile[n:] if tactile.size == 2 * n else None)

    def log(self, rec, positions: np.ndarray, normals: np.ndarray, tactile: np.ndarray) -> None:
        """Log the cells at world ``positions`` (N, 3) [m] with outward ``normals`` (N, 3)."""
        import rerun as rr

        touch, prox = self.split(tactile)
        rec.log(
            "skin/touch",
            rr.Points3D(
                positions, colors=_colors(touch, self.touch_max, TOUCH_COLORMAP), radii=self.skin.radius
            ),
            rr.AnyValues(value=touch),
        )
        if prox is not None:
            rec.log(
                "skin/proximity",
                rr.Points3D(
                    positions + PROXIMITY_OFFSET * normals,
                    colors=_colors(prox, 1.0, PROXIMITY_COLORMAP),
                    radii=0.5 * self.skin.radius,
                ),
                rr.AnyValues(value=prox),
            )
        for p, name in enumerate(self.skin.patch_names):
            cells = self.skin.patch_ids == p
            if cells.any():
                rec.log(f"skin/patch_touch/{name}", rr.Scalars(float(touch[cells].max())))


class RestPoseSkin:
    """Cell frames of a dataset's skin on the robot in its stand pose, arm joints set from the state.

    A dataset stores no link poses; the robot-only model in its ``stand`` keyframe, with the 14 arm joints of
    each frame's state (``lerobot_tact.features``: left 7, right 7), places the cells on the arms as recorded.

    Args:
        bodies: (N,) body name of each cell.
        positions: (N, 3) cell centres in their body frame [m].
        normals: (N, 3) outward unit normals in their body frame.
    """

    def __init__(self, bodies, positions, normals):
        import mujoco

        from lerobot_tact.envs import names
        from lerobot_tact.envs.scene import robot_only_model

        self._mj = mujoco
        self.model = robot_only_model()
        self.data = mujoco.MjData(self.model)
        self._rest = self.model.key_qpos[0].copy()
        self._arm_qadr = np.array([self.model.jnt_qposadr[self.model.joint(j).id] for j in names.ARM_JOINTS])
        self._body_ids = np.array([self.model.body(b).id for b in bodies])
        self._pos = np.asarray(positions, dtype=np.float64)
        self._nrm = np.asarray(normals, dtype=np.float64)

    def cell_frames(self, state: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        """World positions (N, 3) and normals (N, 3) with the arm joints of ``state`` (rest pose if None)."""
        d = self.data
        d.qpos[:] = self._rest
        n_arm = len(self._arm_qadr)
        if state is not None and len(state) >= n_arm:
            d.qpos[self._arm_qadr] = np.asarray(state[:n_arm], dtype=np.float64)
        self._mj.mj_kinematics(self.model, d)
        xmat = d.xmat[self._body_ids].reshape(-1, 3, 3)
        pos = d.xpos[self._body_ids] + np.einsum("nij,nj->ni", xmat, self._pos)
        return pos, np.einsum("nij,nj->ni", xmat, self._nrm)


def _dataset_skin(root: pathlib.Path, n_tactile: int) -> tuple[SkinInfo, RestPoseSkin]:
    """The dataset's stored layout when it names the cells' bodies, else the env's (same cell count)."""
    from lerobot_tact.envs.skin_layout import default_skin_layout
    from lerobot_tact.errors import TactError

    path = root / "meta" / "skin_layout.json"
    stored = json.loads(path.read_text()) if path.is_file() else {}
    if "bodies" in stored:
        lay = stored
    else:
        env = default_skin_layout()
        lay = {
            "patch_names": env.patch_names,
            "patch_ids": env.patch_ids,
            "neighbors": env.neighbors,
            "positions": env.positions,
            "normals": env.normals,
            "bodies": env.bodies,
        }
    n = len(lay["patch_ids"])
    if n_tactile not in (n, 2 * n):
        raise TactError(
            f"the dataset's tactile vector has {n_tactile} values but the skin layout "
            f"({path if 'bodies' in stored else 'the env default'}) has {n} cells"
        )
    info = SkinInfo.from_layout(lay["patch_names"], lay["patch_ids"], lay["neighbors"], lay["positions"])
    return info, RestPoseSkin(lay["bodies"], lay["positions"], lay["normals"])


def _touch_scale(stats: dict | None, key: str, n_cells: int) -> float | None:
    """Largest touch in a statistics dict (``max`` of the touch block), or None if unknown or 0."""
    entry = (stats or {}).get(key) or {}
    if "max" not in entry:
        return None
    top = float(np.max(np.asarray(entry["max"], dtype=np.float64).reshape(-1)[:n_cells]))
    return top if top > 0 else None


# ------------------------------------------------------------------------------------------- the frames


def _image_hwc(img) -> np.ndarray:
    """A camera frame as (H, W, 3) uint8: from (C, H, W) / (1, C, H, W) float [0, 1] or (H, W, 3) uint8."""
    a = np.asarray(img.detach().cpu() if hasattr(img, "detach") else img)
    if a.ndim == 4:
        a = a[0]
    if a.shape[0] in (1, 3) and a.shape[-1] not in (1, 3):
        a = np.moveaxis(a, 0, -1)
    if a.dtype != np.uint8:
        a = (np.clip(a, 0.0, 1.0) * 255).round().astype(np.uint8)
    return a


def _log_vector(rec, prefix: str, values, names: list[str] | None) -> None:
    import rerun as rr

    v = np.asarray(values.detach().cpu() if hasattr(values, "detach") else values, dtype=np.float64)
    v = v.reshape(-1)
    names = names if names is not None and len(names) == v.size else [str(i) for i in range(v.size)]
    for name, x in zip(names, v, strict=True):
        rec.log(f"{prefix}/{name}", rr.Scalars(float(x)))


def _feature_names(features: dict, key: str) -> list[str] | None:
    names = (features.get(key) or {}).get("names")
    if isinstance(names, dict):  # {"motors": [...]} in some datasets
        names = next(iter(names.values()), None)
    return list(names) if isinstance(names, (list, tuple)) else None


def _recording(output: str | pathlib.Path, recording_id: str):
    """A recording stream saving to ``output``; the id names the source, so a rerun of it is the same."""
    import rerun as rr

    out = pathlib.Path(output)
    out.parent.mkdir(parents=True, exist_ok=True)
    rec = rr.RecordingStream(APPLICATION_ID, recording_id=recording_id)
    rec.save(out)
    rec.log("skin", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    return rec, out


def _set_time(rec, frame: int, fps: float) -> None:
    rec.set_time("frame", sequence=frame)
    rec.set_time("time", duration=frame / fps)


def _close(rec) -> None:
    rec.flush()
    rec.disconnect()


def record_dataset_episode(
    repo_id: str,
    output: str | pathlib.Path,
    root: str | pathlib.Path | None = None,
    episode: int = 0,
    touch_max: float | None = None,
) -> pathlib.Path:
    """Write a rerun recording of one dataset episode (camera, state, action, skin) and return its path.

    Args:
        repo_id: dataset repo id.
        output: the .rrd file to write.
        root: dataset folder (default: LeRobot's for ``repo_id``).
        episode: episode index.
        touch_max: touch drawn at full colour (default: the dataset's largest touch).

    Raises:
        TactError: if the episode does not exist or the dataset has no tactile vector.
    """
    from lerobot.datasets.lerobot_dataset import LeRobotDataset, LeRobotDatasetMetadata

    from lerobot_tact import features as ft
    from lerobot_tact.errors import TactError

    meta = LeRobotDatasetMetadata(repo_id, root=root)
    if not 0 <= episode < meta.total_episodes:
        raise TactError(f"episode {episode} not in {repo_id!r}: it has episodes 0..{meta.total_episodes - 1}")
    if ft.OBS_TACTILE not in meta.features:
        raise TactError(
            f"dataset {repo_id!r} has no {ft.OBS_TACTILE!r} feature; found {sorted(meta.features)}"
        )
    n_tactile = int(np.prod(meta.features[ft.OBS_TACTILE]["shape"]))
    skin, kinematics = _dataset_skin(pathlib.Path(meta.root), n_tactile)
    if touch_max is None:
        touch_max = _touch_scale(meta.stats, ft.OBS_TACTILE, skin.n_cells) or 1.0
    skin_logger = SkinLogger(skin, touch_max)
    state_names = _feature_names(meta.features, ft.OBS_STATE)
    action_names = _feature_names(meta.features, ft.ACTION)
    cameras = list(meta.camera_keys)

    ds = LeRobotDataset(repo_id, root=root, episodes=[episode])
    rec, out = _recording(output, f"dataset:{repo_id}:episode_{episode}")
    frame = 0
    for i in range(len(ds)):
        item = ds[i]
        if int(item["episode_index"]) != episode:
            continue
        _set_time(rec, frame, meta.fps)
        _log_frame(rec, item, cameras, state_names, action_names, skin_logger, kinematics)
        frame += 1
    _close(rec)
    return out


def _log_frame(rec, item: dict, cameras, state_names, action_names, skin_logger, kinematics) -> None:
    import rerun as rr

    from lerobot_tact import features as ft

    for cam in cameras:
        if cam in item:
            rec.log(f"camera/{cam.removeprefix('observation.images.')}", rr.Image(_image_hwc(item[cam])))
    state = None
    if ft.OBS_STATE in item:
        state = np.asarray(item[ft.OBS_STATE], dtype=np.float64).reshape(-1)
        _log_vector(rec, "state", state, state_names)
    if ft.ACTION in item:
        _log_vector(rec, "action", item[ft.ACTION], action_names)
    pos, nrm = kinematics.cell_frames(state)
    skin_logger.log(rec, pos, nrm, np.asarray(item[ft.OBS_TACTILE]))


# ------------------------------------------------------------------------------------------ the rollout


class _ImageGrid:
    """Forward hook on a vision backbone keeping the (h, w) of its last feature map (the image token grid)."""

    def __init__(self):
        self.hw: tuple[int, int] | None = None

    def __call__(self, module, args, output) -> None:
        fmap = output["feature_map"] if isinstance(output, dict) else output
        self.hw = tuple(int(v) for v in fmap.shape[-2:])


def _log_attention(rec, policy, grid: _ImageGrid, image_hw: tuple[int, int] | None) -> None:
    """The joint-position token's attention: per token group, and over the first camera's image tokens."""
    import rerun as rr

    for group, w in policy.get_attention_weights().items():
        rec.log(f"attention/{group}", rr.Scalars(float(w)))
    attn, groups = policy.model.last_attention, policy.model.token_groups
    if attn is None or "image" not in groups or grid.hw is None:
        return
    h, w = grid.hw
    row = attn[0, groups["state"].start, groups["image"]].detach().cpu().numpy()
    if row.size < h * w:
        return
    heat = row[: h * w].reshape(h, w)
    img = _colors(heat.reshape(-1), float(heat.max()), TOUCH_COLORMAP).reshape(h, w, 3)
    if image_hw is not None:  # nearest-neighbour upsampling to the camera's size
        H, W = image_hw
        img = img[np.arange(H) * h // H][:, np.arange(W) * w // W]
    rec.log("attention/image_tokens", rr.Image(img))


def record_rollout(
    policy_path: str | pathlib.Path,
    output: str | pathlib.Path,
    task: str = "reorient",
    seed: int = 0,
    steps: int = 100,
    device: str = "cpu",
    touch_max: float | None = None,
) -> pathlib.Path:
    """Roll a checkpoint out in the box env and write a rerun recording of it; returns its path.

    The episode runs through :func:`lerobot_tact.evaluation.run_trial` (``lerobot-eval``'s per-step pipeline);
    each frame is logged when the policy's preprocessor receives its observation, the action and (TACT) the
    attention when the postprocessor returns the action.

    Args:
        policy_path: checkpoint folder.
        output: the .rrd file to write.
        task: ``reorient``, ``lift``, ``carry`` or ``bag_hug``.
        seed: env reset seed.
        steps: episode length limit [env steps].
        device: torch device of the policy.
        touch_max: touch drawn at full colour (default: the checkpoint's tactile statistics' largest touch,
            else the observation space's bound).

    Raises:
        TactError: for an unknown task or a bad checkpoint folder.
    """
    from lerobot_tact import features as ft
    from lerobot_tact.envs.registration import TASK_GYM_IDS
    from lerobot_tact.errors import TactError
    from lerobot_tact.evaluation import load_policy, make_env, run_trial

    if task not in TASK_GYM_IDS:
        raise TactError(f"unknown task {task!r}; valid: {', '.join(TASK_GYM_IDS)}")
    if steps < 1:
        raise TactError(f"steps must be >= 1, got {steps}")
    loaded = load_policy(policy_path, device=device)
    env = make_env(TASK_GYM_IDS[task], max_episode_steps=steps)
    base = env.unwrapped
    layout = base.layout
    skin = SkinInfo.from_layout(layout.patch_names, layout.patch_ids, layout.neighbors, layout.positions)
    tactile_space = base.observation_space[ft.ENV_TACTILE_KEY]
    if touch_max is None:
        touch_max = _touch_scale(_pipeline_stats(loaded.preprocessor), ft.OBS_TACTILE, skin.n_cells) or float(
            np.max(tactile_space.high[: skin.n_cells])
        )
    skin_logger = SkinLogger(skin, touch_max)
    policy = loaded.policy
    grid = _ImageGrid()
    backbone = getattr(getattr(policy, "model", None), "backbone", None)
    hook = backbone.register_forward_hook(grid) if backbone is not None else None
    with_attention = hasattr(policy, "get_attention_weights")
    fps = float(base.metadata.get("render_fps", 10))
    rec, out = _recording(output, f"rollout:{pathlib.Path(policy_path).resolve()}:{task}:seed_{seed}")
    frame = {"i": 0, "image_hw": None}

    def preprocess(batch: dict) -> dict:
        _set_time(rec, frame["i"], fps)
        image = batch.get(ft.OBS_IMAGE_HEAD)
        if image is not None:
            frame["image_hw"] = tuple(image.shape[-2:])
        pos, nrm = base.skin.cell_frames(base.data)
        _log_frame(
            rec, _first(batch), [ft.OBS_IMAGE_HEAD], list(ft.STATE_NAMES), None, skin_logger, _Fixed(pos, nrm)
        )
        return loaded.preprocessor(batch)

    def postprocess(action):
        action = loaded.postprocessor(action)
        _log_vector(rec, "action", action[0], list(ft.ACTION_NAMES))
        if with_attention:
            _log_attention(rec, policy, grid, frame["image_hw"])
        frame["i"] += 1
        return action

    try:
        result = run_trial(
            env, dataclasses.replace(loaded, preprocessor=preprocess, postprocessor=postprocess), seed
        )
    finally:
        if hook is not None:
            hook.remove()
        env.close()
        _close(rec)
    rec_props = {k: result[k] for k in ("success", "steps", "failure_reason") if k in result}
    print(f"rollout: {json.dumps(rec_props)}")
    return out


class _Fixed:
    """Cell frames already known (a rollout reads them from the env)."""

    def __init__(self, pos: np.ndarray, nrm: np.ndarray):
        self._frames = (pos, nrm)

    def cell_frames(self, state) -> tuple[np.ndarray, np.ndarray]:
        """The stored world positions and normals."""
        return self._frames


def _first(batch: dict) -> dict[str, Any]:
    """The first element of each batched tensor (the rollout runs one env)."""
    return {k: (v[0] if hasattr(v, "shape") and len(v.shape) > 0 else v) for k, v in batch.items()}


def _pipeline_stats(pipeline) -> dict:
    """Statistics held by a processor pipeline's normalisation steps, merged by key."""
    stats: dict = {}
    for step in getattr(pipeline, "steps", []):
        stats.update(getattr(step, "stats", None) or {})
    return stats
