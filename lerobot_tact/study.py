"""The paper's simulation study (appendix, DESIGN §8) as a resumable pipeline: record, train, eval, report.

Stages, each skipping what is already done under ``out``:

1. **record**: the scripted operator's demonstrations (``lerobot_tact.recording.record``, itself resumable)
   into ``out/data/<repo>``.
2. **train**: one ``lerobot-train`` run per (policy, data fraction) into ``out/train/<run>``; a finished run
   (its last checkpoint at the preset's step count) is skipped, an interrupted one is resumed with
   ``--resume=true``. Replay is built with ``ReplayPolicy.from_dataset`` (nothing to train).
3. **eval**: every (policy, condition, position, seed) trial not yet in ``out/trials.jsonl`` runs in closed
   loop (:mod:`lerobot_tact.evaluation`), ``jobs`` processes in parallel; each finished trial is appended and
   flushed by the parent process, so a killed run loses only the trials in flight.
4. **report**: ``summary.csv``, ``results.md`` and the plots (:mod:`lerobot_tact.study_plots`).

Two studies share the pipeline (``Preset.task``): the appendix's reorientation study (positions x conditions
A-F) and the lift study of the paper's Table I (one policy per modality set, trained on 9 demonstrations per
seen box width, evaluated on the three seen widths and an unseen one).
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import json
import math
import multiprocessing as mp
import os
import pathlib
import time
from collections import defaultdict
from collections.abc import Iterable
from itertools import pairwise

from lerobot_tact.envs.registration import TASK_GYM_IDS
from lerobot_tact.envs.scene import LIFT_BOX_WIDTHS
from lerobot_tact.envs.timing import DEFAULT_CONTROL_HZ, check_control_hz
from lerobot_tact.errors import TactError
from lerobot_tact.training import (
    IMAGENET_BACKBONE,
    build_replay,
    checkpoint_dir,
    ensure_backbone_weights,
    lerobot_train,
    trained_steps,
)

STUDY_TASKS: dict[str, tuple[str, str]] = {
    "reorient": (TASK_GYM_IDS["reorient"], "local/kaleido_box_reorient"),
    "lift": (TASK_GYM_IDS["lift"], "local/kaleido_box_lift"),
}
"""Study task -> (env task, dataset repo id)."""

EVAL_POSITIONS = tuple(round(-0.2 + 0.02 * i, 2) for i in range(21))
"""The paper's 21 evaluation positions p = -0.2..0.2 step 0.02 [m]."""

TRAIN_POSITIONS = (-0.1, 0.0, 0.1)
"""Positions of the demonstrations [m] (10 each in the paper)."""

LIFT_UNSEEN_WIDTH = 0.35
"""The lift study's unseen box width [m]: between the paper's medium (0.27) and small (0.44) boxes."""

LIFT_TRAIN_POSITIONS = (-0.04, 0.0, 0.04)
"""Lift demonstrations' box positions [m]: 9 at each, 3 per seen width (the paper placed boxes at random)."""

LIFT_EVAL_POSITIONS = tuple(round(-0.04 + 0.01 * i, 2) for i in range(9))
"""Lift evaluation positions [m]: -0.04..0.04 step 0.01, the training positions and six between them.

More positions rather than more seeds: with every reset option given, a deterministic policy's trial does not
depend on the env seed (only Replay's episode choice does), so a second seed would repeat the first.
"""

POLICIES: dict[str, tuple[str, ...] | None] = {
    "tact": ("--policy.type=tact", "--policy.variant=tact"),
    "tact_wo_vision": ("--policy.type=tact", "--policy.variant=tact_wo_vision"),
    "tact_wo_tactile": ("--policy.type=tact", "--policy.variant=tact_wo_tactile"),
    "tact_gcn1": ("--policy.type=tact", "--policy.variant=tact_gcn1"),
    "tact_gcn2": ("--policy.type=tact", "--policy.variant=tact_gcn2"),
    "tact_gcn3": ("--policy.type=tact", "--policy.variant=tact_gcn3"),
    "replay": None,
}
"""The study's policies: ``lerobot-train`` arguments, or None for Replay (built from the dataset)."""


@dataclasses.dataclass(frozen=True)
class Condition:
    """An evaluation condition: env reset options, the fraction of demos trained on, its study task."""

    group: str
    label: str
    options: dict = dataclasses.field(default_factory=dict)
    data_fraction: float = 1.0
    task: str = "reorient"


CONDITIONS: dict[str, Condition] = {
    "baseline": Condition("baseline", "baseline"),
    **{f"data_{pct}": Condition("data", f"{pct} %", data_fraction=pct / 100) for pct in (80, 60, 40, 20)},
    **{f"size_{d:+d}": Condition("size", f"{d:+d} %", {"size_scale": 1 + d / 100}) for d in (8, 4, -4, -8)},
    "texture_checker_yellow": Condition("texture", "yellow checker", {"texture": "checker_yellow"}),
    "texture_checker_red": Condition("texture", "red checker", {"texture": "checker_red"}),
    "admittance_off": Condition("admittance", "off", {"admittance": False}),
    **{
        f"lift_{name}": Condition("lift size", f"{name} ({width} m)", {"box_width": width}, task="lift")
        for name, width in (*LIFT_BOX_WIDTHS.items(), ("unseen", LIFT_UNSEEN_WIDTH))
    },
}
"""The paper's conditions: reorientation (Fig. sim-result C-F) and lift box widths (Table I).

``baseline`` is data 100 %, size 0 %, sponge, admittance on. The lift conditions are the paper's small /
medium / large boxes (seen in training) and an unseen width between medium and small.
"""


def task_conditions(task: str) -> tuple[str, ...]:
    """The keys of :data:`CONDITIONS` that belong to study ``task``, in their order."""
    return tuple(c for c, cond in CONDITIONS.items() if cond.task == task)


@dataclasses.dataclass(frozen=True)
class Preset:
    """What a study run does: which policies, conditions and positions, and how each policy is trained.

    Attributes:
        name: preset name (``quick``, ``paper``, ``lift_quick``, ``lift_paper``, or a custom one in tests).
        policies: keys of :data:`POLICIES`.
        conditions: keys of :data:`CONDITIONS`.
        positions: evaluation box positions [m].
        seeds: evaluation seeds per (policy, condition, position).
        train_positions: box positions of the demonstrations [m].
        episodes_per_position: demonstrations per training position.
        steps: ``lerobot-train`` steps per policy.
        batch_size: training batch size.
        size: TACT model size preset (``paper``, ``cpu_small``, ``tiny``).
        lr: learning rate (transformer and backbone).
        pretrained_backbone: ImageNet ResNet18 weights (needs network on first use) or from scratch.
        max_episode_steps: evaluation episode cap [env steps of 0.1 s].
        train_seed: ``lerobot-train`` seed.
        task: study task, a key of :data:`STUDY_TASKS` (every condition must belong to it).
        train_widths: lift only: box widths [m] cycled over each position's demonstrations.
        train_position_jitter: each demonstration's box is placed up to this far [m] from its nominal
            training position (uniform), as a human placing it by hand would; 0: exactly at the position.
        control_hz: the env's whole-body controller rate [Hz] for the recording and the evaluation (500, the
            paper's, by default; see ``KaleidoBoxEnv``).
    """

    name: str
    policies: tuple[str, ...]
    conditions: tuple[str, ...]
    positions: tuple[float, ...] = EVAL_POSITIONS
    seeds: tuple[int, ...] = (0,)
    train_positions: tuple[float, ...] = TRAIN_POSITIONS
    episodes_per_position: int = 10
    steps: int = 2000
    batch_size: int = 8
    size: str = "cpu_small"
    lr: float = 1e-4
    pretrained_backbone: bool = False
    max_episode_steps: int = 120
    train_seed: int = 1000
    task: str = "reorient"
    train_widths: tuple[float, ...] | None = None
    train_position_jitter: float = 0.0
    control_hz: int = DEFAULT_CONTROL_HZ

    def __post_init__(self):
        check_control_hz(self.control_hz)
        if self.task not in STUDY_TASKS:
            raise TactError(f"unknown study task {self.task!r}; valid: {', '.join(STUDY_TASKS)}")
        bad = [p for p in self.policies if p not in POLICIES]
        if bad:
            raise TactError(f"unknown policies {bad}; valid: {', '.join(POLICIES)}")
        bad = [c for c in self.conditions if c not in CONDITIONS]
        if bad:
            raise TactError(f"unknown conditions {bad}; valid: {', '.join(CONDITIONS)}")
        bad = [c for c in self.conditions if CONDITIONS[c].task != self.task]
        if bad:
            valid = ", ".join(task_conditions(self.task))
            raise TactError(f"conditions {bad} are not {self.task} conditions; valid: {valid}")
        if self.train_widths is not None and self.task != "lift":
            raise TactError(f"train_widths {self.train_widths} applies to the lift study only")
        ordered = sorted(self.train_positions)
        limit = min((b - a for a, b in pairwise(ordered)), default=math.inf) / 2
        if not 0.0 <= self.train_position_jitter < limit:
            raise TactError(
                f"train_position_jitter {self.train_position_jitter} m must be >= 0 and below half the "
                f"spacing of train_positions {list(self.train_positions)} ({limit:g} m), so that every "
                f"demonstration stays nearest to its own position"
            )
        if self.steps < 1 or self.batch_size < 1 or self.episodes_per_position < 1:
            raise TactError(
                f"steps {self.steps}, batch_size {self.batch_size} and episodes_per_position "
                f"{self.episodes_per_position} must all be >= 1"
            )


_LIFT_QUICK = Preset(
    name="lift_quick",
    task="lift",
    policies=("tact", "tact_wo_vision", "tact_wo_tactile", "replay"),
    conditions=("lift_small", "lift_medium", "lift_large", "lift_unseen"),
    positions=LIFT_EVAL_POSITIONS,
    train_positions=LIFT_TRAIN_POSITIONS,
    episodes_per_position=9,
    train_widths=tuple(LIFT_BOX_WIDTHS.values()),
    max_episode_steps=150,
)

PRESETS: dict[str, Preset] = {
    # The seven policies; baseline, texture and admittance-off conditions; 2000 steps of a small model from
    # scratch (about 2 h 15 min on 2 CPU cores, estimated from measured stage times). Each demo's box is
    # placed up to 4 cm from its position: with boxes at exactly three positions the vision (from scratch)
    # learned three modes and sent the arms to the nearest one (TACT 52 % without jitter, 71 % with).
    "quick": Preset(
        name="quick",
        policies=tuple(POLICIES),
        conditions=("baseline", "texture_checker_yellow", "texture_checker_red", "admittance_off"),
        train_position_jitter=0.04,
    ),
    # The full design of the paper's appendix: long on a CPU, practical on one GPU.
    "paper": Preset(
        name="paper",
        policies=tuple(POLICIES),
        conditions=task_conditions("reorient"),
        steps=50_000,
        batch_size=8,
        size="paper",
        lr=1e-5,
        pretrained_backbone=True,
        max_episode_steps=150,
    ),
    # The paper's Table I in simulation: 27 lift demonstrations (9 per seen width), four policies, the three
    # seen widths and an unseen one at 9 positions. About 40 min on 2 CPU cores (36 min of stages measured).
    "lift_quick": _LIFT_QUICK,
    # The same with the paper's training and twice as many positions.
    "lift_paper": dataclasses.replace(
        _LIFT_QUICK,
        name="lift_paper",
        positions=tuple(round(-0.04 + 0.005 * i, 3) for i in range(17)),
        steps=50_000,
        size="paper",
        lr=1e-5,
        pretrained_backbone=True,
    ),
}


# ---------------------------------------------------------------------------------------------------- plan
def train_runs(preset: Preset) -> dict[str, tuple[str, float]]:
    """Training runs needed: run name -> (policy, data fraction)."""
    runs = {}
    for policy in preset.policies:
        for cond in preset.conditions:
            frac = CONDITIONS[cond].data_fraction
            runs[run_name(policy, frac)] = (policy, frac)
    return runs


def run_name(policy: str, fraction: float) -> str:
    """``tact`` for all demonstrations, ``tact_data40`` for 40 % of them."""
    return policy if fraction == 1.0 else f"{policy}_data{round(100 * fraction)}"


def trials(preset: Preset) -> list[dict]:
    """Every trial of the preset: policy, condition, p, seed."""
    return [
        {"policy": pol, "condition": cond, "p": p, "seed": seed}
        for pol in preset.policies
        for cond in preset.conditions
        for p in preset.positions
        for seed in preset.seeds
    ]


def trial_seed(t: dict) -> int:
    """The env (and Replay episode-choice) seed of a trial.

    Distinct per position and seed, the same for every policy and condition (so Replay draws a different
    demonstration at each position).
    """
    return 1000 * int(t["seed"]) + round(100 * (float(t["p"]) + 1.0))


def trial_key(t: dict) -> tuple:
    """The identity of a trial: (policy, condition, position rounded to 4 decimals, seed)."""
    return (t["policy"], t["condition"], round(float(t["p"]), 4), int(t["seed"]))


def episode_subset(episodes: list[dict], fraction: float, positions: Iterable[float]) -> list[int]:
    """The same subset for every policy: the first ``round(fraction * n)`` demonstrations of each position."""
    by_pos = defaultdict(list)
    for e in sorted(episodes, key=lambda e: e["episode_index"]):
        by_pos[round(e["box_position"], 4)].append(e["episode_index"])
    out = []
    for p in positions:
        ids = by_pos.get(round(p, 4), [])
        out += ids[: max(1, round(fraction * len(ids)))] if ids else []
    return sorted(out)


# ---------------------------------------------------------------------------------------------------- stages
class Study:
    """One study run under ``out`` (see the module docstring).

    Args:
        preset: what to run.
        out: output folder (everything, including the dataset, lives under it).
        jobs: parallel evaluation processes.
        log: a print-like callable for progress lines.
    """

    def __init__(self, preset: Preset, out: str | os.PathLike, jobs: int = 1, log=print):
        if jobs < 1:
            raise TactError(f"jobs must be >= 1, got {jobs}")
        self.preset = preset
        self.out = pathlib.Path(out)
        self.jobs = jobs
        self.log = log
        self.env_task, self.repo_id = STUDY_TASKS[preset.task]
        self.data_root = self.out / "data" / self.repo_id.split("/")[-1]
        self.trials_path = self.out / "trials.jsonl"

    # -------------------------------------------------------------- record
    def record(self) -> None:
        """Record (or top up) the demonstrations."""
        from lerobot_tact.recording import record

        widths = self.preset.train_widths
        s = record(
            self.env_task,
            list(self.preset.train_positions),
            self.preset.episodes_per_position,
            self.repo_id,
            self.data_root,
            seed=0,
            box_widths=list(widths) if widths else None,
            position_jitter=self.preset.train_position_jitter,
            env_kwargs={"control_hz": self.preset.control_hz},
        )
        self.log(f"[record] {s.kept} new demonstrations ({s.rejected} rejected) in {s.seconds:.0f} s")

    def episodes(self) -> list[dict]:
        """The recorded demonstrations' metadata (``meta/tact_episodes.jsonl``), one dict per episode."""
        from lerobot_tact.recording import read_episode_meta

        episodes = read_episode_meta(self.data_root)
        if not episodes:
            raise TactError(f"no demonstrations at {self.data_root}: run the record stage first")
        return episodes

    # -------------------------------------------------------------- train
    def checkpoint(self, run: str) -> pathlib.Path:
        """The final checkpoint folder of a training run."""
        return checkpoint_dir(self.out / "train" / run)

    def train(self) -> None:
        """Train (or resume, or skip) every run of the preset."""
        for run, (policy, frac) in train_runs(self.preset).items():
            if self._finished(run):
                self.log(f"[train] {run}: done, skipped")
                continue
            ids = episode_subset(self.episodes(), frac, self.preset.train_positions)
            t0 = time.perf_counter()
            if POLICIES[policy] is None:
                self._build_replay(run, ids)
            else:
                self._lerobot_train(run, policy, ids)
            self.log(f"[train] {run}: {len(ids)} demonstrations, {time.perf_counter() - t0:.0f} s")

    def _runs_to_train(self) -> list[str]:
        """The ``lerobot-train`` runs not finished yet (Replay builds need no training)."""
        runs = train_runs(self.preset).items()
        return [r for r, (policy, _) in runs if POLICIES[policy] is not None and not self._finished(r)]

    def _finished(self, run: str) -> bool:
        if POLICIES[train_runs(self.preset)[run][0]] is None:
            return (self.checkpoint(run) / "config.json").is_file()
        return trained_steps(self.out / "train" / run) >= self.preset.steps

    def train_args(self, policy: str, episodes: list[int]) -> list[str]:
        """The ``lerobot-train`` arguments of a run (``--steps`` and ``--output_dir`` are added when run)."""
        p = self.preset
        return [
            *POLICIES[policy],
            f"--policy.size={p.size}",
            f"--policy.optimizer_lr={p.lr}",
            f"--policy.optimizer_lr_backbone={p.lr}",
            "--policy.pretrained_backbone_weights="
            + (IMAGENET_BACKBONE if p.pretrained_backbone else "null"),
            "--policy.push_to_hub=false",
            f"--dataset.repo_id={self.repo_id}",
            f"--dataset.root={self.data_root}",
            f"--dataset.episodes=[{','.join(map(str, episodes))}]",
            f"--batch_size={p.batch_size}",
            f"--save_freq={max(1, min(p.steps, 1000))}",
            f"--log_freq={max(1, min(p.steps, 100))}",
            f"--seed={p.train_seed}",
            "--num_workers=1",
            "--wandb.enable=false",
        ]

    def _lerobot_train(self, run: str, policy: str, episodes: list[int]) -> None:
        lerobot_train(
            self.out / "train" / run,
            self.train_args(policy, episodes),
            self.preset.steps,
            self.out / "train" / f"{run}.log",
        )

    def _build_replay(self, run: str, episodes: list[int]) -> None:
        seed = self.preset.train_seed
        build_replay(self.checkpoint(run), self.repo_id, self.data_root, episodes, seed=seed)

    # -------------------------------------------------------------- eval
    def done_trials(self) -> dict[tuple, dict]:
        """Finished trials by key (a torn last line from a killed run is ignored)."""
        done = {}
        if self.trials_path.is_file():
            for line in self.trials_path.read_text().splitlines():
                try:
                    rec = json.loads(line)
                except json.JSONDecodeError:
                    continue
                done[trial_key(rec)] = rec
        return done

    def evaluate(self) -> None:
        """Run every trial not yet recorded; results appended to ``trials.jsonl`` as they finish."""
        done = self.done_trials()
        todo = [t for t in trials(self.preset) if trial_key(t) not in done]
        self.log(f"[eval] {len(done)} trials done, {len(todo)} to run with {self.jobs} job(s)")
        if not todo:
            return
        work, p = [], self.preset
        for t in todo:
            cond = CONDITIONS[t["condition"]]
            ckpt = str(self.checkpoint(run_name(t["policy"], cond.data_fraction)))
            work.append((ckpt, self.env_task, t, cond.options, p.max_episode_steps, p.name, p.control_hz))
        self.trials_path.parent.mkdir(parents=True, exist_ok=True)
        _drop_torn_tail(self.trials_path)
        t0 = time.perf_counter()
        with open(self.trials_path, "a") as f:
            for i, rec in enumerate(_map(_run_trial, work, self.jobs), 1):
                f.write(json.dumps(rec) + "\n")
                f.flush()
                if i % 10 == 0 or i == len(work):
                    self.log(f"[eval] {i}/{len(work)} trials, {time.perf_counter() - t0:.0f} s")

    # -------------------------------------------------------------- report
    def report(self) -> pathlib.Path:
        """Write ``summary.csv``, ``results.md`` and the plots; returns the markdown path."""
        from lerobot_tact import study_plots

        records = list(self.done_trials().values())
        rows = summarize(records)
        with open(self.out / "summary.csv", "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=list(SUMMARY_FIELDS))
            w.writeheader()
            w.writerows(rows)
        plots = study_plots.plot_all(records, self.out / "plots", order=list(POLICIES))
        md = self.out / "results.md"
        md.write_text(markdown(self.preset, rows, records, plots, self.out))
        return md

    def run(self, stages: Iterable[str] = ("record", "train", "eval", "report")) -> None:
        """Run ``stages`` in pipeline order (unknown names raise), after writing ``out/preset.json``."""
        stages = list(stages)
        bad = [s for s in stages if s not in STAGES]
        if bad:
            raise TactError(f"unknown stages {bad}; valid: {', '.join(STAGES)}")
        if "train" in stages and self.preset.pretrained_backbone and self._runs_to_train():
            ensure_backbone_weights()  # offline: fail before the recording, not after it
        self._check_control_rate()
        self.out.mkdir(parents=True, exist_ok=True)
        (self.out / "preset.json").write_text(json.dumps(dataclasses.asdict(self.preset), indent=1))
        for s in STAGES:
            if s in stages:
                getattr(self, {"eval": "evaluate"}.get(s, s))()

    def _check_control_rate(self) -> None:
        """One controller rate per output folder: demos, policies and trials of another rate do not mix."""
        path = self.out / "preset.json"
        if not path.is_file():
            return
        before = json.loads(path.read_text()).get("control_hz", DEFAULT_CONTROL_HZ)  # older runs: 500 Hz
        if before != self.preset.control_hz:
            raise TactError(
                f"{self.out} holds a study run with control_hz {before} [Hz], not {self.preset.control_hz}:"
                " use the same rate or another output folder"
            )


STAGES = ("record", "train", "eval", "report")


def _drop_torn_tail(path: pathlib.Path) -> None:
    """Cut a last line without its newline (a trial killed while being written), so appends start clean."""
    if not path.is_file():
        return
    data = path.read_bytes()
    if data and not data.endswith(b"\n"):
        path.write_bytes(data[: data.rfind(b"\n") + 1])


SUMMARY_FIELDS = ("policy", "condition", "trials", "successes", "success_rate", "falls")


def summarize(records: list[dict]) -> list[dict]:
    """Per (policy, condition): trials, successes, success rate, falls."""
    acc: dict[tuple, list[int]] = defaultdict(lambda: [0, 0, 0])
    for r in records:
        a = acc[(r["policy"], r["condition"])]
        a[0] += 1
        a[1] += bool(r["success"])
        a[2] += bool(r["fall"])
    order = {p: i for i, p in enumerate(POLICIES)}
    corder = {c: i for i, c in enumerate(CONDITIONS)}
    rows = []
    for (pol, cond), (n, s, falls) in sorted(
        acc.items(), key=lambda kv: (order.get(kv[0][0], 99), corder.get(kv[0][1], 99))
    ):
        rows.append(
            {
                "policy": pol,
                "condition": cond,
                "trials": n,
                "successes": s,
                "success_rate": round(s / n, 4),
                "falls": falls,
            }
        )
    return rows


def markdown(preset: Preset, rows: list[dict], records: list[dict], plots: list[pathlib.Path], out) -> str:
    """A results table (success % per policy and condition), falls per policy, the preset and the plots."""
    policies = list(dict.fromkeys(r["policy"] for r in rows))
    conds = list(dict.fromkeys(r["condition"] for r in rows))
    cell = {(r["policy"], r["condition"]): r for r in rows}
    widths = f" (box widths {list(preset.train_widths)} m in turn)" if preset.train_widths else ""
    j = preset.train_position_jitter
    jitter = f", each box placed uniformly within +-{j:g} m of its position" if j else ""
    lines = [
        f"# Study `{preset.name}` ({STUDY_TASKS[preset.task][0]})",
        "",
        f"Training: {preset.steps} steps, batch {preset.batch_size}, model size `{preset.size}`, "
        f"lr {preset.lr}, ImageNet backbone {'yes' if preset.pretrained_backbone else 'no (from scratch)'}, "
        f"seed {preset.train_seed}; {preset.episodes_per_position} demos at each of "
        f"p = {list(preset.train_positions)}{widths}{jitter}. "
        f"Evaluation: {len(preset.positions)} positions x seeds {list(preset.seeds)}, episodes capped at "
        f"{preset.max_episode_steps} steps. Whole-body controller at {preset.control_hz} Hz.",
        "",
        "Success rate [%] (successes / trials):",
        "",
        "| policy | " + " | ".join(conds) + " | total | falls |",
        "|---|" + "---|" * (len(conds) + 2),
    ]
    for pol in policies:
        cells = []
        falls = n = wins = 0
        for c in conds:
            r = cell.get((pol, c))
            if r is None:
                cells.append("-")
                continue
            cells.append(f"{100 * r['success_rate']:.0f} ({r['successes']}/{r['trials']})")
            falls += r["falls"]
            n += r["trials"]
            wins += r["successes"]
        total = f"{100 * wins / n:.0f} ({wins}/{n})" if n else "-"
        lines.append(f"| {pol} | " + " | ".join(cells) + f" | {total} | {falls}/{n} |")
    reasons: dict[str, dict[str, int]] = defaultdict(lambda: defaultdict(int))
    for r in records:
        if not r["success"]:
            reasons[r["policy"]][r["failure_reason"] or "failed"] += 1
    if reasons:
        lines += ["", "Failure reasons:", ""]
        for pol in policies:
            if reasons.get(pol):
                lines.append(f"- {pol}: " + ", ".join(f"{k} {v}" for k, v in sorted(reasons[pol].items())))
    if plots:
        lines += [""] + [f"![{p.stem}]({p.relative_to(out)})" for p in plots]
    return "\n".join(lines) + "\n"


# ---------------------------------------------------------------------------------------------------- workers
_WORKER_CACHE: dict = {}


def _run_trial(job: tuple) -> dict:
    """Worker: load (once per process) the checkpoint and an env, run one trial."""
    from lerobot_tact.evaluation import load_policy, make_env, run_trial

    ckpt, task, t, options, max_steps, preset, control_hz = job
    if _WORKER_CACHE.get("ckpt") != ckpt:
        _WORKER_CACHE["ckpt"] = ckpt
        _WORKER_CACHE["policy"] = load_policy(ckpt)
    if _WORKER_CACHE.get("env_key") != (task, max_steps, control_hz):
        _WORKER_CACHE["env_key"] = (task, max_steps, control_hz)
        _WORKER_CACHE["env"] = make_env(task, max_episode_steps=max_steps, control_hz=control_hz)
    opts = {"box_position": float(t["p"]), "texture": "sponge", "size_scale": 1.0, "admittance": True}
    opts.update(options)
    result = run_trial(_WORKER_CACHE["env"], _WORKER_CACHE["policy"], trial_seed(t), opts)
    return {**t, "preset": preset, "control_hz": control_hz, "options": opts, **result}


def _init_worker() -> None:
    import torch

    torch.set_num_threads(1)


def _map(fn, work: list, jobs: int):
    """``map`` in this process (jobs = 1) or in ``jobs`` spawned processes, results in completion order."""
    if jobs == 1:
        yield from map(fn, work)
        return
    # One trial per task, so each result reaches the parent (and the JSONL) as soon as it is done: a kill
    # loses only the trials in flight. Tasks go out in order, and consecutive trials share a checkpoint, so
    # each worker still loads each policy about once (the worker caches it).
    with _single_threaded_children(), mp.get_context("spawn").Pool(jobs, initializer=_init_worker) as pool:
        yield from pool.imap_unordered(fn, work, chunksize=1)


THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
"""BLAS/OpenMP thread counts pinned to 1 in the evaluation workers (a user's own setting is kept)."""


@contextlib.contextmanager
def _single_threaded_children():
    """Spawned workers start with one BLAS/OpenMP thread each (they read it when numpy loads).

    Each worker is one of ``jobs`` processes already. Once, with other jobs running on this 2-core machine, an
    eval's two workers ran at 100 % CPU and took 815 s for a trial that takes 8 s alone; numpy's OpenBLAS
    threads oversubscribing the cores were the suspect (not proven: it did not recur when rerun). Later, other
    processes on that machine were found running under SCHED_FIFO priority 99, set from outside, which starve
    their neighbours as well; which of the two it was is not known.
    """
    saved = {k: os.environ.get(k) for k in THREAD_VARS}
    for k in THREAD_VARS:
        os.environ.setdefault(k, "1")
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
