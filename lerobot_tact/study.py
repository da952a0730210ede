"""The paper's simulation study (docs/architecture.md §8), resumable: record, train, eval, report.

Stages, each skipping what is already done under ``out``:

1. **record**: the scripted operator's demonstrations (``lerobot_tact.recording.record``, itself resumable)
   into ``out/data/<repo>``.
2. **train**: one ``lerobot-train`` run per (policy, data fraction, training seed) into
   ``out/train/<run>_seed<seed>`` (``tact_seed1000``, ``tact_data40_seed1000``); a finished run (its last
   checkpoint at the preset's step count) is skipped, an interrupted one is resumed with ``--resume=true``.
   Replay is built with ``ReplayPolicy.from_dataset`` (nothing to train), once per seed too: its episode
   choice in a trial is seeded by :func:`replay_seed`, which includes the training seed (a new draw of
   demonstrations per seed, as a new training is a new draw of weights). Every training seed uses the same
   demonstrations. A folder from before the seeds (``out/train/<run>``, one seed) is used as it
   is for the seed its checkpoint was trained with.
3. **eval**: every (policy, training seed, condition, position, seed) trial not yet in ``out/trials.jsonl``
   runs in closed loop (:mod:`lerobot_tact.evaluation`), ``jobs`` processes in parallel; each finished trial
   is appended and flushed by the parent process, so a killed run loses only the trials in flight.
4. **report**: ``summary.csv``, ``results.md`` and the plots (:mod:`lerobot_tact.study_plots`), with the
   statistics of :mod:`lerobot_tact.study_stats` (Wilson intervals, per-seed spread, paired tests of TACT
   against each other policy) and the wall time of each stage (``out/timings.jsonl``) with the hardware.

A study spreads over several runs of the same command: each stage skips what is done (see
:meth:`Study.run`), so it can be stopped and continued at any point.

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
import platform
import time
import warnings
from collections import defaultdict
from collections.abc import Iterable
from itertools import pairwise

from lerobot_tact.envs.registration import TASK_GYM_IDS
from lerobot_tact.envs.scene import LIFT_BOX_WIDTHS
from lerobot_tact.envs.timing import DEFAULT_CONTROL_HZ, check_control_hz
from lerobot_tact.errors import TactError
from lerobot_tact.study_stats import CONFIDENCE, MCNEMAR, paired_comparison, seed_spread, wilson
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
    "bag_hug": (TASK_GYM_IDS["bag_hug"], "local/kaleido_bag_hug"),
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

BAG_TRAIN_POSITIONS = (-0.1, 0.0, 0.1)
"""Positions of the bag hug's demonstrations [m]: the reorientation's (the paper's bag was placed by hand)."""

BAG_EVAL_POSITIONS = tuple(round(-0.1 + 0.05 * i, 2) for i in range(5))
"""Bag hug evaluation positions [m]: -0.1..0.1 step 0.05, the training positions and two between them (the
0.44 m wide bag leaves the arms less room to the side than the boxes)."""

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
    "bag_baseline": Condition("bag", "baseline", task="bag_hug"),
}
"""The paper's conditions: reorientation (Fig. sim-result C-F) and lift box widths (Table I).

``baseline`` is data 100 %, size 0 %, sponge, admittance on. The lift conditions are the paper's small /
medium / large boxes (seen in training) and an unseen width between medium and small. ``bag_baseline`` is the
bag hug with the bag's mass, film friction and stuffing stiffness drawn per trial (the env's draw).
"""


BASELINE_OPTIONS = ("texture", "size_scale", "admittance")
"""Reset options that every trial gives, besides its ``box_position``: the env's defaults (sponge, size 0 %,
admittance on) unless its condition sets them, whatever the env was constructed with."""


def trial_options(p: float, condition_options: dict) -> dict:
    """A trial's reset options: the box at ``p`` [m], :data:`BASELINE_OPTIONS`, then the condition's."""
    from lerobot_tact.envs.options import RESET_DEFAULTS

    return {"box_position": float(p), **{k: RESET_DEFAULTS[k] for k in BASELINE_OPTIONS}, **condition_options}


def task_conditions(task: str) -> tuple[str, ...]:
    """The keys of :data:`CONDITIONS` that belong to study ``task``, in their order."""
    return tuple(c for c, cond in CONDITIONS.items() if cond.task == task)


DEFAULT_TRAIN_SEED = 1000
"""The ``lerobot-train`` seed of every study run before training seeds were a tuple (one seed)."""

THREE_SEEDS = (1000, 1001, 1002)
"""Training seeds of the CPU-sized presets: the seed alone moved a policy by 3-5 of 21 positions."""

TRAIN_DEVICES = (None, "auto", "cpu", "cuda")
"""Allowed ``Preset.device`` values (see :class:`Preset`)."""


def resolve_train_device(device: str | None) -> str | None:
    """The ``--policy.device`` of ``Preset.device`` in this process: ``auto`` is ``cuda`` if torch sees a GPU.

    Call it where the training runs (a cluster's GPU task sees its GPU; the driver may see none).
    """
    if device != "auto":
        return device
    import torch

    return "cuda" if torch.cuda.is_available() else "cpu"


@dataclasses.dataclass(frozen=True)
class Preset:
    """What a study run does: which policies, conditions and positions, and how each policy is trained.

    Attributes:
        name: preset name (a key of :data:`PRESETS`, or a custom one in tests).
        policies: keys of :data:`POLICIES`.
        conditions: keys of :data:`CONDITIONS`.
        positions: evaluation box positions [m].
        seeds: evaluation seeds per (policy, training seed, condition, position).
        train_positions: box positions of the demonstrations [m].
        episodes_per_position: demonstrations per training position.
        steps: ``lerobot-train`` steps per policy.
        batch_size: training batch size.
        size: TACT model size preset (``paper``, ``cpu_small``, ``tiny``).
        lr: learning rate (transformer and backbone).
        pretrained_backbone: ImageNet ResNet18 weights (needs network on first use) or from scratch.
        max_episode_steps: evaluation episode cap [env steps of 0.1 s].
        train_seeds: ``lerobot-train`` seeds: every policy is trained once per seed (on the same
            demonstrations) and every run is evaluated on the same trials.
        task: study task, a key of :data:`STUDY_TASKS` (every condition must belong to it).
        train_widths: lift only: box widths [m] cycled over each position's demonstrations.
        train_position_jitter: each demonstration's box is placed up to this far [m] from its nominal
            training position (uniform), as a human placing it by hand would; 0: exactly at the position.
        control_hz: the env's whole-body controller rate [Hz] for the recording and the evaluation (500, the
            paper's, by default; see ``KaleidoBoxEnv``).
        device: torch device of ``lerobot-train`` (one of :data:`TRAIN_DEVICES`): None leaves it to LeRobot
            (no ``--policy.device``: its own choice, a GPU when it sees one); ``auto`` passes
            ``--policy.device=cuda`` where the training process sees a GPU, else ``cpu``, and
            ``--policy.use_amp=false``, which the checkpoint's config keeps, so that ``lerobot-eval`` of it
            runs without autocast (LeRobot's bf16 evaluation path is avoided); ``cpu`` / ``cuda`` pass that
            device and the same AMP setting.
            The study's own evaluation runs on the CPU whatever this is.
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
    train_seeds: tuple[int, ...] = (DEFAULT_TRAIN_SEED,)
    task: str = "reorient"
    train_widths: tuple[float, ...] | None = None
    train_position_jitter: float = 0.0
    control_hz: int = DEFAULT_CONTROL_HZ
    device: str | None = None

    def __post_init__(self):
        check_control_hz(self.control_hz)
        if self.device not in TRAIN_DEVICES:
            raise TactError(
                f"device {self.device!r} is not allowed; valid: {', '.join(map(repr, TRAIN_DEVICES))}"
            )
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
        seeds = self.train_seeds
        if (
            not seeds
            or len(set(seeds)) != len(seeds)
            or not all(isinstance(s, int) and not isinstance(s, bool) and 0 <= s < 2**31 for s in seeds)
        ):
            raise TactError(
                f"train_seeds {list(seeds)} must be one or more distinct integers in [0, 2**31), e.g. "
                f"{list(THREE_SEEDS)}"
            )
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

    @classmethod
    def from_dict(cls, d: dict) -> Preset:
        """The preset of a ``preset.json`` (:meth:`Study.run` writes it), also one written before seeds.

        Older files have a single ``train_seed`` (and may lack ``task`` or ``control_hz``: the defaults).

        Raises:
            TactError: for keys that are not fields of a preset, or invalid values.
        """
        d = dict(d)
        if "train_seed" in d:
            d.setdefault("train_seeds", [d.pop("train_seed")])
        fields = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - fields)
        if unknown:
            raise TactError(f"unknown preset fields {unknown}; valid: {', '.join(sorted(fields))}")
        return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in d.items()})


_QUICK = Preset(
    name="quick",
    policies=tuple(POLICIES),
    conditions=(
        "baseline",
        *(f"size_{d:+d}" for d in (8, 4, -4, -8)),
        "texture_checker_yellow",
        "texture_checker_red",
        "admittance_off",
    ),
    train_position_jitter=0.04,
    train_seeds=THREE_SEEDS,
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
    train_seeds=THREE_SEEDS,
)

_BAG_QUICK = Preset(
    name="bag_quick",
    task="bag_hug",
    policies=("tact", "tact_wo_vision", "tact_wo_tactile", "replay"),
    conditions=("bag_baseline",),
    positions=BAG_EVAL_POSITIONS,
    seeds=(500, 501, 502, 503),
    train_positions=BAG_TRAIN_POSITIONS,
    episodes_per_position=3,
    train_position_jitter=0.03,
    max_episode_steps=300,
    train_seeds=THREE_SEEDS,
)

PRESETS: dict[str, Preset] = {
    # Fig. sim-result A, B, D, E, F on a CPU: the seven policies, three training seeds; the baseline, the
    # box sizes -8..+8 % (evaluation only: the policies trained on the original box), both checker textures,
    # admittance off; 2000 steps of a small model from scratch. Each demo's box is placed up to 4 cm from its
    # position: with boxes at exactly three positions the vision (from scratch) learned three modes and sent
    # the arms to the nearest one (TACT 52 % without jitter, 71 % with). Cost on 2 CPU cores, from the
    # measured stage times (docs/results/quick): record about 2 min; train about 72 min per seed (TACT,
    # w/o tactile and the GCNs about 800 s each, w/o vision about 310 s, Replay seconds), 3.6 h for three;
    # evaluate 3528 trials (7 x 3 x 8 x 21) at about 5 s each with 2 jobs, 4.9 h (A, B, E, F alone 2.5 h,
    # D 2.5 h more): about 8.5 h in all, which a rerun of the same command continues where it stopped
    # (``--conditions`` evaluates a subset first).
    "quick": _QUICK,
    # Fig. sim-result C on a CPU: TACT, w/o vision, w/o tactile and Replay trained on 100 / 80 / 60 / 40 % of
    # the 30 demonstrations (the first of each position's), one training seed (per fraction), the baseline
    # condition. Cost on 2 CPU cores: record about 2 min; 12 lerobot-train runs (a fraction trains the same
    # 2000 steps: TACT and w/o tactile about 800 s, w/o vision about 310 s per fraction), 2.1 h; 336 trials,
    # about 28 min with 2 jobs: about 2.6 h (each further seed: about 2.5 h more).
    "quick_data": dataclasses.replace(
        _QUICK,
        name="quick_data",
        policies=("tact", "tact_wo_vision", "tact_wo_tactile", "replay"),
        conditions=("baseline", "data_80", "data_60", "data_40"),
        train_seeds=(DEFAULT_TRAIN_SEED,),
    ),
    # The full design of the paper's appendix, one training seed: long on a CPU, practical on one GPU.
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
        device="auto",  # lerobot-train on cuda where the trainer sees a GPU, AMP off
    ),
    # The paper's Table I in simulation: 27 lift demonstrations (9 per seen width), four policies, three
    # training seeds, the three seen widths and an unseen one at 9 positions. Cost on 2 CPU cores, from the
    # measured stage times (docs/results/lift_quick*): record 3-5 min; train about 71 min per seed (TACT
    # about 2000 s, w/o tactile 1400 s, w/o vision 900 s, Replay seconds), 3.6 h for three; evaluate 432
    # trials (4 x 3 x 4 x 9) at about 5 s each with 2 jobs, 37 min: about 4.3 h in all.
    "lift_quick": _LIFT_QUICK,
    # The same with the paper's training, one training seed, and twice as many positions.
    "lift_paper": dataclasses.replace(
        _LIFT_QUICK,
        name="lift_paper",
        positions=tuple(round(-0.04 + 0.005 * i, 3) for i in range(17)),
        steps=50_000,
        size="paper",
        lr=1e-5,
        pretrained_backbone=True,
        train_seeds=(DEFAULT_TRAIN_SEED,),
        device="auto",
    ),
    # The paper's plastic bag held with both arms and the chest (Sec. V), in simulation: 9 demonstrations
    # (the paper took 8 per motion; 3 at each of three positions, each placed up to 3 cm off by hand), TACT,
    # w/o vision, w/o tactile and Replay, three training seeds of the same 2000 steps, 20 trials a
    # checkpoint (5 positions x 4 seeds, none a demonstration's: each seed draws the bag's mass, film friction
    # and stuffing, which the camera cannot see). Cost on 2 CPU cores (docs/results/bag_quick_v1): record
    # about 2 min; train about 30 min per seed (TACT and w/o tactile about 700 s each, w/o vision 310 s,
    # Replay seconds); evaluate 240 trials at about 5 s each with 2 jobs, 21 min: about 2 h in all.
    "bag_quick": _BAG_QUICK,
}


# ---------------------------------------------------------------------------------------------------- plan
def train_runs(preset: Preset) -> dict[str, tuple[str, float]]:
    """Training runs needed per training seed: run name -> (policy, data fraction)."""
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
    """Every trial of the preset: policy, train_seed, condition, p, seed (a checkpoint's trials together)."""
    return [
        {"policy": pol, "train_seed": ts, "condition": cond, "p": p, "seed": seed}
        for pol in preset.policies
        for ts in preset.train_seeds
        for cond in preset.conditions
        for p in preset.positions
        for seed in preset.seeds
    ]


def trial_seed(t: dict) -> int:
    """The env seed of a trial: one per position and evaluation seed, shared by all policies and seeds.

    The env draws what the study leaves unset from it (the box's mass, friction and sponge stiffness since
    v5), so every policy and every training seed meets the same boxes: the trials pair up, and the spread
    between training seeds is the training's alone.
    """
    return 1000 * int(t["seed"]) + round(100 * (float(t["p"]) + 1.0))


def replay_seed(train_seed: int, env_seed: int) -> int:
    """The seed of Replay's episode choice in a trial: the env seed mixed with the training seed.

    ``run_trial`` seeds Replay with the env seed, which is the same for every training seed; mixing the
    training seed in (``numpy.random.SeedSequence``) makes each seed's Replay a new draw of demonstrations.
    """
    import numpy as np

    return int(np.random.SeedSequence([int(train_seed), int(env_seed)]).generate_state(1)[0])


def trial_key(t: dict) -> tuple:
    """The identity of a trial: (policy, train seed, condition, position rounded to 4 decimals, seed)."""
    return (t["policy"], int(t["train_seed"]), t["condition"], round(float(t["p"]), 4), int(t["seed"]))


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


@dataclasses.dataclass(frozen=True)
class TrialJob:
    """One trial for an evaluation worker (:meth:`Study.trial_job`; a local process or a Ray task).

    Attributes:
        checkpoint: the policy's checkpoint folder.
        env_task: the gym task (``KaleidoBoxReorient-v8``).
        trial: the trial (one of :func:`trials`).
        options: the env's reset options of the trial (:func:`trial_options`).
        max_episode_steps: the episode cap [env steps of 0.1 s].
        preset: the preset's name, written into the trial's record.
        control_hz: the env's whole-body controller rate [Hz].
    """

    checkpoint: str
    env_task: str
    trial: dict
    options: dict
    max_episode_steps: int
    preset: str
    control_hz: int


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
        self.timings_path = self.out / "timings.jsonl"
        self.legacy_train_seed = _legacy_train_seed(self.out)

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
        if s.kept or s.rejected:
            self._time("record", s.seconds, kept=s.kept, rejected=s.rejected)

    def episodes(self) -> list[dict]:
        """The recorded demonstrations' metadata (``meta/tact_episodes.jsonl``), one dict per episode."""
        from lerobot_tact.recording import read_episode_meta

        episodes = read_episode_meta(self.data_root)
        if not episodes:
            raise TactError(f"no demonstrations at {self.data_root}: run the record stage first")
        return episodes

    # -------------------------------------------------------------- train
    def run_dir(self, run: str, train_seed: int) -> pathlib.Path:
        """The training folder of ``run`` (see :func:`run_name`) with ``train_seed``.

        ``train/<run>_seed<seed>``; a folder from before the seeds, ``train/<run>``, holding a checkpoint
        trained with ``train_seed`` (its ``train_config.json``, or Replay's ``config.json``, says which) is
        used as it is (finished: skipped; interrupted: resumed in place), unless the new folder exists.
        """
        new = self.out / "train" / f"{run}_seed{train_seed}"
        old = self.out / "train" / run
        if not new.exists() and _checkpoint_seed(old) == train_seed:
            return old
        return new

    def checkpoint(self, run: str, train_seed: int) -> pathlib.Path:
        """The final checkpoint folder of a training run."""
        return checkpoint_dir(self.run_dir(run, train_seed))

    def train(self) -> None:
        """Train (or resume, or skip) every run of the preset, one training seed after the other."""
        episodes = None
        for seed in self.preset.train_seeds:
            for run in train_runs(self.preset):
                if self._finished(run, seed):
                    self.log(f"[train] {self.run_dir(run, seed).name}: done, skipped")
                    continue
                episodes = episodes or self.episodes()
                self._append_timing(self.train_run(run, seed, episodes))

    def train_run(
        self, run: str, train_seed: int, episodes: list[dict] | None = None, die_with_parent: bool = False
    ) -> dict:
        """Train (or resume) one run, or build its Replay, here; returns its ``timings.jsonl`` line.

        The line (:func:`timing_record`) names this host; the caller appends it. ``episodes``: the
        demonstrations' metadata (read when None). ``die_with_parent``: the ``lerobot-train`` subprocess is
        killed when this process dies (see :func:`lerobot_tact.training.lerobot_train`).
        """
        policy, frac = train_runs(self.preset)[run]
        folder = self.run_dir(run, train_seed)
        ids = episode_subset(episodes or self.episodes(), frac, self.preset.train_positions)
        before = trained_steps(folder)
        t0 = time.perf_counter()
        if POLICIES[policy] is None:
            self._build_replay(run, ids, train_seed)
        else:
            self._lerobot_train(run, policy, ids, train_seed, die_with_parent)
        dt = time.perf_counter() - t0
        self.log(f"[train] {folder.name}: {len(ids)} demonstrations, {dt:.0f} s")
        return timing_record(
            "train",
            dt,
            run=folder.name,
            policy=policy,
            train_seed=train_seed,
            demonstrations=len(ids),
            steps_from=before,
            steps_to=trained_steps(folder),
            device=_device_name(_policy_device(checkpoint_dir(folder))),
        )

    def unfinished_runs(self, replay: bool = True) -> list[tuple[str, int]]:
        """The (run, training seed) pairs not finished yet, seed after seed, in :func:`train_runs` order.

        Args:
            replay: include the Replay builds; False: only the ``lerobot-train`` runs.
        """
        runs = train_runs(self.preset).items()
        return [
            (r, s)
            for s in self.preset.train_seeds
            for r, (policy, _) in runs
            if (replay or POLICIES[policy] is not None) and not self._finished(r, s)
        ]

    def _finished(self, run: str, train_seed: int) -> bool:
        folder = self.run_dir(run, train_seed)
        if POLICIES[train_runs(self.preset)[run][0]] is None:
            return (checkpoint_dir(folder) / "config.json").is_file()
        return trained_steps(folder) >= self.preset.steps

    def train_args(self, policy: str, episodes: list[int], train_seed: int) -> list[str]:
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
            f"--seed={train_seed}",
            "--num_workers=1",
            "--wandb.enable=false",
            *_device_args(p.device),
        ]

    def _lerobot_train(
        self, run: str, policy: str, episodes: list[int], train_seed: int, die_with_parent: bool = False
    ) -> None:
        folder = self.run_dir(run, train_seed)
        lerobot_train(
            folder,
            self.train_args(policy, episodes, train_seed),
            self.preset.steps,
            folder.parent / f"{folder.name}.log",
            die_with_parent=die_with_parent,
        )

    def _build_replay(self, run: str, episodes: list[int], train_seed: int) -> None:
        build_replay(
            self.checkpoint(run, train_seed), self.repo_id, self.data_root, episodes, seed=train_seed
        )

    # -------------------------------------------------------------- eval
    def done_trials(self) -> dict[tuple, dict]:
        """Finished trials by key (a torn last line from a killed run is ignored).

        A trial recorded before the seeds (no ``train_seed``) belongs to the folder's one training seed.
        """
        done = {}
        for rec in _read_jsonl(self.trials_path):
            rec.setdefault("train_seed", self.legacy_train_seed)
            done[trial_key(rec)] = rec
        return done

    def pending_trials(self) -> tuple[dict[tuple, dict], list[dict]]:
        """The finished trials (:meth:`done_trials`) and the preset's trials not among them, in plan order."""
        done = self.done_trials()
        return done, [t for t in trials(self.preset) if trial_key(t) not in done]

    def evaluate(self) -> None:
        """Run every trial not yet recorded; results appended to ``trials.jsonl`` as they finish."""
        done, todo = self.pending_trials()
        self.log(f"[eval] {len(done)} trials done, {len(todo)} to run with {self.jobs} job(s)")
        if not todo:
            return
        work = [self.trial_job(t) for t in todo]
        self.trials_path.parent.mkdir(parents=True, exist_ok=True)
        _drop_torn_tail(self.trials_path)
        t0 = time.perf_counter()
        i = 0
        try:
            with open(self.trials_path, "a") as f:
                for i, rec in enumerate(_map(_run_trial, work, self.jobs), 1):
                    f.write(json.dumps(rec) + "\n")
                    f.flush()
                    os.fsync(f.fileno())  # the finished trial survives power loss too (ms, a trial takes s)
                    if i % 10 == 0 or i == len(work):
                        self.log(f"[eval] {i}/{len(work)} trials, {time.perf_counter() - t0:.0f} s")
        finally:
            if i:  # also when stopped part way: the trials written so far and their time
                self._time("eval", time.perf_counter() - t0, trials=i, jobs=self.jobs, device="cpu")

    def trial_job(self, t: dict) -> TrialJob:
        """The evaluation worker's (``_run_trial``) job for trial ``t`` (one of :func:`trials`)."""
        p, cond = self.preset, CONDITIONS[t["condition"]]
        return TrialJob(
            checkpoint=str(self.checkpoint(run_name(t["policy"], cond.data_fraction), t["train_seed"])),
            env_task=self.env_task,
            trial=t,
            options=trial_options(t["p"], cond.options),
            max_episode_steps=p.max_episode_steps,
            preset=p.name,
            control_hz=p.control_hz,
        )

    # -------------------------------------------------------------- report
    def timings(self) -> list[dict]:
        """The stage times recorded so far (``timings.jsonl``, one line per stage run)."""
        return _read_jsonl(self.timings_path)

    def report(self) -> pathlib.Path:
        """Write ``summary.csv``, ``results.md`` and the plots; returns the markdown path.

        Reads only ``trials.jsonl`` and ``timings.jsonl``, so it also renders a folder of an older run.
        """
        from lerobot_tact import study_plots

        records = list(self.done_trials().values())
        rows = summarize(records)
        self.out.mkdir(parents=True, exist_ok=True)
        with open(self.out / "summary.csv", "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=list(SUMMARY_FIELDS))
            w.writeheader()
            w.writerows(rows)
        plots = study_plots.plot_all(records, self.out / "plots", order=list(POLICIES))
        md = self.out / "results.md"
        md.write_text(markdown(self.preset, rows, records, plots, self.out, self.timings()))
        return md

    def run(self, stages: Iterable[str] = ("record", "train", "eval", "report")) -> None:
        """Run ``stages`` in pipeline order (unknown names raise), after writing ``out/preset.json``.

        Trials of an older run in ``out`` (without ``train_seed``) get their folder's training seed written
        into ``trials.jsonl`` first (a rewrite of the file to a temporary one, then a rename).
        """
        stages = self.prepare(stages)
        for s in STAGES:
            if s in stages:
                getattr(self, {"eval": "evaluate"}.get(s, s))()

    def prepare(self, stages: Iterable[str]) -> list[str]:
        """What :meth:`run` does before the stages; returns ``stages`` as a list.

        Checks the stage names, the ImageNet weights (when a run still has to train from them) and the
        folder's controller rate, writes the older trials' training seed in and ``out/preset.json``.
        """
        stages = list(stages)
        bad = [s for s in stages if s not in STAGES]
        if bad:
            raise TactError(f"unknown stages {bad}; valid: {', '.join(STAGES)}")
        if "train" in stages and self.preset.pretrained_backbone and self.unfinished_runs(replay=False):
            ensure_backbone_weights()  # offline: fail before the recording, not after it
        self._check_control_rate()
        self.out.mkdir(parents=True, exist_ok=True)
        self._add_legacy_train_seed()
        (self.out / "preset.json").write_text(json.dumps(self._folder_preset(), indent=1))
        return stages

    def _folder_preset(self) -> dict:
        """``preset.json``'s content: this run's preset plus the folder's earlier seeds, policies, conditions.

        A chunk run with ``--seeds 1001`` adds 1001 to the training seeds already there, so that the
        folder's report names all of them.
        """
        d = dataclasses.asdict(self.preset)
        path = self.out / "preset.json"
        if path.is_file():
            before = Preset.from_dict(json.loads(path.read_text()))
            if before.name == self.preset.name:
                for key in ("train_seeds", "policies", "conditions"):
                    d[key] = list(dict.fromkeys([*getattr(before, key), *getattr(self.preset, key)]))
        return d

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

    def _add_legacy_train_seed(self) -> None:
        recs = _read_jsonl(self.trials_path)
        if not any("train_seed" not in r for r in recs):
            return
        tmp = self.trials_path.with_suffix(".jsonl.tmp")
        with open(tmp, "w") as f:
            for r in recs:
                f.write(json.dumps({**r, "train_seed": r.get("train_seed", self.legacy_train_seed)}) + "\n")
        os.replace(tmp, self.trials_path)
        self.log(f"[eval] {len(recs)} earlier trials: training seed {self.legacy_train_seed} written in")

    def _time(self, stage: str, seconds: float, **fields) -> None:
        """Append a stage's wall time, with the host and its load, to ``timings.jsonl``."""
        self._append_timing(timing_record(stage, seconds, **fields))

    def _append_timing(self, rec: dict) -> None:
        """Append one line (:func:`timing_record`) to ``timings.jsonl``."""
        self.out.mkdir(parents=True, exist_ok=True)
        with open(self.timings_path, "a") as f:
            f.write(json.dumps(rec) + "\n")


STAGES = ("record", "train", "eval", "report")


def timing_record(stage: str, seconds: float, **fields) -> dict:
    """A ``timings.jsonl`` line: a stage's wall time [s], its fields, this host, its load, the end time."""
    return {
        "stage": stage,
        "seconds": round(seconds, 1),
        **fields,
        "host": host_info(),
        "load_1min": round(os.getloadavg()[0], 2) if hasattr(os, "getloadavg") else None,
        "finished": time.strftime("%Y-%m-%dT%H:%M:%S"),
    }


def _device_args(device: str | None) -> list[str]:
    """``lerobot-train`` device arguments of ``Preset.device`` (none for None), resolved in this process."""
    resolved = resolve_train_device(device)
    return [] if resolved is None else [f"--policy.device={resolved}", "--policy.use_amp=false"]


def _read_jsonl(path: pathlib.Path) -> list[dict]:
    """The records of a JSONL file ([] if none); a line torn by a killed writer is skipped with a warning."""
    out = []
    if path.is_file():
        for line in path.read_text().splitlines():
            try:
                out.append(json.loads(line))
            except json.JSONDecodeError:
                warnings.warn(f"{path}: skipped a line cut off mid-write: {line[:80]!r}", stacklevel=2)
    return out


def _legacy_train_seed(out: pathlib.Path) -> int:
    """The one training seed of a run from before the seeds: its ``preset.json``'s ``train_seed``, or 1000."""
    path = out / "preset.json"
    if path.is_file():
        with contextlib.suppress(json.JSONDecodeError, ValueError, TypeError):
            return int(json.loads(path.read_text()).get("train_seed", DEFAULT_TRAIN_SEED))
    return DEFAULT_TRAIN_SEED


def _checkpoint_seed(run_dir: pathlib.Path) -> int | None:
    """The seed a checkpoint was trained (``train_config.json``) or built (Replay's ``config.json``) with."""
    ckpt = checkpoint_dir(run_dir)
    for name in ("train_config.json", "config.json"):
        path = ckpt / name
        if path.is_file():
            with contextlib.suppress(json.JSONDecodeError, ValueError, TypeError):
                seed = json.loads(path.read_text()).get("seed")
                if seed is not None:
                    return int(seed)
    return None


def _policy_device(ckpt: pathlib.Path) -> str | None:
    """The torch device a checkpoint's policy config names (where ``lerobot-train`` trained it)."""
    with contextlib.suppress(OSError, json.JSONDecodeError):
        return json.loads((ckpt / "config.json").read_text()).get("device")
    return None


def _device_name(device: str | None) -> str | None:
    """``cuda`` with the GPU's name (``cuda (NVIDIA H100 80GB HBM3)``); other devices as they are."""
    if device and device.startswith("cuda"):
        with contextlib.suppress(Exception):  # no GPU visible here any more: the bare name
            import torch

            return f"{device} ({torch.cuda.get_device_name(0)})"
    return device


_HOST: dict = {}


def host_info() -> dict:
    """CPU model, logical cores (and those this process may use), OS and Python of the host running it."""
    if not _HOST:
        cpu = ""
        with contextlib.suppress(OSError):
            for line in pathlib.Path("/proc/cpuinfo").read_text().splitlines():
                if line.split(":")[0].strip() in ("model name", "Hardware", "Processor"):
                    cpu = line.split(":", 1)[1].strip()
                    break
        usable = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
        _HOST.update(
            cpu=cpu or platform.processor() or platform.machine(),
            cores=os.cpu_count(),
            usable_cores=usable,
            system=f"{platform.system()} {platform.machine()}",
            python=platform.python_version(),
        )
    return dict(_HOST)


def _drop_torn_tail(path: pathlib.Path) -> None:
    """Cut a last line without its newline (a trial killed while being written), so appends start clean."""
    if not path.is_file():
        return
    data = path.read_bytes()
    if data and not data.endswith(b"\n"):
        os.truncate(path, data.rfind(b"\n") + 1)  # in place: a rewrite killed half way would lose every line


SUMMARY_FIELDS = (
    "policy",
    "condition",
    "train_seed",
    "trials",
    "successes",
    "success_rate",
    "ci_low",
    "ci_high",
    "seed_mean",
    "seed_sd",
    "falls",
    "vs_tact_pairs",
    "tact_only",
    "other_only",
    "vs_tact_diff",
    "vs_tact_ci_low",
    "vs_tact_ci_high",
    "vs_tact_p",
    "vs_tact_test",
)
"""Columns of ``summary.csv``, one row per (policy, condition, train_seed).

``condition`` ``all``: every condition pooled; ``train_seed`` ``all``: every training seed pooled, with
``seed_mean`` / ``seed_sd`` of the per-seed success rates. ``ci_low`` / ``ci_high``: Wilson 95 % interval of
the success rate. ``vs_tact_*`` (pooled rows of the other policies, when TACT was run): TACT minus this policy
on their paired trials (:func:`lerobot_tact.study_stats.paired_comparison`): pairs, the discordant counts,
the difference with its bootstrap interval, the p-value and the test's name.
"""

REFERENCE_POLICY = "tact"
"""The policy every other is compared with."""

ALL = "all"


def _round(x: float | None, nd: int = 4):
    return None if x is None or not math.isfinite(x) else round(x, nd)


def _unit(r: dict) -> tuple:
    """The independent unit of a trial: (position, evaluation seed), i.e. one box.

    Every training seed and condition meets the same box there (:func:`trial_seed`), and a position's
    outcomes go together (the positions outside the demonstrations fail for most policies and seeds), so its
    trials are resampled and sign-flipped together.
    """
    return (round(float(r["p"]), 4), int(r["seed"]))


def compare(records: list[dict], other: str, condition: str = ALL, ref: str = REFERENCE_POLICY):
    """``ref`` against ``other`` on their paired trials in ``condition`` (``all``: every condition).

    Trials pair up when they share training seed, condition, position and evaluation seed.
    """
    outcome = {
        (r["policy"], r["condition"], int(r["train_seed"]), *_unit(r)): bool(r["success"])
        for r in records
        if condition == ALL or r["condition"] == condition
    }
    pairs = [
        ((p, s), ok, outcome[(other, c, ts, p, s)])
        for (pol, c, ts, p, s), ok in sorted(outcome.items(), key=lambda kv: tuple(map(str, kv[0])))
        if pol == ref and (other, c, ts, p, s) in outcome
    ]
    return paired_comparison(pairs)


def summarize(records: list[dict]) -> list[dict]:
    """The rows of ``summary.csv`` (:data:`SUMMARY_FIELDS`), in policy, condition, seed order."""
    order = {p: i for i, p in enumerate(POLICIES)}
    corder = {c: i for i, c in enumerate(CONDITIONS)}
    groups: dict[tuple, list[dict]] = defaultdict(list)
    for r in records:
        for cond in (r["condition"], ALL):
            groups[(r["policy"], cond, ALL)].append(r)
            groups[(r["policy"], cond, int(r["train_seed"]))].append(r)
    has_ref = any(r["policy"] == REFERENCE_POLICY for r in records)

    def sort_key(key):
        pol, cond, seed = key
        return (
            order.get(pol, 99),
            pol,
            corder.get(cond, 98 if cond != ALL else 99),
            cond,
            (0, 0) if seed == ALL else (1, seed),
        )

    rows = []
    for pol, cond, seed in sorted(groups, key=sort_key):
        recs = groups[(pol, cond, seed)]
        n, s = len(recs), sum(bool(r["success"]) for r in recs)
        lo, hi = wilson(s, n)
        row = dict.fromkeys(SUMMARY_FIELDS)
        row.update(
            policy=pol,
            condition=cond,
            train_seed=seed,
            trials=n,
            successes=s,
            success_rate=_round(s / n),
            ci_low=_round(lo),
            ci_high=_round(hi),
            falls=sum(bool(r["fall"]) for r in recs),
        )
        if seed == ALL:
            by_seed: dict[int, list[bool]] = defaultdict(list)
            for r in recs:
                by_seed[int(r["train_seed"])].append(bool(r["success"]))
            mean, sd = seed_spread(sum(v) / len(v) for _, v in sorted(by_seed.items()))
            row.update(seed_mean=_round(mean), seed_sd=_round(sd))
            if has_ref and pol != REFERENCE_POLICY:
                cmp = compare(records, pol, cond)
                row.update(
                    vs_tact_pairs=cmp.pairs,
                    tact_only=cmp.ref_only,
                    other_only=cmp.other_only,
                    vs_tact_diff=_round(cmp.diff),
                    vs_tact_ci_low=_round(cmp.ci_low),
                    vs_tact_ci_high=_round(cmp.ci_high),
                    vs_tact_p=_round(cmp.p_value, 6),
                    vs_tact_test=cmp.test if cmp.pairs else None,
                )
        rows.append(row)
    return rows


def _pct(x) -> str:
    return "-" if x is None else f"{100 * x:.0f}"


def _fmt_p(p) -> str:
    if p is None:
        return "-"
    return f"{p:.2g}" if p >= 0.001 else "< 0.001"


def markdown(
    preset: Preset,
    rows: list[dict],
    records: list[dict],
    plots: list[pathlib.Path],
    out,
    timings: list[dict] | None = None,
) -> str:
    """The report: pooled success, Wilson intervals, per-seed values, paired tests, failures, cost, plots."""
    policies = list(dict.fromkeys(r["policy"] for r in rows))
    conds = [c for c in dict.fromkeys(r["condition"] for r in rows) if c != ALL]
    cell = {(r["policy"], r["condition"], r["train_seed"]): r for r in rows}
    seeds = sorted({int(r["train_seed"]) for r in records})
    envs = sorted({r["env"] for r in records if r.get("env")})
    env = ", ".join(envs) or "env id not recorded in these trials"
    widths = f" (box widths {list(preset.train_widths)} m in turn)" if preset.train_widths else ""
    j = preset.train_position_jitter
    jitter = f", each box placed uniformly within +-{j:g} m of its position" if j else ""
    planned = list(preset.train_seeds)
    so_far = f" (trials so far from seeds {seeds})" if records and seeds != sorted(planned) else ""
    conf = f"{100 * CONFIDENCE:.0f} %"
    lines = [
        f"# Study `{preset.name}` ({env})",
        "",
        f"Training: {preset.steps} steps, batch {preset.batch_size}, model size `{preset.size}`, "
        f"lr {preset.lr}, ImageNet backbone {'yes' if preset.pretrained_backbone else 'no (from scratch)'}, "
        f"training seeds {planned}{so_far}, each policy trained once per seed on the same "
        f"{preset.episodes_per_position} demos at each of p = {list(preset.train_positions)}"
        f"{widths}{jitter}. "
        f"Evaluation: {len(preset.positions)} positions x evaluation seeds {list(preset.seeds)} per training "
        f"seed, episodes capped at {preset.max_episode_steps} steps. Whole-body controller at "
        f"{preset.control_hz} Hz.",
        "",
        f"## Success over all training seeds, with its Wilson {conf} interval",
        "",
        f"Success rate [%] [{conf} interval] (successes / trials), every training seed's trials pooled:",
        "",
        "| policy | " + " | ".join(conds) + " | total | falls |",
        "|---|" + "---|" * (len(conds) + 2),
    ]
    for pol in policies:
        cells = []
        for c in [*conds, ALL]:
            r = cell.get((pol, c, ALL))
            cells.append(
                "-"
                if r is None
                else f"{_pct(r['success_rate'])} [{_pct(r['ci_low'])}, {_pct(r['ci_high'])}] "
                f"({r['successes']}/{r['trials']})"
            )
        tot = cell[(pol, ALL, ALL)]
        lines.append(f"| {pol} | " + " | ".join(cells) + f" | {tot['falls']}/{tot['trials']} |")
    lines += [
        "",
        "## Per training seed",
        "",
        "Success rate [%] (successes / trials) of each training seed, and (with several seeds) the mean ± "
        "standard deviation of the seeds' rates (sample SD, ddof 1):",
        "",
        "| policy | training seed | " + " | ".join(conds) + " | total |",
        "|---|---|" + "---|" * (len(conds) + 1),
    ]
    for pol in policies:
        pol_seeds = sorted({int(r["train_seed"]) for r in records if r["policy"] == pol})
        for s in pol_seeds:
            cells = []
            for c in [*conds, ALL]:
                r = cell.get((pol, c, s))
                cells.append(
                    "-" if r is None else f"{_pct(r['success_rate'])} ({r['successes']}/{r['trials']})"
                )
            lines.append(f"| {pol} | {s} | " + " | ".join(cells) + " |")
        if len(pol_seeds) < 2:
            continue
        cells = []
        for c in [*conds, ALL]:
            r = cell.get((pol, c, ALL))
            if r is None or r["seed_mean"] is None:
                cells.append("-")
            elif r["seed_sd"] is None:
                cells.append(_pct(r["seed_mean"]))
            else:
                cells.append(f"{_pct(r['seed_mean'])} ± {_pct(r['seed_sd'])}")
        lines.append(f"| {pol} | mean ± SD | " + " | ".join(cells) + " |")
    others = [p for p in policies if p != REFERENCE_POLICY]
    if REFERENCE_POLICY in policies and others:
        lines += [
            "",
            "## TACT against each other policy, on the same trials",
            "",
            "Every policy, with every training seed, ran the same trials (condition, box position, "
            "evaluation seed). So the outcomes are paired binary outcomes, and the comparison is paired: "
            "only the "
            "discordant pairs (one policy succeeded where the other failed) tell the two apart. With one "
            f"pair per box the test is the **{MCNEMAR} test** (the two-sided binomial test of the discordant "
            "pairs against 1/2: `scipy.stats.binomtest`), the exact test for paired binary outcomes, valid "
            "for the few discordant pairs of a study this size. A box (position and evaluation seed: "
            "the same box mass, friction and stiffness for every policy and training seed) is tried under "
            "every training seed and condition, and its trials are not independent (the positions outside "
            "the demonstrations fail for most seeds; some conditions barely change an outcome); so with "
            "several pairs per box the test is a **sign-flip permutation test** on the boxes' sums of the "
            "differences (`scipy.stats.permutation_test`, exact up to 2^16 sign patterns; with one pair per "
            "box it is McNemar's exact test again). The difference (TACT minus the other, percentage points) "
            f"has a {conf} percentile bootstrap interval over the boxes (9999 resamples, seeded numpy "
            "Generator). Both condition on the trained checkpoints: they say whether these trained policies "
            "differ on these boxes; how far a policy moves between training seeds is in the table above.",
            "",
            "| TACT vs | condition | pairs | only TACT | only other | TACT - other [pp] "
            f"({conf} CI) | p | test |",
            "|---|---|---|---|---|---|---|---|",
        ]
        for pol in others:
            for c in [*conds, ALL]:
                r = cell.get((pol, c, ALL))
                if r is None or not r["vs_tact_pairs"]:
                    continue
                ci = (
                    ""
                    if r["vs_tact_ci_low"] is None
                    else f" [{100 * r['vs_tact_ci_low']:+.0f}, {100 * r['vs_tact_ci_high']:+.0f}]"
                )
                lines.append(
                    f"| {pol} | {'all conditions' if c == ALL else c} | {r['vs_tact_pairs']} | "
                    f"{r['tact_only']} | {r['other_only']} | {100 * r['vs_tact_diff']:+.0f}{ci} | "
                    f"{_fmt_p(r['vs_tact_p'])} | {r['vs_tact_test']} |"
                )
    reasons: dict[str, dict[str, int]] = defaultdict(lambda: defaultdict(int))
    for r in records:
        if not r["success"]:
            reasons[r["policy"]][r["failure_reason"] or "failed"] += 1
    if reasons:
        lines += ["", "## Failure reasons", ""]
        for pol in policies:
            if reasons.get(pol):
                lines.append(f"- {pol}: " + ", ".join(f"{k} {v}" for k, v in sorted(reasons[pol].items())))
    lines += ["", *cost_lines(timings or [])]
    if plots:
        lines += ["", "## Plots", ""]
        lines += [f"![{p.stem}]({p.relative_to(out)})" for p in plots]
    return "\n".join(lines) + "\n"


def cost_lines(timings: list[dict]) -> list[str]:
    """The report's cost section: each stage's wall time (summed over the runs that did it), the hardware."""
    lines = ["## Cost", ""]
    if not timings:
        return [*lines, "No stage times recorded (the run predates `timings.jsonl`)."]
    hosts = list(dict.fromkeys(json.dumps(t.get("host", {}), sort_keys=True) for t in timings))
    for h in map(json.loads, hosts):
        lines.append(
            f"- Hardware: {h.get('cpu', '?')}, {h.get('cores', '?')} logical cores "
            f"({h.get('usable_cores', '?')} usable by the run), {h.get('system', '')}, Python "
            f"{h.get('python', '?')}."
        )
    devices = sorted({str(t["device"]) for t in timings if t["stage"] == "train" and t.get("device")})
    if devices:
        lines.append(f"- Training on torch device {', '.join(devices)}; evaluation on torch device cpu.")
    loads = [t["load_1min"] for t in timings if t.get("load_1min") is not None]
    if loads:
        lines.append(
            f"- 1-minute load average at the end of a stage: {min(loads):.1f} to {max(loads):.1f} (other "
            "processes on the machine slow the stages down)."
        )
    lines += ["", "| stage | what | wall time [s] | notes |", "|---|---|---|---|"]
    rec = [t for t in timings if t["stage"] == "record"]
    if rec:
        kept, rejected = sum(t.get("kept", 0) for t in rec), sum(t.get("rejected", 0) for t in rec)
        lines.append(
            f"| record | demonstrations | {sum(t['seconds'] for t in rec):.0f} | {kept} kept, {rejected} "
            f"rejected |"
        )
    runs: dict[str, list[dict]] = defaultdict(list)
    for t in timings:
        if t["stage"] == "train":
            runs[t["run"]].append(t)
    for run, ts in runs.items():
        steps = f"steps {ts[0].get('steps_from', 0)} -> {ts[-1].get('steps_to', '?')}"
        note = "Replay: built, not trained" if ts[-1].get("policy") == "replay" else steps
        parts = f", in {len(ts)} runs" if len(ts) > 1 else ""
        lines.append(
            f"| train | {run} | {sum(t['seconds'] for t in ts):.0f} | {note}, "
            f"{ts[-1].get('demonstrations', '?')} demonstrations{parts} |"
        )
    ev = [t for t in timings if t["stage"] == "eval"]
    by_jobs: dict[int, list[dict]] = defaultdict(list)
    for t in ev:
        by_jobs[int(t.get("jobs", 1))].append(t)
    for jobs, ts in sorted(by_jobs.items()):
        n, sec = sum(t["trials"] for t in ts), sum(t["seconds"] for t in ts)
        lines.append(
            f"| eval | {n} trials | {sec:.0f} | {jobs} job(s): {sec / n:.1f} s of wall time a trial |"
        )
    return lines


# ---------------------------------------------------------------------------------------------------- workers
_WORKER_CACHE: dict = {}


def _run_trial(job: TrialJob) -> dict:
    """Worker: load (once per process) the checkpoint and an env, run one trial; returns its record."""
    from lerobot_tact.evaluation import load_policy, make_env, run_trial

    t = job.trial
    if _WORKER_CACHE.get("ckpt") != job.checkpoint:
        _WORKER_CACHE["ckpt"] = job.checkpoint
        _WORKER_CACHE["policy"] = load_policy(job.checkpoint)
    env_key = (job.env_task, job.max_episode_steps, job.control_hz)
    if _WORKER_CACHE.get("env_key") != env_key:
        _WORKER_CACHE["env_key"] = env_key
        _WORKER_CACHE["env"] = make_env(
            job.env_task, max_episode_steps=job.max_episode_steps, control_hz=job.control_hz
        )
    opts = dict(job.options)
    _seed_replay_per_training_seed(_WORKER_CACHE["policy"], int(t["train_seed"]))
    result = run_trial(_WORKER_CACHE["env"], _WORKER_CACHE["policy"], trial_seed(t), opts)
    return {
        **t,
        "preset": job.preset,
        "env": job.env_task,
        "control_hz": job.control_hz,
        "options": opts,
        **result,
    }


def _seed_replay_per_training_seed(loaded, train_seed: int) -> None:
    """Make a Replay policy's ``seed(env_seed)`` (called by ``run_trial``) use :func:`replay_seed`."""
    from lerobot_tact.policies.replay.modeling_replay import ReplayPolicy

    policy = loaded.policy
    if isinstance(policy, ReplayPolicy):
        policy.seed = lambda env_seed: ReplayPolicy.seed(policy, replay_seed(train_seed, env_seed))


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

    Each worker is one of ``jobs`` processes already: numpy's OpenBLAS threads in each would oversubscribe the
    cores. On a 2-core x86-64 VM with other jobs running, an evaluation's two workers once took 815 s for a
    trial that takes 8 s alone; oversubscription was the suspect, not proven (it did not recur when rerun).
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
