"""``lerobot-tact demo`` (``make demo``): the whole pipeline on a small default, with LeRobot's own tools.

1. **record** a few scripted demonstrations of the reorientation task into a LeRobotDataset
   (``lerobot-tact record``);
2. **train** a small TACT with ``lerobot-train --policy.type=tact``;
3. **evaluate** it with ``lerobot-eval --env.type=kaleido_box`` at a few box positions (with videos);
4. **report**: one more closed-loop rollout in this process records the skin and the attention of the
   joint-position token, and ``report.md`` collects success rates, the video, the tactile plot and the
   attention plot.

Each stage writes its full output (LeRobot's logs, progress bars, the video encoder's banner) to a log file
under ``--out`` (``record.log``, ``train.log``, ``eval/eval.log``, ``report.log``) and prints a few progress
lines to the console: demonstrations kept, training step and loss, rollout steps. Each stage reuses what a
previous run left under ``--out`` (the recording resumes, a finished training is skipped), so a rerun after an
interruption continues where it stopped.
"""

from __future__ import annotations

import argparse
import codecs
import collections
import contextlib
import dataclasses
import json
import os
import pathlib
import re
import shutil
import signal
import subprocess
import sys
import threading
import time

from lerobot_tact.commands.arg_types import float_list
from lerobot_tact.envs.registration import TASK_GYM_IDS

REPO_ID = "local/kaleido_box_reorient_demo"

LOG_FREQ = 50
"""``lerobot-train --log_freq``: training steps between two loss lines on the console."""

POLL_INTERVAL = 0.5
"""How often a stage's log file is read for new progress [s]."""

STOP_GRACE = 60.0
"""After Ctrl-C, the time the recording has to finish the save in progress before it is terminated [s]."""


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Add the ``demo`` subcommand."""
    p = subparsers.add_parser(
        "demo",
        help="record demos, train TACT with lerobot-train, evaluate with lerobot-eval, write a report",
        description=__doc__.split("\n\n")[0],
    )
    p.add_argument("--out", default="outputs/demo", help="output folder (default: outputs/demo)")
    p.add_argument(
        "--train-positions", type=float_list, default=[-0.1, 0.0, 0.1], help="demo box positions [m]"
    )
    p.add_argument("--episodes-per-position", type=int, default=3, help="demonstrations per position")
    p.add_argument("--steps", type=int, default=1500, help="lerobot-train steps")
    p.add_argument("--batch-size", type=int, default=8, help="lerobot-train batch size")
    p.add_argument("--size", default="cpu_small", help="TACT model size preset (cpu_small, tiny, paper)")
    p.add_argument(
        "--eval-positions", type=float_list, default=[-0.1, 0.0, 0.1], help="lerobot-eval positions [m]"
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
    summary = _record(args, data_root, out / "record.log")
    times["record"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    ckpt = _train(args, data_root, out / "train")
    times["train"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    evals = {p: _lerobot_eval(args, ckpt, p, out / "eval" / f"p{p:+.2f}") for p in args.eval_positions}
    times["eval"] = time.perf_counter() - t0

    report = _report(args, out, ckpt, summary, evals, times)
    print("demo: wall time [s]: " + ", ".join(f"{k} {v:.0f}" for k, v in times.items()), flush=True)
    print(f"demo: report {report}", flush=True)
    return 0


# --- console progress from the stages' logs -------------------------------------------------------------

_BAR = re.compile(
    r"(?P<desc>[^|]*?):\s*(?P<pct>\d+)%\|[^|]*\|\s*(?P<n>\d+)/(?P<total>\d+)"
    r"\s*\[(?P<elapsed>[\d:]+)(?:<(?P<left>[\d:?]+))?"
)
_LOSS = re.compile(r"\bstep:(?P<step>\S+)\s.*?\bloss:(?P<loss>\S+)")
_RECORD_SUMMARY = re.compile(
    r"^kept (?P<kept>\d+), rejected (?P<rejected>\d+), .*? of (?P<attempts>\d+) attempts"
)


@dataclasses.dataclass(frozen=True)
class Bar:
    """One refresh of a tqdm progress bar as it appears in a log file."""

    desc: str
    n: int
    total: int
    elapsed: str
    left: str | None

    @property
    def times(self) -> str:
        """``"01:02 elapsed, 03:04 left"`` (the left part only when tqdm knows it)."""
        left = f", {self.left} left" if self.left and "?" not in self.left else ""
        return f"{self.elapsed} elapsed{left}"


def parse_bar(text: str) -> Bar | None:
    """The tqdm bar in one line of output (``desc: 40%|####  | 4/10 [00:05<00:07, ...]``), else None."""
    m = _BAR.search(text)
    if m is None:
        return None
    return Bar(m["desc"].strip(), int(m["n"]), int(m["total"]), m["elapsed"], m["left"])


class StageFilter:
    """Turns a stage's raw output (log lines and tqdm refreshes) into a few console lines.

    Feed it the text as it grows (:meth:`feed`); it splits at newlines and carriage returns (tqdm redraws a
    bar after a carriage return), keeps an incomplete last piece for the next call, and returns the console
    lines. The last ``keep`` lines that are not bar refreshes are kept in :attr:`tail`, to show when the stage
    fails.

    Args:
        stage: the stage's name in the console lines (``demo: [stage] ...``).
        keep: how many of the last output lines :attr:`tail` holds.
    """

    def __init__(self, stage: str, keep: int = 20):
        self.stage = stage
        self.tail: collections.deque[str] = collections.deque(maxlen=keep)
        self._partial = ""

    def feed(self, text: str) -> list[str]:
        """Console lines for the complete pieces of ``self._partial + text``."""
        pieces = re.split(r"[\r\n]", self._partial + text)
        self._partial = pieces.pop()
        return self._lines(pieces)

    def finish(self) -> list[str]:
        """Console lines for what is left at the end of the stage."""
        pieces, self._partial = [self._partial], ""
        return self._lines(pieces)

    def _lines(self, pieces: list[str]) -> list[str]:
        lines = []
        for piece in pieces:
            if not piece.strip():
                continue
            bar = parse_bar(piece)
            if bar is None:
                self.tail.append(piece)
            lines.extend(self.piece(piece, bar))
        return [f"demo: [{self.stage}] {s}" for s in lines]

    def piece(self, text: str, bar: Bar | None) -> list[str]:
        """Console lines (without the ``demo: [stage]`` prefix) for one piece of output; none by default."""
        return []


class BarFilter(StageFilter):
    """Progress of one tqdm bar: a line each time it passes another ``fraction`` of its total, and at the end.

    Args:
        stage: the stage's name in the console lines.
        desc: the bar's description starts with this (other bars are ignored).
        what: what the bar counts, for the console line (``"step"``: ``step 30/120``).
        fraction: report every this fraction of the total (1 / total or less: every update).
        prefix: text before the count in each line (e.g. ``"p = +0.10 m: "``).
    """

    def __init__(self, stage: str, desc: str, what: str, fraction: float = 0.25, prefix: str = ""):
        super().__init__(stage)
        if not 0.0 < fraction <= 1.0:
            raise ValueError(f"fraction must be in (0, 1], got {fraction!r}")
        self.desc, self.what, self.fraction, self.prefix = desc, what, fraction, prefix
        self._next = 0
        self._last: tuple[int, int] | None = None

    def piece(self, text: str, bar: Bar | None) -> list[str]:
        """A line when the bar reaches its next reporting point (a new bar starts the count anew)."""
        if bar is None or not bar.desc.startswith(self.desc) or bar.total <= 0:
            return []
        every = max(1, round(self.fraction * bar.total))
        if self._last is None or bar.total != self._last[1] or bar.n < self._last[0]:
            self._next = every  # a new bar
        self._last = (bar.n, bar.total)
        if bar.n < self._next:
            return []
        self._next = bar.total + 1 if bar.n >= bar.total else min(bar.total, (bar.n // every + 1) * every)
        return [f"{self.prefix}{self.what} {bar.n}/{bar.total} ({bar.times})"]


class RecordFilter(BarFilter):
    """``lerobot-tact record``: a line per demonstration kept, and the recording's summary line."""

    def __init__(self):
        super().__init__("record", "record", "demonstrations", fraction=1e-9)
        self.summary: dict | None = None

    def piece(self, text: str, bar: Bar | None) -> list[str]:
        """The bar's progress, and the summary (``kept 9, rejected 0, ...``) as it is printed."""
        m = _RECORD_SUMMARY.match(text.strip())
        if m is not None:
            self.summary = {k: int(v) for k, v in m.groupdict().items()}
            return [text.strip()]
        return super().piece(text, bar)


class TrainFilter(StageFilter):
    """``lerobot-train``: the step and loss of each of LeRobot's periodic log lines.

    LeRobot logs ``step:500 smpl:4K ep:... loss:0.812 ...`` every ``log_freq`` steps and rounds the step
    from 1000 on (``step:2K``). Below that the line's step is exact; from there on it is the next multiple of
    ``log_freq`` after the previous line's (or after the step the trainer's ``Training`` bar started from,
    when a resumed run logs in the thousands from its first line).

    Args:
        steps: the training's last step (``--steps``).
        log_freq: ``--log_freq`` of the run.
    """

    def __init__(self, steps: int, log_freq: int = LOG_FREQ):
        super().__init__("train")
        if log_freq < 1:
            raise ValueError(f"log_freq must be >= 1, got {log_freq!r}")
        self.steps, self.log_freq = steps, log_freq
        self._bar: Bar | None = None
        self._last: int | None = None

    def piece(self, text: str, bar: Bar | None) -> list[str]:
        """A line per LeRobot loss line; a bar refresh (which may share the piece) updates the times."""
        if bar is not None and bar.desc.startswith("Training"):
            if self._bar is None and self._last is None:
                self._last = self.steps - bar.total  # the step the run starts (or resumes) from
            self._bar = bar
        m = _LOSS.search(text)
        if m is None:
            return []
        step: int | str = m["step"]
        if step.isdigit():
            step = int(step)
        elif self._last is not None:
            step = (self._last // self.log_freq + 1) * self.log_freq
        if isinstance(step, int):
            self._last = step
        times = f" ({self._bar.times})" if self._bar is not None else ""
        return [f"step {step}/{self.steps} loss {m['loss']}{times}"]


class LogFollower:
    """While a stage runs, reads what is appended to its log file and prints the filter's console lines.

    A context manager: the lines written to the log before it is entered are skipped; a thread reads the log
    every ``interval`` seconds; on exit it reads the rest, and if the stage raised, prints the last lines of
    its output and the log's path before the error propagates.

    Args:
        log: the stage's log file (need not exist yet).
        filt: the stage's filter.
        interval: seconds between two reads.
        stream: where the console lines go (default: ``sys.stdout`` at each print).
    """

    def __init__(
        self, log: str | os.PathLike, filt: StageFilter, interval: float = POLL_INTERVAL, stream=None
    ):
        self.log = pathlib.Path(log)
        self.filt = filt
        self.interval = interval
        self.stream = stream
        self._stop = threading.Event()
        self._decoder = codecs.getincrementaldecoder("utf-8")(errors="replace")
        self._offset = 0
        self._thread: threading.Thread | None = None

    def __enter__(self) -> LogFollower:
        self._offset = self.log.stat().st_size if self.log.exists() else 0
        self._thread = threading.Thread(target=self._loop, daemon=True)
        self._thread.start()
        return self

    def __exit__(self, exc_type, exc, tb) -> bool:
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
        self._read()
        self._print(self.filt.finish())
        if exc_type is not None and self.filt.tail:
            self._print([f"demo: [{self.filt.stage}] last lines of {self.log}:", *self.filt.tail])
        return False

    def _loop(self) -> None:
        while not self._stop.wait(self.interval):
            self._read()

    def _read(self) -> None:
        if not self.log.exists():
            return
        with self.log.open("rb") as f:
            f.seek(self._offset)
            data = f.read()
        self._offset += len(data)
        if data:
            self._print(self.filt.feed(self._decoder.decode(data)))

    def _print(self, lines: list[str]) -> None:
        stream = self.stream or sys.stdout
        for line in lines:
            print(line, file=stream, flush=True)


@contextlib.contextmanager
def stderr_to(log: str | os.PathLike):
    """Send everything written to the process's stderr (fd 2: Python, C libraries) to ``log`` meanwhile."""
    sys.stderr.flush()
    saved = os.dup(2)
    try:
        with open(log, "ab") as f:
            os.dup2(f.fileno(), 2)
        yield
    finally:
        sys.stderr.flush()
        os.dup2(saved, 2)
        os.close(saved)


def run_logged_patiently(cmd: list[str], log: str | os.PathLike, grace: float = STOP_GRACE) -> None:
    """Run ``cmd`` with its output appended to ``log``, as ``training.run_logged``, but stop it gently.

    On Ctrl-C the child, in the same process group, gets the same SIGINT; it is given ``grace`` seconds to
    finish what it is saving and exit before it is terminated, and then the interrupt goes on.

    Raises:
        KeyboardInterrupt: on Ctrl-C, also when the child exits from its SIGINT (status 130) first.
        TactError: if the command exits with any other non-zero status.
    """
    from lerobot_tact.errors import TactError

    env = dict(os.environ, HF_HUB_OFFLINE=os.environ.get("HF_HUB_OFFLINE", "1"))
    with open(log, "a") as f:
        f.write(" ".join(cmd) + "\n")
        f.flush()
        proc = subprocess.Popen(cmd, stdout=f, stderr=subprocess.STDOUT, env=env)
        try:
            rc = proc.wait()
        except KeyboardInterrupt:
            try:
                proc.wait(timeout=grace)
            except subprocess.TimeoutExpired:
                proc.terminate()
                proc.wait()
            raise
    if rc in (128 + signal.SIGINT, -signal.SIGINT):  # how record and reproduce exit on Ctrl-C
        # The child took the Ctrl-C and saved before this process ran its own SIGINT handler (the signal
        # may land on another thread of this process first): the run was interrupted, it did not fail.
        raise KeyboardInterrupt
    if rc != 0:
        raise TactError(f"{' '.join(cmd[:4])} failed with exit status {rc}; see {log}")


# --- the stages ------------------------------------------------------------------------------------------


def _record(args, root: pathlib.Path, log: pathlib.Path) -> dict:
    from lerobot_tact.recording import read_episode_meta

    cmd = [
        sys.executable,
        "-m",
        "lerobot_tact.cli",
        "record",
        f"--task={TASK_GYM_IDS['reorient']}",
        "--positions=" + ",".join(str(p) for p in args.train_positions),
        f"--episodes-per-position={args.episodes_per_position}",
        f"--repo-id={REPO_ID}",
        f"--root={root}",
        "--seed=0",
    ]
    print(
        f"demo: [record] {args.episodes_per_position} scripted demonstrations at each of p = "
        f"{args.train_positions} m -> {root} (log: {log})",
        flush=True,
    )
    filt = RecordFilter()
    with LogFollower(log, filt):
        run_logged_patiently(cmd, log)
    meta = read_episode_meta(root)
    s = filt.summary or {"kept": 0, "rejected": 0, "attempts": 0}
    print(
        f"demo: [record] {len(meta)} demonstrations in {root} ({s['kept']} new, {s['rejected']} rejected)",
        flush=True,
    )
    return {"episodes": len(meta), "new": s["kept"], "rejected": s["rejected"], "attempts": s["attempts"]}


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
        f"--log_freq={LOG_FREQ}",
        "--num_workers=1",
        "--wandb.enable=false",
    ]
    log = run_dir.parent / "train.log"
    print(
        f"demo: [train] lerobot-train --policy.type=tact, {args.steps} steps -> {run_dir} (log: {log})",
        flush=True,
    )
    with LogFollower(log, TrainFilter(args.steps, LOG_FREQ)):
        trained = lerobot_train(run_dir, train_args, args.steps, log)
    if not trained:
        print(f"demo: [train] {run_dir} already trained, skipped", flush=True)
    return checkpoint_dir(run_dir)


def _lerobot_eval(args, ckpt: pathlib.Path, p: float, out_dir: pathlib.Path) -> dict:
    from lerobot_tact.training import lerobot_eval_command, run_logged

    if out_dir.exists():
        shutil.rmtree(out_dir)
    cmd = lerobot_eval_command(
        ckpt, out_dir, n_episodes=1, batch_size=1, episode_length=args.max_steps, box_position=p
    )
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    log = out_dir.parent / "eval.log"
    print(f"demo: [eval] lerobot-eval --env.type=kaleido_box at p = {p:+.2f} m (log: {log})", flush=True)
    with LogFollower(log, BarFilter("eval", "Running rollout", "step", prefix=f"p = {p:+.2f} m: ")):
        run_logged(cmd, log)
    info = json.loads((out_dir / "eval_info.json").read_text())["overall"]
    print(f"demo: [eval] lerobot-eval at p = {p:+.2f} m: success {info['pc_success']:.0f} %", flush=True)
    return info


def _report(args, out: pathlib.Path, ckpt, summary: dict, evals: dict, times: dict) -> pathlib.Path:
    log = out / "report.log"
    print(f"demo: [report] closed-loop rollout at p = 0 with skin and attention (log: {log})", flush=True)
    with stderr_to(log):
        return _write_report(args, out, ckpt, summary, evals, times)


def _write_report(args, out: pathlib.Path, ckpt, summary: dict, evals: dict, times: dict) -> pathlib.Path:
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
    report_every = max(1, args.max_steps // 4)

    def on_step(obs, info):
        tactile.append(np.asarray(obs["tactile"]))
        attention.append(loaded.policy.get_attention_weights())
        if len(tactile) % report_every == 0:
            print(f"demo: [report] rollout step {len(tactile)}/{args.max_steps}", flush=True)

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
    print(
        f"demo: [report] rollout at p = 0: success {result['success']}, {result['steps']} steps", flush=True
    )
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
