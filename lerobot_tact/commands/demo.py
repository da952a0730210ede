"""``lerobot-tact demo`` (``make demo``): the whole pipeline on a small default, with LeRobot's own tools.

1. **record** a few scripted demonstrations of ``KaleidoBoxReorient-v4`` into a LeRobotDataset;
2. **train** a small TACT with ``lerobot-train --policy.type=tact``;
3. **evaluate** it with ``lerobot-eval --env.type=kaleido_box`` at a few box positions (with videos);
4. **report**: one more closed-loop rollout in this process records the skin and the attention of the
   joint-position token, and ``report.md`` collects success rates, the video, the tactile plot and the
   attention plot.

Each stage reuses what a previous run left under ``--out`` (the recording resumes, a finished training is
skipped), so a rerun after an interruption continues where it stopped.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import shutil
import sys
import time

from lerobot_tact.commands.record import _floats
from lerobot_tact.envs.registration import TASK_GYM_IDS

REPO_ID = "local/kaleido_box_reorient_demo"


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Add the ``demo`` subcommand."""
    p = subparsers.add_parser(
        "demo",
        help="record demos, train TACT with lerobot-train, evaluate with lerobot-eval, write a report",
        description=__doc__.split("\n\n")[0],
    )
    p.add_argument("--out", default="outputs/demo", help="output folder (default: outputs/demo)")
    p.add_argument("--train-positions", type=_floats, default=[-0.1, 0.0, 0.1], help="demo box positions [m]")
    p.add_argument("--episodes-per-position", type=int, default=3, help="demonstrations per position")
    p.add_argument("--steps", type=int, default=1500, help="lerobot-train steps")
    p.add_argument("--batch-size", type=int, default=8, help="lerobot-train batch size")
    p.add_argument("--size", default="cpu_small", help="TACT model size preset (cpu_small, tiny, paper)")
    p.add_argument(
        "--eval-positions", type=_floats, default=[-0.1, 0.0, 0.1], help="lerobot-eval positions [m]"
    )
    p.add_argument("--max-steps", type=int, default=120, help="evaluation episode cap [steps of 0.1 s]")
    return p


def run(args) -> int:
    """Run the four stages into ``args.out`` and print where the results are."""
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    times = {}
    t0 = time.perf_counter()
    data_root = out / "data"
    summary = _record(args, data_root)
    times["record"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    ckpt = _train(args, data_root, out / "train")
    times["train"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    evals = {p: _lerobot_eval(args, ckpt, p, out / "eval" / f"p{p:+.2f}") for p in args.eval_positions}
    times["eval"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    report = _report(args, out, ckpt, summary, evals, times)
    print(f"demo: report {report}")
    return 0


def _record(args, root: pathlib.Path) -> dict:
    from lerobot_tact.recording import read_episode_meta, record

    s = record(
        TASK_GYM_IDS["reorient"], args.train_positions, args.episodes_per_position, REPO_ID, root, seed=0
    )
    meta = read_episode_meta(root)
    print(f"demo: [record] {len(meta)} demonstrations in {root} ({s.kept} new, {s.rejected} rejected)")
    return {"episodes": len(meta), "new": s.kept, "rejected": s.rejected, "attempts": s.attempts}


def _train(args, data_root: pathlib.Path, run_dir: pathlib.Path) -> pathlib.Path:
    from lerobot_tact.training import checkpoint_dir, lerobot_train

    train_args = [
        "--policy.type=tact",
        f"--policy.size={args.size}",
        "--policy.optimizer_lr=1e-4",
        "--policy.optimizer_lr_backbone=1e-4",
        "--policy.pretrained_backbone_weights=null",
        "--policy.push_to_hub=false",
        "--policy.device=cpu",
        f"--dataset.repo_id={REPO_ID}",
        f"--dataset.root={data_root}",
        f"--batch_size={args.batch_size}",
        f"--save_freq={args.steps}",
        "--log_freq=50",
        "--num_workers=1",
        "--wandb.enable=false",
    ]
    print(f"demo: [train] lerobot-train --policy.type=tact, {args.steps} steps -> {run_dir}")
    if not lerobot_train(run_dir, train_args, args.steps, run_dir.parent / "train.log"):
        print(f"demo: [train] {run_dir} already trained, skipped")
    return checkpoint_dir(run_dir)


def _lerobot_eval(args, ckpt: pathlib.Path, p: float, out_dir: pathlib.Path) -> dict:
    from lerobot_tact.training import run_logged

    if out_dir.exists():
        shutil.rmtree(out_dir)
    cmd = [
        sys.executable,
        "-m",
        "lerobot.scripts.lerobot_eval",
        f"--policy.path={ckpt}",
        "--policy.device=cpu",
        "--env.type=kaleido_box",
        f"--env.box_position={p}",
        f"--env.episode_length={args.max_steps}",
        "--eval.n_episodes=1",
        "--eval.batch_size=1",
        f"--output_dir={out_dir}",
    ]
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    run_logged(cmd, out_dir.parent / "eval.log")
    info = json.loads((out_dir / "eval_info.json").read_text())["overall"]
    print(f"demo: [eval] lerobot-eval at p = {p:+.2f} m: success {info['pc_success']:.0f} %")
    return info


def _report(args, out: pathlib.Path, ckpt, summary: dict, evals: dict, times: dict) -> pathlib.Path:
    import numpy as np

    from lerobot_tact.envs.skin_layout import default_skin_layout
    from lerobot_tact.evaluation import load_policy, make_env, run_trial
    from lerobot_tact.features import N_CELLS
    from lerobot_tact.policies.tact.attention import plot_attention
    from lerobot_tact.skin_plot import plot_skin

    t0 = time.perf_counter()
    loaded = load_policy(ckpt)
    env = make_env(max_episode_steps=args.max_steps)
    tactile, attention = [], []

    def on_step(obs, info):
        tactile.append(np.asarray(obs["tactile"]))
        attention.append(loaded.policy.get_attention_weights())

    result = run_trial(env, loaded, seed=0, options={"box_position": 0.0}, on_step=on_step)
    env.close()
    tac = np.stack(tactile)
    k = int(np.argmax(tac[:, :N_CELLS].sum(axis=1)))
    plot_skin(
        default_skin_layout(),
        tac[k, :N_CELLS],
        tac[k, N_CELLS:],
        str(out / "tactile.png"),
        title=f"TACT rollout at p = 0, t = {0.1 * (k + 1):.1f} s (most touch)",
    )
    plot_attention(attention, out / "attention.png")
    videos = []
    for p, info in evals.items():
        for v in info.get("video_paths", []):
            dst = out / f"rollout_p{p:+.2f}.mp4"
            shutil.copyfile(v, dst)
            videos.append(dst)
    times["report"] = time.perf_counter() - t0
    n_ok = sum(info["pc_success"] / 100 * info["n_episodes"] for info in evals.values())
    n = sum(info["n_episodes"] for info in evals.values())
    lines = [
        "# lerobot_tact demo",
        "",
        f"- Demonstrations: {summary['episodes']} scripted reorientation demos at p = {args.train_positions} "
        f"({args.episodes_per_position} per position) in `{out / 'data'}`.",
        f"- Policy: TACT (`--policy.size={args.size}`), {args.steps} `lerobot-train` steps, batch "
        f"{args.batch_size}, ResNet18 from scratch; checkpoint `{ckpt}`.",
        f"- `lerobot-eval --env.type=kaleido_box`: {n_ok:.0f}/{n} successes.",
        "",
        "| p [m] | success [%] | mean reward |",
        "|---|---|---|",
        *[f"| {p:+.2f} | {i['pc_success']:.0f} | {i['avg_sum_reward']:.2f} |" for p, i in evals.items()],
        "",
        f"In-process rollout at p = 0 (seed 0): success {result['success']}, {result['steps']} steps"
        + (f", box tilt {result['box_tilt']:.0f} deg" if "box_tilt" in result else "")
        + (f", failure: {result['failure_reason']}" if result["failure_reason"] else "")
        + ".",
        "",
        "Videos: " + (", ".join(f"[{v.name}]({v.name})" for v in videos) or "none"),
        "",
        "![tactile](tactile.png)",
        "",
        "![attention](attention.png)",
        "",
        "Wall time [s]: " + ", ".join(f"{k} {v:.0f}" for k, v in times.items()),
        "",
    ]
    path = out / "report.md"
    path.write_text("\n".join(lines))
    return path
