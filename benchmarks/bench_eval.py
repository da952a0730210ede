"""Throughput of ``lerobot-eval --env.type=kaleido_box`` per ``--eval.batch_size``; where a step's time goes.

A TACT checkpoint (``cpu_small``, randomly initialised, ``pretrained_backbone_weights=None``: the speed of a
trained one) is saved with LeRobot's own ``save_pretrained`` (policy and processors, the processors built by
LeRobot's factory with dataset statistics made up here; the action statistics are centred on the env's rest
action, so the robot stands and every episode runs to the cap). ``lerobot-eval`` then runs as a subprocess,
once per batch size, the same episodes (seeds) and the same step cap each, in rotating order round after
round. Per batch size:

- ``wall``: the whole process (interpreter start, imports, env workers, policy load, the loop, videos);
- ``loop``: ``eval_s`` of ``eval_info.json`` (LeRobot's evaluation of all episodes: rollouts and videos);
- ``ep steps``: the episodes' own env steps (each episode's length: the frames of its video, which LeRobot
  writes for the first 10 episodes), and ``env steps`` those the envs did: LeRobot (0.6.1) steps a whole
  batch until its longest episode ends, an env whose episode ended is reset and stepped on (auto-reset);
- steps per second of episode steps, over the process and over the loop;
- the peak RSS of the main process and of the largest env worker (``AsyncVectorEnv`` workers of a forkserver,
  batch size > 1), and of the whole process tree (RSS summed: shared pages count once per process);
- ratios against the first batch size given (by default 1): speed-ups of steps per second and RSS.

``--profile``: batch size 1 once more (not in the table), under ``py-spy record --idle --nonblocking``
(wall-clock samples of every Python thread, the process not paused to take them; ``env.step`` of the sync
vector env runs in the main thread), and the share of a step (the rollout loop without the episode's reset)
and its ms spent in: ``env.step`` (the auto-reset in the step that ends an episode, then
``KaleidoBoxEnv.step``: controller tick, ``mj_step``, the observation with the head camera render and the
skin readout, the task evaluation; gymnasium's wrappers and vector env), the policy's ``select_action``, the
pre/post-processors, LeRobot's observation conversion, the video frame rendered after each step, and the rest
of LeRobot's rollout loop. The video encoding runs in other threads: given in s of those threads. Each
statement's lines are read from the installed sources (``inspect``); a ms is the process's wall time over the
main thread's samples.

    MUJOCO_GL=egl .venv/bin/python benchmarks/bench_eval.py                    # batch 1,2,4 x 4 episodes
    MUJOCO_GL=egl .venv/bin/python benchmarks/bench_eval.py --rounds 3 --profile
    MUJOCO_GL=egl .venv/bin/python benchmarks/bench_eval.py --episodes 1 --batch-sizes 1 --max-steps 5
"""

from __future__ import annotations

import argparse
import dataclasses
import inspect
import json
import os
import pathlib
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterable, Sequence

from lerobot_tact.training import lerobot_eval_command

MAX_EPISODES = 10
"""``lerobot-eval`` writes videos of its first 10 episodes; their frames are the episode lengths."""
MB = 2**20
RESET = "episode reset and end (per episode)"
"""The rollout's lines outside its step loop: ``env.reset`` and its first frame, the stacking at the end."""
AUTORESET = "autoreset at episode end (per episode)"
"""The vector env's reset inside the step that ends an episode (gymnasium's ``AutoresetMode.SAME_STEP``)."""


# ---------------------------------------------------------------------------------------------- arguments
def parse_batch_sizes(text: str) -> list[int]:
    """``"1,2,4"`` -> ``[1, 2, 4]``: distinct integers >= 1 in the order given (the first: the reference)."""
    out = []
    for piece in text.split(","):
        piece = piece.strip()
        try:
            b = int(piece)
        except ValueError:
            raise ValueError(
                f"--batch-sizes {text!r}: {piece!r} is not an integer; valid: e.g. 1,2,4"
            ) from None
        if b < 1:
            raise ValueError(f"--batch-sizes {text!r}: {b} is not >= 1; valid: integers >= 1, e.g. 1,2,4")
        if b in out:
            raise ValueError(f"--batch-sizes {text!r}: {b} is given twice; valid: distinct integers >= 1")
        out.append(b)
    return out


def check_args(episodes: int, batch_sizes: Sequence[int], max_steps: int, rounds: int) -> None:
    """Raise ValueError naming the bad value and what is allowed.

    Every batch size must divide ``episodes`` (LeRobot otherwise runs the last batch full and discards the
    extra episodes: unequal work) and be at most ``episodes`` (LeRobot would lower it).
    """
    if not 1 <= episodes <= MAX_EPISODES:
        raise ValueError(
            f"--episodes {episodes}: valid: 1..{MAX_EPISODES} (the steps are counted from the videos, which "
            f"lerobot-eval writes for its first {MAX_EPISODES} episodes)"
        )
    if max_steps < 1:
        raise ValueError(f"--max-steps {max_steps}: valid: an integer >= 1")
    if rounds < 1:
        raise ValueError(f"--rounds {rounds}: valid: an integer >= 1")
    for b in batch_sizes:
        if b > episodes or episodes % b:
            divisors = [d for d in range(1, episodes + 1) if episodes % d == 0]
            raise ValueError(
                f"--batch-sizes: {b} does not divide --episodes {episodes} (every batch size runs the same "
                f"episodes); valid: {', '.join(map(str, divisors))}"
            )


# ---------------------------------------------------------------------------------------------- checkpoint
def make_checkpoint(path: pathlib.Path, task: str, variant: str, size: str, seed: int = 0) -> pathlib.Path:
    """Save a randomly initialised TACT policy and its processors to ``path``, as ``lerobot-train`` does.

    The features come from the env config (``make_policy(..., env_cfg=...)``, as ``lerobot-eval`` builds the
    policy); the normaliser statistics are made up: state and tactile in [0, 1], images mean 0.5 std 0.2 and
    the action centred on the env's rest action with a std of 0.01 (the policy's output stays near rest).
    """
    import numpy as np
    import torch
    from lerobot.policies.factory import make_policy, make_pre_post_processors

    from lerobot_tact.envs.kaleido_box_config import KaleidoBoxEnvConfig
    from lerobot_tact.envs.kaleido_box_env import KaleidoBoxEnv
    from lerobot_tact.envs.registration import TASK_GYM_IDS
    from lerobot_tact.envs.skin_layout import default_skin_layout
    from lerobot_tact.policies.tact import TACTConfig
    from lerobot_tact.policies.tact.configuration_tact import VARIANTS

    env_cfg = KaleidoBoxEnvConfig(task=TASK_GYM_IDS[task])
    adjacency = None
    if VARIANTS[variant]["tactile_gcn_dims"]:  # the env's skin graph, as a recorded dataset stores it
        adjacency = [list(nb) for nb in default_skin_layout().neighbors]
    cfg = TACTConfig(
        variant=variant,
        size=size,
        pretrained_backbone_weights=None,
        skin_adjacency=adjacency,
        device="cpu",
        push_to_hub=False,
    )
    torch.manual_seed(seed)
    policy = make_policy(cfg, env_cfg=env_cfg)

    rest = KaleidoBoxEnv(task=task, render_mode=None).rest_action.astype(np.float64)

    def spread(dim: int) -> dict:
        return {
            "mean": np.full(dim, 0.5),
            "std": np.full(dim, 0.5),
            "min": np.zeros(dim),
            "max": np.ones(dim),
        }

    stats = {}
    for key, ft in cfg.input_features.items():
        if len(ft.shape) == 3:
            stats[key] = {"mean": np.full((3, 1, 1), 0.5), "std": np.full((3, 1, 1), 0.2)}
        else:
            stats[key] = spread(ft.shape[0])
    stats["action"] = {"mean": rest, "std": np.full(rest.shape, 0.01), "min": rest - 0.01, "max": rest + 0.01}
    path.mkdir(parents=True, exist_ok=True)
    policy.save_pretrained(path)
    for proc in make_pre_post_processors(cfg, dataset_stats=stats):
        proc.save_pretrained(path)
    return path


def eval_command(
    ckpt: pathlib.Path, out_dir: pathlib.Path, task: str, episodes: int, batch_size: int, max_steps: int
) -> list[str]:
    """The ``lerobot-eval`` command line of one run (LeRobot's default seed, videos and async envs)."""
    return lerobot_eval_command(
        ckpt, out_dir, n_episodes=episodes, batch_size=batch_size, episode_length=max_steps, task=task
    )


def child_env() -> dict:
    """The subprocess environment: offline hub and EGL unless set otherwise."""
    env = dict(os.environ)
    env.setdefault("HF_HUB_OFFLINE", "1")
    env.setdefault("MUJOCO_GL", "egl")
    return env


# ---------------------------------------------------------------------------------------------- memory
def process_roles(procs: dict[int, tuple[int, str]], root: int) -> dict[int, str]:
    """Role of each process of a tree: ``main`` (the root), ``helper`` or ``worker``.

    Args:
        procs: pid -> (parent pid, command line) of the root and its descendants.
        root: the pid of the ``lerobot-eval`` process.

    A direct child of the root that runs multiprocessing's forkserver or resource tracker is a ``helper``;
    every other descendant is a ``worker`` (the forkserver's children, gymnasium's ``AsyncVectorEnv``
    workers, run the forkserver's command line too).
    """
    roles = {}
    for pid, (ppid, cmd) in procs.items():
        if pid == root:
            roles[pid] = "main"
        elif ppid == root and ("forkserver" in cmd or "resource_tracker" in cmd):
            roles[pid] = "helper"
        else:
            roles[pid] = "worker"
    return roles


class RssPoller:
    """Peak RSS of a process tree, polled in a thread every ``interval`` s (psutil if present, else /proc)."""

    def __init__(self, root: int, interval: float = 0.1):
        self.root, self.interval = root, interval
        self.peak: dict[int, int] = {}
        self.roles: dict[int, str] = {}
        self.tree_peak = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def __enter__(self) -> RssPoller:
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join()

    def _run(self) -> None:
        while not self._stop.is_set():
            procs = _tree(self.root)
            if procs:
                self.roles.update(process_roles({p: (pp, c) for p, (pp, c, _) in procs.items()}, self.root))
                for pid, (_, _, rss) in procs.items():
                    self.peak[pid] = max(self.peak.get(pid, 0), rss)
                self.tree_peak = max(self.tree_peak, sum(r for _, _, r in procs.values()))
            self._stop.wait(self.interval)

    def summary(self) -> dict:
        """Peak RSS [MB] of the main process, of the largest worker (None without workers), of the tree."""
        workers = [self.peak[p] for p, r in self.roles.items() if r == "worker" and p in self.peak]
        return {
            "main_rss_mb": self.peak.get(self.root, 0) / MB,
            "worker_rss_mb": max(workers) / MB if workers else None,
            "workers": len(workers),
            "tree_rss_mb": self.tree_peak / MB,
        }


def _tree(root: int) -> dict[int, tuple[int, str, int]]:
    """pid -> (parent pid, command line, RSS [bytes]) of ``root`` and its descendants ({} once it is gone)."""
    try:
        import psutil
    except ImportError:
        return _proc_tree(root)
    try:
        top = psutil.Process(root)
        procs = [top, *top.children(recursive=True)]
    except psutil.Error:
        return {}
    out = {}
    for p in procs:
        try:
            out[p.pid] = (p.ppid(), " ".join(p.cmdline()), p.memory_info().rss)
        except psutil.Error:  # exited between the listing and the read
            continue
    return out


def _proc_tree(root: int) -> dict[int, tuple[int, str, int]]:
    page = os.sysconf("SC_PAGE_SIZE")
    info = {}
    for d in pathlib.Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            stat = (d / "stat").read_text()
            ppid = int(stat.rsplit(")", 1)[1].split()[1])
            rss = int((d / "statm").read_text().split()[1]) * page
            cmd = (d / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except (OSError, IndexError, ValueError):
            continue
        info[int(d.name)] = (ppid, cmd, rss)
    if root not in info:
        return {}
    keep, frontier = {root}, [root]
    while frontier:
        parent = frontier.pop()
        for pid, (ppid, _, _) in info.items():
            if ppid == parent and pid not in keep:
                keep.add(pid)
                frontier.append(pid)
    return {pid: info[pid] for pid in keep}


# ---------------------------------------------------------------------------------------------- one run
def video_lengths(videos: pathlib.Path) -> list[int]:
    """Frames of each ``eval_episode_<i>.mp4`` under ``videos`` (LeRobot's video of episode i), by i."""
    import av

    files = sorted(videos.rglob("eval_episode_*.mp4"), key=lambda p: int(p.stem.rsplit("_", 1)[1]))
    out = []
    for f in files:
        with av.open(str(f)) as c:
            stream = c.streams.video[0]
            n = stream.frames or sum(1 for pkt in c.demux(stream) if pkt.size)
        out.append(int(n))
    return out


def stepped(lengths: Sequence[int], batch_size: int) -> int:
    """Env steps done: each batch of ``batch_size`` episodes runs all its envs for its longest episode."""
    return sum(batch_size * max(lengths[i : i + batch_size]) for i in range(0, len(lengths), batch_size))


def run_eval(
    cmd: list[str], out_dir: pathlib.Path, log: pathlib.Path, batch_size: int, episodes: int
) -> dict:
    """Run one ``lerobot-eval`` command; its timings, steps and peak RSS."""
    if out_dir.exists():
        shutil.rmtree(out_dir)
    with open(log, "w") as f:
        f.write(" ".join(cmd) + "\n")
        f.flush()
        t0 = time.perf_counter()
        proc = subprocess.Popen(cmd, stdout=f, stderr=subprocess.STDOUT, env=child_env())
        with RssPoller(proc.pid) as poller:
            rc = proc.wait()
        wall = time.perf_counter() - t0
    info_file = out_dir / "eval_info.json"
    if rc != 0 or not info_file.is_file():
        tail = "".join(log.read_text(errors="replace").splitlines(keepends=True)[-15:])
        raise SystemExit(f"lerobot-eval failed (exit status {rc}); see {log}:\n{tail}")
    overall = json.loads(info_file.read_text())["overall"]
    lengths = video_lengths(out_dir / "videos")
    if len(lengths) != episodes:
        raise SystemExit(f"{out_dir / 'videos'}: {len(lengths)} videos, expected {episodes}; see {log}")
    return {
        "batch_size": batch_size,
        "wall_s": wall,
        "loop_s": float(overall["eval_s"]),
        "episodes": int(overall["n_episodes"]),
        "pc_success": float(overall["pc_success"]),
        "lengths": lengths,
        "ep_steps": sum(lengths),
        "env_steps": stepped(lengths, batch_size),
        **poller.summary(),
    }


# ---------------------------------------------------------------------------------------------- table
def with_rates(r: dict) -> dict:
    """A run's record with its steps per second (episode steps over the process and over the loop)."""
    return {**r, "steps_per_s": r["ep_steps"] / r["wall_s"], "loop_steps_per_s": r["ep_steps"] / r["loop_s"]}


def median_runs(runs: list[dict]) -> dict:
    """Per-metric median of the rounds of one batch size (steps and rates taken per run first)."""
    runs = [with_rates(r) for r in runs]
    out = dict(runs[0])
    for key in ("wall_s", "loop_s", "steps_per_s", "loop_steps_per_s", "main_rss_mb", "tree_rss_mb"):
        out[key] = statistics.median(r[key] for r in runs)
    workers = [r["worker_rss_mb"] for r in runs if r["worker_rss_mb"] is not None]
    out["worker_rss_mb"] = statistics.median(workers) if workers else None
    out["rounds"] = len(runs)
    return out


def ratios(rows: list[dict]) -> list[dict]:
    """Each row against the first: speed-ups of steps per second (process, loop) and RSS ratios."""
    ref = rows[0]
    out = []
    for r in rows:
        out.append(
            {
                "batch_size": r["batch_size"],
                "process_speedup": r["steps_per_s"] / ref["steps_per_s"],
                "loop_speedup": r["loop_steps_per_s"] / ref["loop_steps_per_s"],
                "tree_rss_ratio": r["tree_rss_mb"] / ref["tree_rss_mb"],
            }
        )
    return out


def table(rows: list[dict]) -> list[str]:
    """The printed lines: one per batch size, then the ratios against the first."""

    def mb(x):
        return f"{x:8.0f}" if x is not None else f"{'-':>8}"

    head = (
        f"{'batch':>5} {'wall s':>7} {'loop s':>7} {'outside':>7} {'ep steps':>8} {'env steps':>9} "
        f"{'steps/s':>7} {'loop/s':>7} {'main MB':>8} {'worker MB':>9} {'workers':>7} {'tree MB':>8}"
    )
    lines = [head]
    for r in rows:
        lines.append(
            f"{r['batch_size']:5d} {r['wall_s']:7.1f} {r['loop_s']:7.1f} {r['wall_s'] - r['loop_s']:7.1f} "
            f"{r['ep_steps']:8d} {r['env_steps']:9d} {r['steps_per_s']:7.2f} {r['loop_steps_per_s']:7.2f} "
            f"{mb(r['main_rss_mb'])} {mb(r['worker_rss_mb']):>9} {r['workers']:7d} {mb(r['tree_rss_mb'])}"
        )
    ref = rows[0]["batch_size"]
    lines.append(f"against batch size {ref} (steps per second, x; RSS of the tree, x):")
    lines.append(f"{'batch':>5} {'process':>8} {'loop':>8} {'tree RSS':>8}")
    for q in ratios(rows):
        lines.append(
            f"{q['batch_size']:5d} {q['process_speedup']:8.2f} {q['loop_speedup']:8.2f} "
            f"{q['tree_rss_ratio']:8.2f}"
        )
    return lines


# ---------------------------------------------------------------------------------------------- profile
@dataclasses.dataclass(frozen=True)
class Frame:
    """One frame of a py-spy stack: function (qualified name), file and line."""

    func: str
    file: str
    line: int | None


@dataclasses.dataclass(frozen=True)
class Sample:
    """One stack (root first) of one thread and how many samples had it."""

    thread: str
    frames: tuple[Frame, ...]
    count: int


_FRAME = re.compile(r"^(?P<func>.*) \((?P<file>.*?)(?::(?P<line>\d+))?\)$")


def parse_raw(text: str) -> list[Sample]:
    """py-spy's ``--format raw`` output (``thread (tid): name;func (file:line);... count`` per line)."""
    out = []
    for line in text.splitlines():
        line = line.strip()
        if not line:
            continue
        stack, _, count = line.rpartition(" ")
        if not count.isdigit():
            raise ValueError(f"not a py-spy raw line (no sample count at the end): {line[:120]!r}")
        parts = stack.split(";")
        thread = parts.pop(0) if parts and parts[0].startswith(("thread ", "process ")) else ""
        frames = []
        for p in parts:
            m = _FRAME.match(p)
            if m:
                frames.append(Frame(m["func"], m["file"], int(m["line"]) if m["line"] else None))
            else:
                frames.append(Frame(p, "", None))
        out.append(Sample(thread, tuple(frames), int(count)))
    return out


def thread_id(label: str) -> str:
    """``thread (123): MainThread`` -> ``123``."""
    m = re.search(r"\((\w+)\)", label)
    return m[1] if m else label


def main_thread(samples: Iterable[Sample]) -> str:
    """The id of the main thread: the one named MainThread, else the one with the most samples."""
    counts: dict[str, int] = {}
    for s in samples:
        if "MainThread" in s.thread:
            return thread_id(s.thread)
        counts[thread_id(s.thread)] = counts.get(thread_id(s.thread), 0) + s.count
    return max(counts, key=counts.get) if counts else ""


@dataclasses.dataclass(frozen=True)
class Pattern:
    """A frame to look for: the function (the last part of its qualified name), its file (the end of the
    path) and optionally the lines (None: any line)."""

    func: str
    file: str
    lines: frozenset[int] | None = None

    def matches(self, f: Frame) -> bool:
        """Whether ``f`` is this function (and, if lines are given, at one of them)."""
        return (
            f.func.rsplit(".", 1)[-1] == self.func
            and f.file.replace("\\", "/").endswith(self.file)
            and (self.lines is None or f.line in self.lines)
        )


@dataclasses.dataclass
class Group:
    """A node of the profile's tree of groups: a sample belongs to the deepest group whose patterns match
    frames of its stack in order, root to leaf (each one deeper than its parent's; a parent's frame at a
    given line can match its child, a statement of the same function)."""

    name: str
    patterns: tuple[Pattern, ...] = ()
    children: list[Group] = dataclasses.field(default_factory=list)


def classify(frames: Sequence[Frame], root: Group) -> tuple[str, ...]:
    """Path of group names (root first) of one stack."""
    path, node, start = [root.name], root, 0
    while True:
        for child in node.children:
            i = _find(frames, child.patterns, start)
            if i is not None:
                path.append(child.name)
                node, start = child, i
                break
        else:
            return tuple(path)


def _find(frames: Sequence[Frame], patterns: Sequence[Pattern], start: int) -> int | None:
    for i in range(start, len(frames)):
        if any(p.matches(frames[i]) for p in patterns):
            return i
    return None


def aggregate(samples: Iterable[Sample], root: Group) -> dict[tuple[str, ...], int]:
    """Samples per group path; a group's own count excludes its children's (see :func:`inclusive`)."""
    out: dict[tuple[str, ...], int] = {}
    for s in samples:
        key = classify(s.frames, root)
        out[key] = out.get(key, 0) + s.count
    return out


def inclusive(counts: dict[tuple[str, ...], int]) -> dict[tuple[str, ...], int]:
    """Samples per group path including those of its descendants."""
    out: dict[tuple[str, ...], int] = {}
    for path, n in counts.items():
        for k in range(1, len(path) + 1):
            out[path[:k]] = out.get(path[:k], 0) + n
    return out


def source_lines(func, *regexes: str) -> frozenset[int]:
    """Line numbers (in its file) of the lines of ``func``'s source that match any of ``regexes``."""
    lines, first = inspect.getsourcelines(func)
    return frozenset(
        first + k for k, text in enumerate(lines) if any(re.search(r, text.split("#")[0]) for r in regexes)
    )


def outside_loop(func) -> frozenset[int]:
    """Line numbers of ``func``'s source outside its first ``while`` loop (before it and after its body)."""
    lines, first = inspect.getsourcelines(func)
    start = next(k for k, text in enumerate(lines) if re.match(r"\s*while\b", text))
    indent = len(lines[start]) - len(lines[start].lstrip())
    end = start + 1
    while end < len(lines) and (
        not lines[end].strip() or len(lines[end]) - len(lines[end].lstrip()) > indent
    ):
        end += 1
    return frozenset(first + k for k in range(len(lines)) if not start <= k < end)


def eval_groups(rollout=None, env_step=None, vector_step=None) -> Group:
    """The tree of groups of a ``lerobot-eval`` main thread, its lines read from the functions' sources.

    Args:
        rollout: LeRobot's rollout loop (default: ``lerobot.scripts.lerobot_eval.rollout``, installed).
        env_step: the env's step (default: ``KaleidoBoxEnv.step``).
        vector_step: the sync vector env's step (default: gymnasium's ``SyncVectorEnv.step``).
    """
    if rollout is None:
        from lerobot.scripts.lerobot_eval import rollout
    if env_step is None:
        from lerobot_tact.envs.kaleido_box_env import KaleidoBoxEnv

        env_step = KaleidoBoxEnv.step
    if vector_step is None:
        from gymnasium.vector import SyncVectorEnv

        vector_step = SyncVectorEnv.step
    ro, step = rollout, env_step
    R, E = "lerobot_eval.py", "kaleido_box_env.py"  # py-spy names a module run with -m by its file

    def rl(*regexes):
        return Pattern("rollout", R, source_lines(ro, *regexes))

    def sl(*regexes):
        return Pattern("step", E, source_lines(step, *regexes))

    # LeRobot (0.6.1) builds a SyncVectorEnv with AutoresetMode.SAME_STEP: the step that ends an episode
    # resets the env at once, for an episode that the rollout then discards.
    autoreset = Pattern("step", "sync_vector_env.py", source_lines(vector_step, r"\]\.reset\("))
    env_step = Group(
        "env.step",
        (rl(r"\benv\.step\("),),
        [
            Group(AUTORESET, (autoreset,)),
            Group(
                "KaleidoBoxEnv.step",
                (Pattern("step", E),),
                [
                    Group("controller tick", (sl(r"\.tick\("),)),
                    Group("physics mj_step", (sl(r"mj_step\("),)),
                    Group(
                        "_observation",
                        (sl(r"_observation\("),),
                        [
                            Group("head camera render", (Pattern("render_head", E),)),
                            Group("skin read", (Pattern("read", "skin.py"),)),
                        ],
                    ),
                    Group("task evaluate", (sl(r"\.evaluate\(", r"_carry\("),)),
                ],
            ),
        ],
    )
    rollout = Group(
        "rollout",
        (Pattern("rollout", R),),
        [
            Group(RESET, (Pattern("rollout", R, outside_loop(ro)),)),
            env_step,
            Group("policy select_action", (rl(r"\.select_action\("),)),
            Group("preprocessor", (rl(r"\bpreprocessor\("),)),
            Group("postprocessor", (rl(r"\bpostprocessor\("),)),
            Group("env pre/post-processors", (rl(r"\benv_preprocessor\(", r"\benv_postprocessor\("),)),
            Group("preprocess_observation", (rl(r"\bpreprocess_observation\("),)),
            Group("video frame render", (rl(r"\brender_callback\("),)),
        ],
    )
    return Group("main thread", (), [Group("eval_policy", (Pattern("eval_policy", R),), [rollout])])


STEP_PATH = ("main thread", "eval_policy", "rollout")
REST = {
    "rollout": "rollout loop (the rest)",
    "env.step": "gymnasium wrappers, vector env",
    "KaleidoBoxEnv.step": "the rest (action checks, info)",
    "_observation": "the rest (state, clip)",
}
"""What the samples of a group that none of its children took are, by group (else "the rest")."""


def profile_shares(samples: list[Sample], root: Group, steps: int, wall_s: float) -> dict:
    """Each group's share of a step and ms per step, and the time outside the steps.

    Args:
        samples: py-spy samples (``--idle``: the main thread is sampled whatever it does).
        root: the tree of groups (:func:`eval_groups`), with the rollout at ``STEP_PATH``.
        steps: env steps of the profiled run (batch size 1: the episode steps).
        wall_s: the profiled process's wall time: the main thread's samples span it, which sets the ms per
            sample.

    Returns:
        ``rows``: (depth, name, share of a step, ms per step) in the tree's order under the rollout (the
        per-episode reset left out; a group's unclaimed samples as a last child, "the rest"); ``step_ms``;
        ``reset_s`` (the rollouts outside their step loops), ``outside_s`` (the main thread outside the
        rollouts), ``video_thread_s`` (threads in ``write_video``), ``samples`` and ``ms_per_sample``.
    """
    main = main_thread(samples)
    mine = [s for s in samples if thread_id(s.thread) == main]
    own = aggregate(mine, root)
    incl = inclusive(own)
    total = incl.get((root.name,), 0)
    if total == 0:
        raise ValueError("no samples of the main thread")
    ms = 1e3 * wall_s / total
    reset = incl.get((*STEP_PATH, RESET), 0)
    per_step = max(incl.get(STEP_PATH, 0) - reset, 1)
    n_steps = max(steps, 1)
    rows: list[tuple[int, str, float, float]] = []

    def row(depth: int, name: str, n: int) -> None:
        rows.append((depth, name, n / per_step, n * ms / n_steps))

    def walk(group: Group, path: tuple[str, ...], depth: int) -> None:
        for child in group.children:
            p = (*path, child.name)
            if p == (*STEP_PATH, RESET):
                continue
            row(depth, child.name, incl.get(p, 0))
            walk(child, p, depth + 1)
        if group.children and own.get(path, 0):
            row(depth, REST.get(group.name, "the rest"), own[path])

    node = root
    for name in STEP_PATH[1:]:
        node = next(c for c in node.children if c.name == name)
    walk(node, STEP_PATH, 0)
    video = sum(
        s.count
        for s in samples
        if thread_id(s.thread) != main and any(f.func.rsplit(".", 1)[-1] == "write_video" for f in s.frames)
    )
    return {
        "rows": rows,
        "step_ms": per_step * ms / n_steps,
        "reset_s": reset * ms / 1e3,
        "outside_s": (total - incl.get(STEP_PATH, 0)) * ms / 1e3,
        "video_thread_s": video * ms / 1e3,
        "samples": total,
        "ms_per_sample": ms,
    }


def profile_report(shares: dict, steps: int) -> list[str]:
    """The printed lines of :func:`profile_shares`."""
    lines = [
        f"{shares['samples']} samples of the main thread ({shares['ms_per_sample']:.1f} ms each); "
        f"{steps} env steps; a step: {shares['step_ms']:.1f} ms",
        f"{'share of a step':48s} {'%':>6s} {'ms/step':>8s}",
    ]
    for depth, name, share, ms in shares["rows"]:
        lines.append(f"{'  ' * depth + name:48s} {100 * share:6.1f} {ms:8.2f}")
    video = shares["video_thread_s"]
    lines += [
        "outside the steps:",
        f"  episode resets and ends        {shares['reset_s']:7.2f} s",
        f"  the rest of the process        {shares['outside_s']:7.2f} s (start, imports, policy, videos)",
        f"  video encoding (other threads) {video:7.2f} s ({1e3 * video / max(steps, 1):.2f} ms per step)",
    ]
    return lines


def py_spy() -> str:
    """The py-spy executable next to this interpreter, else on PATH."""
    exe = pathlib.Path(sys.executable).with_name("py-spy")
    found = str(exe) if exe.is_file() else shutil.which("py-spy")
    if not found:
        raise SystemExit("--profile needs py-spy (pip install py-spy): not found next to python nor on PATH")
    return found


def run_profile(cmd: list[str], out_dir: pathlib.Path, work: pathlib.Path, rate: int, episodes: int) -> dict:
    """Batch size 1 under ``py-spy record --idle``: :func:`profile_shares`, the steps and the wall time."""
    raw = work / "profile.txt"
    spy = [py_spy(), "record", "--format", "raw", "--idle", "--threads", "--nonblocking", "--rate", str(rate)]
    spy += ["-o", str(raw)]
    r = run_eval([*spy, "--", *cmd], out_dir, work / "profile.log", 1, episodes)
    shares = profile_shares(parse_raw(raw.read_text()), eval_groups(), r["ep_steps"], r["wall_s"])
    return {**shares, "steps": r["ep_steps"], "wall_s": r["wall_s"]}


# ---------------------------------------------------------------------------------------------- main
def main(argv: list[str] | None = None) -> None:
    from lerobot_tact.envs.registration import TASK_GYM_IDS

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument(
        "--batch-sizes", default="1,2,4", help="--eval.batch_size values; the first is the reference"
    )
    ap.add_argument("--episodes", type=int, default=4, help=f"episodes per run (1..{MAX_EPISODES})")
    ap.add_argument("--max-steps", type=int, default=50, help="--env.episode_length: env steps per episode")
    ap.add_argument("--rounds", type=int, default=1, help="runs per batch size (medians are printed)")
    ap.add_argument("--task", default="reorient", help=f"env task: {', '.join(TASK_GYM_IDS)}")
    ap.add_argument("--variant", default="tact", help="TACT variant (TACTConfig.variant)")
    ap.add_argument("--size", default="cpu_small", help="TACT size preset (TACTConfig.size)")
    ap.add_argument("--profile", action="store_true", help="profile batch size 1 under py-spy as well")
    ap.add_argument("--profile-rate", type=int, default=100, help="py-spy samples per second (1..1000)")
    ap.add_argument(
        "--workdir", default=None, help="keep the checkpoint and outputs here (default: a temp dir)"
    )
    ap.add_argument("--out", default=None, help="JSON file for every run's values")
    args = ap.parse_args(argv)
    try:
        sizes = parse_batch_sizes(args.batch_sizes)
        check_args(args.episodes, sizes, args.max_steps, args.rounds)
    except ValueError as e:
        ap.error(str(e))
    if not 1 <= args.profile_rate <= 1000:
        ap.error(f"--profile-rate {args.profile_rate}: valid: 1..1000")
    if args.task not in TASK_GYM_IDS:
        ap.error(f"--task {args.task!r}: valid: {', '.join(TASK_GYM_IDS)}")
    from lerobot_tact.policies.tact.configuration_tact import SIZES, VARIANTS  # imports LeRobot: seconds

    for name, value, valid in (("variant", args.variant, VARIANTS), ("size", args.size, SIZES)):
        if value not in valid:
            ap.error(f"--{name} {value!r}: valid: {', '.join(valid)}")

    if args.workdir:
        work = pathlib.Path(args.workdir)
        work.mkdir(parents=True, exist_ok=True)
    else:
        work = pathlib.Path(tempfile.mkdtemp(prefix="bench_eval_"))
    try:
        _run(args, sizes, work, TASK_GYM_IDS[args.task])
    except BaseException:
        if not args.workdir:
            print(f"bench_eval: the checkpoint, logs and outputs are kept in {work}", file=sys.stderr)
        raise
    if not args.workdir:
        shutil.rmtree(work, ignore_errors=True)


def _run(args, sizes: list[int], work: pathlib.Path, gym_task: str) -> None:
    import lerobot

    from lerobot_tact.study import host_info

    host = host_info()

    t0 = time.perf_counter()
    ckpt = make_checkpoint(work / "checkpoint", args.task, args.variant, args.size)
    print(
        f"checkpoint: TACT {args.variant} {args.size} (random weights) in {time.perf_counter() - t0:.1f} s; "
        f"lerobot {lerobot.__version__}; {host['cpu']}, {host['usable_cores']} of {host['cores']} cores, "
        f"Python {host['python']}",
        flush=True,
    )
    print(
        f"{gym_task}: {args.episodes} episodes x at most {args.max_steps} steps per run, batch sizes "
        f"{','.join(map(str, sizes))}, {args.rounds} round(s)",
        flush=True,
    )
    runs: dict[int, list[dict]] = {b: [] for b in sizes}
    for r in range(args.rounds):
        order = sizes[r % len(sizes) :] + sizes[: r % len(sizes)]
        for b in order:
            out_dir = work / f"eval_b{b}_r{r}"
            cmd = eval_command(ckpt, out_dir, gym_task, args.episodes, b, args.max_steps)
            res = run_eval(cmd, out_dir, work / f"eval_b{b}_r{r}.log", b, args.episodes)
            runs[b].append(res)
            print(
                f"  round {r + 1} batch {b}: wall {res['wall_s']:.1f} s, loop {res['loop_s']:.1f} s, "
                f"{res['ep_steps']} episode steps",
                flush=True,
            )
    rows = [median_runs(runs[b]) for b in sizes]
    if args.rounds > 1:
        print(f"medians of {args.rounds} rounds:")
    print("\n".join(table(rows)))
    report = None
    if args.profile:
        out_dir = work / "eval_profile"
        cmd = eval_command(ckpt, out_dir, gym_task, args.episodes, 1, args.max_steps)
        print(f"profile: batch size 1 under py-spy ({args.profile_rate} Hz, wall clock)", flush=True)
        report = run_profile(cmd, out_dir, work, args.profile_rate, args.episodes)
        print("\n".join(profile_report(report, report["steps"])))
    if args.out:
        payload = {
            "host": host,
            "lerobot": lerobot.__version__,
            "args": vars(args),
            "runs": {str(b): v for b, v in runs.items()},
            "medians": rows,
            "ratios": ratios(rows),
            "profile": report,
        }
        pathlib.Path(args.out).write_text(json.dumps(payload, indent=1))


if __name__ == "__main__":
    main()
