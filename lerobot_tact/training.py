"""Run LeRobot's own trainer (``lerobot-train``) as a subprocess: start, resume or skip, with a log file.

Also the command line of LeRobot's own evaluator (``lerobot-eval``) on the plugin's env.
"""

from __future__ import annotations

import json
import os
import pathlib
import shutil
import subprocess
import sys

from lerobot_tact.errors import TactError


def checkpoint_dir(run_dir: str | os.PathLike) -> pathlib.Path:
    """The last checkpoint (``pretrained_model``) of a ``lerobot-train`` output folder."""
    return pathlib.Path(run_dir) / "checkpoints" / "last" / "pretrained_model"


def trained_steps(run_dir: str | os.PathLike) -> int:
    """Steps of the last checkpoint of a run (0 when there is none)."""
    step_file = checkpoint_dir(run_dir).parent / "training_state" / "training_step.json"
    return int(json.loads(step_file.read_text())["step"]) if step_file.is_file() else 0


IMAGENET_BACKBONE = "ResNet18_Weights.IMAGENET1K_V1"
"""ImageNet weights ACT (and TACT) start their ResNet18 from (``--policy.pretrained_backbone_weights``)."""


def backbone_weights_file() -> tuple[str, pathlib.Path]:
    """The download URL of ``IMAGENET_BACKBONE`` and where torchvision looks for it in this process.

    The path is ``<torch.hub.get_dir()>/checkpoints/<file>``: ``$TORCH_HOME/hub/...``, by default
    ``~/.cache/torch/hub/checkpoints/``.
    """
    import torch
    from torchvision.models import ResNet18_Weights

    url = ResNet18_Weights[IMAGENET_BACKBONE.split(".")[-1]].url
    return url, pathlib.Path(torch.hub.get_dir()) / "checkpoints" / os.path.basename(url)


def ensure_backbone_weights() -> pathlib.Path:
    """Make sure torchvision's ``IMAGENET_BACKBONE`` file is in the torch hub cache; return its path.

    ``lerobot-train`` fetches it from download.pytorch.org on first use. Offline, that fails deep inside the
    trainer's log; this check runs first and says what to do.

    Raises:
        TactError: if the file is not cached and cannot be downloaded.
    """
    import torch

    url, path = backbone_weights_file()
    if path.is_file():
        return path
    try:
        torch.hub.load_state_dict_from_url(url, progress=False, check_hash=True)
    except OSError as e:  # urllib's URLError is an OSError
        raise TactError(
            f"training from {IMAGENET_BACKBONE} needs {path.name}, which is not in the torch hub cache "
            f"({path.parent}) and could not be downloaded from {url} ({e}); run once with network access, or "
            f"copy the file there, or train from scratch (a preset with pretrained_backbone=False)"
        ) from e
    return path


def _die_with_parent() -> None:
    """In a child before ``exec``: Linux sends it SIGKILL when the process that started it dies."""
    import ctypes
    import signal

    PR_SET_PDEATHSIG = 1
    ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, int(signal.SIGKILL))


def run_logged(cmd: list[str], log: str | os.PathLike, die_with_parent: bool = False) -> None:
    """Run ``cmd`` with stdout/stderr appended to ``log`` (offline hub by default); raise on failure.

    ``die_with_parent`` (Linux): ``cmd`` is killed when this process dies, so that a worker killed by a
    cluster does not leave a trainer running on in the output folder. Elsewhere it has no effect.
    """
    env = dict(os.environ, HF_HUB_OFFLINE=os.environ.get("HF_HUB_OFFLINE", "1"))
    pre = _die_with_parent if die_with_parent and sys.platform.startswith("linux") else None
    with open(log, "a") as f:
        f.write(" ".join(cmd) + "\n")
        f.flush()
        rc = subprocess.call(cmd, stdout=f, stderr=subprocess.STDOUT, env=env, preexec_fn=pre)
    if rc != 0:
        raise TactError(f"{' '.join(cmd[:3])} failed with exit status {rc}; see {log}")


def lerobot_train(
    run_dir: str | os.PathLike,
    args: list[str],
    steps: int,
    log: str | os.PathLike,
    die_with_parent: bool = False,
) -> bool:
    """Train into ``run_dir`` with ``lerobot-train <args> --steps=<steps> --output_dir=<run_dir>``.

    A run whose last checkpoint has ``steps`` steps is skipped; one with an earlier checkpoint is resumed from
    it (``--resume=true``); a folder without any checkpoint is removed and the run starts over.
    ``die_with_parent``: see :func:`run_logged`.

    Returns:
        True if the trainer ran, False if the run was already finished.
    """
    run_dir = pathlib.Path(run_dir)
    if trained_steps(run_dir) >= steps:
        return False
    config = checkpoint_dir(run_dir) / "train_config.json"
    if config.is_file():
        cmd = [f"--config_path={config}", "--resume=true"]
    else:
        if run_dir.exists():
            shutil.rmtree(run_dir)
        cmd = [*args, f"--steps={steps}", f"--output_dir={run_dir}"]
    run_dir.parent.mkdir(parents=True, exist_ok=True)
    run_logged([sys.executable, "-m", "lerobot.scripts.lerobot_train", *cmd], log, die_with_parent)
    return True


def lerobot_eval_command(
    checkpoint: str | os.PathLike,
    output_dir: str | os.PathLike,
    *,
    n_episodes: int,
    batch_size: int,
    episode_length: int,
    device: str = "cpu",
    **env_fields,
) -> list[str]:
    """The ``lerobot-eval --env.type=kaleido_box`` command line (this interpreter, LeRobot's default seed).

    Args:
        checkpoint: a ``pretrained_model`` folder (``--policy.path``).
        output_dir: where ``lerobot-eval`` writes ``eval_info.json`` and the videos.
        n_episodes: ``--eval.n_episodes``.
        batch_size: ``--eval.batch_size`` (envs stepped together).
        episode_length: ``--env.episode_length`` [env steps].
        device: ``--policy.device``.
        **env_fields: further ``KaleidoBoxEnvConfig`` fields, each as ``--env.<name>=<value>`` (e.g.
            ``task="KaleidoBoxLift-v8"``, ``box_position=0.1``).
    """
    counts = {"n_episodes": n_episodes, "batch_size": batch_size, "episode_length": episode_length}
    for name, v in counts.items():
        if not (isinstance(v, int) and not isinstance(v, bool) and v >= 1):
            raise TactError(f"{name} = {v!r}; valid: an integer >= 1")
    if env_fields:
        import dataclasses

        from lerobot_tact.envs.kaleido_box_config import KaleidoBoxEnvConfig

        known = {f.name for f in dataclasses.fields(KaleidoBoxEnvConfig)}
        bad = sorted(set(env_fields) - known)
        if bad:
            raise TactError(f"unknown kaleido_box env fields {bad}; valid: {', '.join(sorted(known))}")
    return [
        sys.executable,
        "-m",
        "lerobot.scripts.lerobot_eval",
        f"--policy.path={checkpoint}",
        f"--policy.device={device}",
        "--env.type=kaleido_box",
        *(f"--env.{k}={v}" for k, v in env_fields.items()),
        f"--env.episode_length={episode_length}",
        f"--eval.n_episodes={n_episodes}",
        f"--eval.batch_size={batch_size}",
        f"--output_dir={output_dir}",
    ]


def build_replay(
    out: str | os.PathLike, repo_id: str, root, episodes: list[int] | None = None, seed: int = 0
) -> pathlib.Path:
    """Save the Replay baseline built from a dataset (policy and processors) to ``out``; returns ``out``."""
    from lerobot_tact.policies.replay.modeling_replay import ReplayPolicy
    from lerobot_tact.policies.replay.processor_replay import make_replay_pre_post_processors

    out = pathlib.Path(out)
    policy = ReplayPolicy.from_dataset(repo_id, root, episodes, seed=seed)
    policy.save_pretrained(out)
    for proc in make_replay_pre_post_processors(policy.config):
        proc.save_pretrained(out)
    return out
