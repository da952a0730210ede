"""``lerobot-tact reproduce --backend ray``: the study's stages as Ray tasks, on a cluster or on one machine.

The stages, the on-disk layout and the resume rules are :class:`lerobot_tact.study.Study`'s; only who runs
the work changes:

- **record**: one CPU task. The demonstrations form one LeRobotDataset whose episodes are appended in
  position order by a single writer (episode indices, video files and ``meta/tact_episodes.jsonl`` follow
  that order, and a resumed recording fills each position in turn); split per position, the datasets would
  need a merge that changes their files and their order. Recording is minutes of a study of hours (139 s of
  the ``quick`` preset on a 2-core Intel Xeon VM), so it stays one task.
- **train**: one task per (run, training seed) not finished yet. With GPUs in the cluster
  (``ray.cluster_resources()``) a task asks for one GPU and one CPU (and a preset with ``device="auto"``,
  ``paper``'s, passes ``--policy.device=cuda``); without, it asks for :data:`TRAIN_CPUS` CPUs (at most a
  node's), and Ray sets the trainer's ``OMP_NUM_THREADS`` to that. Replay builds ask for one CPU.
- **eval**: CPU tasks of up to :data:`EVAL_BATCH` trials, each of one checkpoint (the worker loads the policy
  once per task); a checkpoint's tasks start as soon as its training task is done, while the others train.
- **report**: on the driver.

The driver is the only writer of ``trials.jsonl`` and ``timings.jsonl``: each finished evaluation task's
trials are appended and fsynced as it returns, so a stopped driver, a cluster restart or a lost node loses
only the tasks in flight, and a rerun of the same command skips every finished run and trial (a lost node's
training task is retried by Ray and resumes from its last checkpoint). The timings name the host that did
the work; a run that finished on disk while the driver was stopping is kept and skipped, without its timing
line. SIGINT, SIGTERM and SIGHUP stop the driver as they stop the local one (``128 + signal``), and cancel
the tasks in flight.

Requirement: ``out`` must be a shared path, the same folder at the same absolute path on every node (NFS, a
cluster filesystem): the tasks read the dataset and the checkpoints from it and write the checkpoints to it.
Every task checks that it sees the driver's ``preset.json`` there and fails with a clear error otherwise.
"""

from __future__ import annotations

import contextlib
import json
import os
import pathlib
import signal
import socket
import threading
import time
from collections import defaultdict

from lerobot_tact.crash_safe import Interrupted, StopSignals
from lerobot_tact.errors import TactError
from lerobot_tact.study import (
    CONDITIONS,
    POLICIES,
    STAGES,
    Study,
    TrialJob,
    _drop_torn_tail,
    _run_trial,
    run_name,
    timing_record,
    train_runs,
)

RAY_EXTRA = "pip install 'lerobot_policy_tact[ray]'"
"""The install command of the optional Ray dependency."""

EVAL_BATCH = 21
"""Most trials per evaluation task (the paper's 21 positions of one condition): a task loads its checkpoint
once; a stopped driver loses at most this many trials per task in flight."""

TRAIN_CPUS = 4
"""CPUs a ``lerobot-train`` task asks for on a cluster without GPUs (capped at the largest node's CPUs)."""

WORKER_ENV = ("MUJOCO_GL", "PYOPENGL_PLATFORM", "HF_HUB_OFFLINE", "HF_LEROBOT_HOME", "TORCH_HOME")
"""Environment variables of the driver passed on to the tasks (when set), for a Ray the driver starts."""


def import_ray():
    """The ``ray`` module, or a :class:`TactError` that names the extra to install."""
    try:
        import ray
    except ImportError as e:
        raise TactError(
            f"--backend ray needs Ray, which is not installed ({e}); install it with {RAY_EXTRA}"
        ) from None
    return ray


def train_resources(nodes: list[dict], train_cpus: int = TRAIN_CPUS) -> dict:
    """The Ray resource request of a ``lerobot-train`` task, from ``ray.nodes()``.

    Args:
        nodes: Ray's node records (``Alive``, ``Resources`` with ``CPU`` and ``GPU`` counts).
        train_cpus: CPUs per training without GPUs, capped at the largest alive node's CPU count.

    Returns:
        ``{"num_gpus": 1, "num_cpus": 1}`` when an alive node has a GPU, else ``{"num_cpus": n}``.
    """
    alive = [n.get("Resources", {}) for n in nodes if n.get("Alive", True)]
    if any(r.get("GPU", 0) >= 1 for r in alive):
        return {"num_gpus": 1, "num_cpus": 1}
    largest = max((int(r.get("CPU", 0)) for r in alive), default=1)
    return {"num_cpus": max(1, min(train_cpus, largest))}


def eval_batches(
    study: Study, todo: list[dict], batch: int = EVAL_BATCH
) -> list[tuple[tuple, list[TrialJob]]]:
    """The evaluation tasks of ``todo``: ``((run, train_seed), jobs)``, each of one checkpoint, in plan order.

    ``jobs`` are :meth:`Study.trial_job`'s, at most ``batch`` of them.
    """
    if batch < 1:
        raise TactError(f"eval batch {batch} must be >= 1 trial")
    by_ckpt: dict[tuple, list[TrialJob]] = defaultdict(list)
    for t in todo:
        frac = CONDITIONS[t["condition"]].data_fraction
        by_ckpt[(run_name(t["policy"], frac), int(t["train_seed"]))].append(study.trial_job(t))
    return [(k, jobs[i : i + batch]) for k, jobs in by_ckpt.items() for i in range(0, len(jobs), batch)]


# ---------------------------------------------------------------------------------------------------- tasks
def _check_shared(out: str) -> None:
    """In a task: the driver's ``preset.json`` is visible under ``out`` (a shared path), else an error."""
    if not (pathlib.Path(out) / "preset.json").is_file():
        raise TactError(
            f"{out}/preset.json, written by the driver, is not visible on node {socket.gethostname()}: --out "
            "must be a shared folder, mounted at the same absolute path on every node of the Ray cluster"
        )


def _record_task(preset, out: str) -> list[str]:
    """Ray task: record (or top up) the demonstrations; returns the log lines.

    Runs alone (the driver waits for it), so its own ``timings.jsonl`` line has no concurrent writer.
    """
    _check_shared(out)
    logs: list[str] = []
    Study(preset, out, log=logs.append).record()
    return logs


def _train_task(preset, out: str, run: str, train_seed: int) -> tuple[list[str], dict | None]:
    """Ray task: train (or resume, or skip if finished) one run; returns the log lines and its timing line.

    The ``lerobot-train`` subprocess dies with this worker (a cancelled task, a stopped driver).
    """
    from lerobot_tact.training import ensure_backbone_weights

    _check_shared(out)
    logs: list[str] = []
    study = Study(preset, out, log=logs.append)
    if study._finished(run, train_seed):
        logs.append(f"[train] {study.run_dir(run, train_seed).name}: done, skipped")
        return logs, None
    if preset.pretrained_backbone and POLICIES[train_runs(preset)[run][0]] is not None:
        ensure_backbone_weights()  # each node's own torch hub cache (or a shared TORCH_HOME)
    return logs, study.train_run(run, train_seed, die_with_parent=True)


def _eval_task(out: str, jobs: list[TrialJob], *after) -> tuple[list[dict], float, str]:
    """Ray task: run one checkpoint's trials in order; returns their records, the wall time [s], the node.

    ``after``: the training task's result, only so that Ray starts this task once the checkpoint exists.
    """
    import torch

    _check_shared(out)
    torch.set_num_threads(1)  # one CPU per task, as the local backend's workers
    t0 = time.perf_counter()
    recs = [_run_trial(job) for job in jobs]
    return recs, time.perf_counter() - t0, socket.gethostname()


# ---------------------------------------------------------------------------------------------------- driver
class RayStudy:
    """Run a :class:`Study`'s stages as Ray tasks (see the module docstring).

    Duck-types the part of :class:`Study` that :func:`lerobot_tact.commands.reproduce.run_study` uses
    (``run``, ``done_trials``, ``trials_path``).

    Args:
        study: the study (its preset, ``out`` and ``log``); ``study.jobs`` is not used (Ray schedules by
            resources).
        address: the Ray cluster to join (``auto``: the one ``ray start`` runs on this node; ``HOST:PORT``);
            None: Ray's own choice (``RAY_ADDRESS``, else a cluster started on this node, else a new Ray on
            the local host). Unused when Ray is already initialised in this process.
        eval_batch: most trials per evaluation task.
        train_cpus: CPUs per training task on a cluster without GPUs.
        progress: show a tqdm bar over the tasks with per-stage counts (stderr).
    """

    def __init__(
        self,
        study: Study,
        address: str | None = None,
        eval_batch: int = EVAL_BATCH,
        train_cpus: int = TRAIN_CPUS,
        progress: bool = True,
    ):
        if eval_batch < 1 or train_cpus < 1:
            raise TactError(f"eval_batch {eval_batch} and train_cpus {train_cpus} must both be >= 1")
        self.study = study
        self.address = address
        self.eval_batch = eval_batch
        self.train_cpus = train_cpus
        self.progress = progress
        self.trials_path = study.trials_path

    def done_trials(self) -> dict[tuple, dict]:
        """The finished trials (:meth:`Study.done_trials`)."""
        return self.study.done_trials()

    def _init(self):
        ray = import_ray()
        if not ray.is_initialized():
            env = {k: os.environ[k] for k in WORKER_ENV if k in os.environ}
            ray.init(address=self.address, runtime_env={"env_vars": env} if env else None)
        return ray

    def run(self, stages=STAGES) -> None:
        """Run ``stages`` (pipeline order) on Ray; what is finished under ``out`` is skipped.

        Raises:
            TactError: for bad stage names or setup (as :meth:`Study.run`), a missing Ray, or when tasks
                failed (raised once every other task has finished; a rerun retries the failed ones).
        """
        from tqdm import tqdm

        study, preset = self.study, self.study.preset
        stages = study.prepare(stages)  # on the driver: fails before any task starts
        ray = self._init()
        self._ray, self._out = ray, str(study.out.resolve())
        self._pending: dict = {}  # ObjectRef -> (stage, what)
        self._counts = {s: [0, 0] for s in ("record", "train", "eval")}  # finished, submitted
        self._failures: list[str] = []
        self._written, self._eval_s, self._eval_nodes = 0, 0.0, []
        self._bar = tqdm(total=0, desc="ray tasks", unit="task", disable=not self.progress)
        self._stop = None
        t_eval = None
        try:
            if "record" in stages:
                study.log("[ray] record: 1 task")
                self._submit(ray.remote(num_cpus=1)(_record_task).remote(preset, self._out), "record", "data")
                self._collect(None)
                if self._failures:
                    raise TactError(f"the recording task failed: {self._failures[0]}")
            train_refs = self._submit_training() if "train" in stages else {}
            if "eval" in stages:
                t_eval = time.perf_counter()
                self._submit_evaluation(train_refs)
                study.trials_path.parent.mkdir(parents=True, exist_ok=True)
                _drop_torn_tail(study.trials_path)
                with open(study.trials_path, "a") as f:
                    self._collect(f)
            else:
                self._collect(None)
        except BaseException:  # also Interrupted, from _collect (a signal)
            for ref in self._pending:  # a stopped driver leaves no task running (trainers die with theirs)
                ray.cancel(ref, force=True)
            raise
        finally:
            self._bar.close()
            if self._written:  # also when stopped part way: the trials written so far and their time
                study._append_timing(
                    timing_record(
                        "eval",
                        self._eval_s,
                        trials=self._written,
                        jobs=1,
                        device="cpu",
                        backend="ray",
                        tasks=len(self._eval_nodes),
                        nodes=len(set(self._eval_nodes)),
                        wall_seconds=round(time.perf_counter() - t_eval, 1) if t_eval else None,
                    )
                )
        done = ", ".join(f"{s} {d}/{n} tasks" for s, (d, n) in self._counts.items() if n)
        study.log(f"[ray] {done or 'no tasks'}, {self._written} trials written")
        if self._failures:
            raise TactError(
                f"{len(self._failures)} Ray task(s) failed; everything else is kept, rerun the same command "
                "to retry them: " + "; ".join(self._failures[:3])
            )
        if "report" in stages:
            study.report()

    def _submit(self, ref, stage: str, what: str) -> None:
        self._pending[ref] = (stage, what)
        self._counts[stage][1] += 1
        self._bar.total += 1
        self._show()

    def _show(self) -> None:
        counts = ", ".join(f"{s} {d}/{n}" for s, (d, n) in self._counts.items() if n)
        self._bar.set_postfix_str(f"{counts}, trials {self._written}", refresh=True)

    def _submit_training(self) -> dict[tuple, object]:
        """Submit a task per unfinished (run, training seed); returns their ObjectRefs by (run, seed)."""
        study, preset = self.study, self.study.preset
        runs = train_runs(preset)
        todo = study.unfinished_runs()
        res = train_resources(self._ray.nodes(), self.train_cpus)
        skipped = len(preset.train_seeds) * len(runs) - len(todo)
        study.log(f"[ray] train: {len(todo)} tasks ({skipped} runs done, skipped); lerobot-train asks {res}")
        task = self._ray.remote(_train_task)
        refs = {}
        for r, s in todo:
            opts = res if POLICIES[runs[r][0]] is not None else {"num_cpus": 1}  # Replay: a build
            refs[(r, s)] = task.options(**opts).remote(preset, self._out, r, s)
            self._submit(refs[(r, s)], "train", study.run_dir(r, s).name)
        return refs

    def _submit_evaluation(self, train_refs: dict) -> None:
        """Submit the unfinished trials, per checkpoint, each task after its checkpoint's training task."""
        study = self.study
        done, todo = study.pending_trials()
        batches = eval_batches(study, todo, self.eval_batch)
        study.log(f"[ray] eval: {len(done)} trials done, {len(todo)} to run in {len(batches)} tasks")
        task = self._ray.remote(num_cpus=1)(_eval_task)
        for key, jobs in batches:
            after = [train_refs[key]] if key in train_refs else []
            self._submit(task.remote(self._out, jobs, *after), "eval", f"{key[0]}_seed{key[1]} x{len(jobs)}")

    @contextlib.contextmanager
    def _signals_noted(self):
        """SIGINT, SIGTERM and SIGHUP only noted (``self._stop``) during a ``ray.wait``, raised after it.

        Ray turns an exception raised by a signal handler inside its waits into a plain KeyboardInterrupt,
        which would lose the signal's number (the exit status ``128 + signal``).
        """
        if threading.current_thread() is not threading.main_thread():
            yield
            return

        def note(signum, frame):
            self._stop = self._stop or signum

        previous = {s: signal.signal(s, note) for s in StopSignals.SIGNALS}
        try:
            yield
        finally:
            for s, handler in previous.items():
                signal.signal(s, handler)

    def _collect(self, trials_file) -> None:
        """Wait for every pending task; log, write (trials, fsynced) and count each result as it arrives."""
        from ray.exceptions import RayError

        ray, study = self._ray, self.study
        while self._pending:
            with self._signals_noted():
                ready, _ = ray.wait(list(self._pending), num_returns=1, timeout=1.0)
            if self._stop is not None:
                raise Interrupted(self._stop)
            for ref in ready:
                stage, what = self._pending.pop(ref)
                try:
                    result = ray.get(ref)
                except RayError as e:
                    cause = getattr(e, "cause", None) or e
                    self._failures.append(
                        f"{stage} {what}: {type(cause).__name__}: {str(cause).strip()[-300:]}"
                    )
                    study.log(f"[ray] {stage} {what}: failed ({type(cause).__name__})")
                else:
                    self._counts[stage][0] += 1
                    if stage == "record":
                        for m in result:
                            study.log(m)
                    elif stage == "train":
                        logs, rec = result
                        for m in logs:
                            study.log(m)
                        if rec is not None:
                            study._append_timing(rec)
                    else:
                        recs, seconds, node = result
                        for rec in recs:
                            trials_file.write(json.dumps(rec) + "\n")
                        trials_file.flush()
                        os.fsync(trials_file.fileno())  # the finished trials survive power loss too
                        self._written += len(recs)
                        self._eval_s += seconds
                        self._eval_nodes.append(node)
                self._bar.update(1)
                self._show()
