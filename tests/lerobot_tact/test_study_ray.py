"""``reproduce --backend ray`` on a local Ray (2 CPUs, no network): the tiny studies end to end, equal to the
local backend on the same checkpoints, reruns that skip, a stopped driver that resumes; the resource requests,
the evaluation batches and the errors (no Ray installed, flags, a folder the tasks cannot see)."""

from __future__ import annotations

import csv
import json
import os
import pathlib
import shutil
import signal
import subprocess
import sys
import time

import pytest

from lerobot_tact.cli import main
from lerobot_tact.errors import TactError
from lerobot_tact.study import Study, trial_key, trials
from lerobot_tact.study_ray import (
    EVAL_BATCH,
    RayStudy,
    _check_shared,
    eval_batches,
    import_ray,
    train_resources,
)
from lerobot_tact.training import trained_steps
from tests.lerobot_tact.test_study import TINY, TINY_LIFT

# ----------------------------------------------------------------------------------------- without a cluster


def test_a_missing_ray_names_the_extra(monkeypatch, tmp_path, capsys):
    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` raises ImportError
    with pytest.raises(
        TactError, match=r"needs Ray, which is not installed .*pip install 'lerobot_policy_tact\[ray\]'"
    ):
        import_ray()
    assert main(["reproduce", "--backend", "ray", "--out", str(tmp_path / "o"), "--stages", "report"]) == 2
    assert "pip install 'lerobot_policy_tact[ray]'" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()  # refused before anything is written


def test_backend_flags_are_checked(tmp_path, capsys):
    base = ["reproduce", "--preset", "lift_quick", "--out", str(tmp_path / "o"), "--stages", "report"]
    assert main([*base, "--backend", "ray", "--jobs", "2"]) == 2
    assert "--jobs 2 applies to --backend local; Ray schedules by resources" in capsys.readouterr().err
    assert main([*base, "--address", "auto"]) == 2
    assert "--address 'auto' applies to --backend ray only" in capsys.readouterr().err
    with pytest.raises(TactError, match="eval_batch 0 and train_cpus 4 must both be >= 1"):
        RayStudy(Study(TINY, tmp_path), eval_batch=0)


def _node(cpus, gpus=0, alive=True):
    return {"Alive": alive, "Resources": {"CPU": float(cpus), **({"GPU": float(gpus)} if gpus else {})}}


def test_training_asks_for_a_gpu_when_the_cluster_has_one_else_cpus_a_node_can_give():
    assert train_resources([_node(16), _node(8, gpus=2)]) == {"num_gpus": 1, "num_cpus": 1}
    assert train_resources([_node(16), _node(8, gpus=2, alive=False)]) == {"num_cpus": 4}  # a dead GPU node
    assert train_resources([_node(2), _node(2)]) == {"num_cpus": 2}  # never more than the largest node has
    assert train_resources([_node(32)], train_cpus=8) == {"num_cpus": 8}


def test_evaluation_tasks_hold_one_checkpoints_trials_in_plan_order(tmp_path):
    study = Study(TINY, tmp_path)
    plan = trials(TINY)
    batches = eval_batches(study, plan, batch=3)
    # 4 checkpoints (tact, replay x 2 seeds) of 4 trials (2 conditions x 2 positions): 3 + 1 per checkpoint
    assert [(k, len(jobs)) for k, jobs in batches] == [
        (k, n) for k in [("tact", 1000), ("tact", 1001), ("replay", 1000), ("replay", 1001)] for n in (3, 1)
    ]
    jobs = [j for _, js in batches for j in js]
    assert [j.trial for j in jobs] == plan  # every trial once, in the plan's order
    assert all(j == study.trial_job(j.trial) for j in jobs)
    for (run, seed), js in batches:
        assert {j.checkpoint for j in js} == {str(study.checkpoint(run, seed))}
    assert len(eval_batches(study, plan)) == 4 and EVAL_BATCH >= 4
    with pytest.raises(TactError, match="eval batch 0 must be >= 1"):
        eval_batches(study, plan, batch=0)


def test_a_task_that_cannot_see_the_output_folder_says_it_must_be_shared(tmp_path):
    with pytest.raises(
        TactError, match=r"preset.json, written by the driver, is not visible on node .* shared"
    ):
        _check_shared(str(tmp_path / "elsewhere"))


# -------------------------------------------------------------------------------------------- on a local Ray
@pytest.fixture(scope="module")
def ray_local():
    ray = pytest.importorskip("ray")
    ray.init(address="local", num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield ray
    ray.shutdown()


def _records(out: pathlib.Path) -> list[dict]:
    return [json.loads(line) for line in (out / "trials.jsonl").read_text().splitlines()]


def _outcomes(out: pathlib.Path) -> dict:
    keep = ("success", "fall", "failure_reason", "steps", "box_tilt", "options", "env", "control_hz")
    return {trial_key(r): {k: r.get(k) for k in keep} for r in _records(out)}


def _report_without_cost(out: pathlib.Path) -> str:
    md = (out / "results.md").read_text()
    head, _, rest = md.partition("\n## Cost")
    return head + rest[rest.find("\n## Plots") :] if "\n## Plots" in rest else head


def _local_eval_of(out: pathlib.Path, preset, tmp: pathlib.Path, jobs: int = 1) -> pathlib.Path:
    """The local backend's evaluation and report of the same demonstrations and checkpoints as ``out``'s."""
    local = tmp / "local"
    shutil.copytree(out / "data", local / "data")
    shutil.copytree(out / "train", local / "train", ignore=shutil.ignore_patterns("*.log"))
    logs = []
    Study(preset, local, jobs=jobs, log=logs.append).run(["train", "eval", "report"])
    assert not any(m.startswith("[train]") and "done, skipped" not in m for m in logs)  # nothing retrained
    return local


def _assert_same_report(ray_out: pathlib.Path, local: pathlib.Path) -> None:
    assert _outcomes(ray_out) == _outcomes(local)
    assert (ray_out / "summary.csv").read_text() == (local / "summary.csv").read_text()
    assert _report_without_cost(ray_out) == _report_without_cost(local)


def test_a_replay_study_on_ray_equals_the_local_backend_and_a_rerun_runs_nothing(ray_local, tmp_path):
    """Record, two Replay builds (one per training seed) and 4 trials as Ray tasks; no lerobot-train."""
    out = tmp_path / "ray"
    logs = []
    RayStudy(Study(TINY_LIFT, out, log=logs.append), progress=False).run()
    assert "[ray] record 1/1 tasks, train 2/2 tasks, eval 2/2 tasks, 4 trials written" in logs
    recs = _records(out)
    assert len(recs) == len({trial_key(r) for r in recs}) == len(trials(TINY_LIFT)) == 4
    timings = [json.loads(line) for line in (out / "timings.jsonl").read_text().splitlines()]
    assert sorted(t["stage"] for t in timings) == ["eval", "record", "train", "train"]
    ev = next(t for t in timings if t["stage"] == "eval")
    assert (ev["backend"], ev["trials"], ev["tasks"], ev["nodes"]) == ("ray", 4, 2, 1)
    _assert_same_report(out, _local_eval_of(out, TINY_LIFT, tmp_path))
    before = (out / "trials.jsonl").read_bytes()
    logs.clear()
    RayStudy(Study(TINY_LIFT, out, log=logs.append), progress=False).run(["record", "train", "eval"])
    assert "[ray] train: 0 tasks (2 runs done, skipped); lerobot-train asks {'num_cpus': 2}" in logs
    assert "[ray] eval: 4 trials done, 0 to run in 0 tasks" in logs
    assert "[record] 0 new demonstrations (0 rejected)" in logs[1]
    assert (out / "trials.jsonl").read_bytes() == before
    assert len((out / "timings.jsonl").read_text().splitlines()) == len(timings)  # nothing new was timed


def test_failed_tasks_are_reported_after_the_others_and_nothing_is_written(ray_local, tmp_path):
    out = tmp_path / "no_checkpoints"
    with pytest.raises(TactError, match=r"2 Ray task\(s\) failed; .* rerun the same command .*not a policy"):
        RayStudy(Study(TINY_LIFT, out, log=lambda m: None), progress=False).run(["eval"])
    assert (out / "trials.jsonl").read_text() == ""
    assert not (out / "timings.jsonl").exists()


@pytest.mark.slow  # two lerobot-train runs, 16 trials on Ray, then the local evaluation: 2-4 min on 2 cores
def test_the_tiny_study_on_ray_trains_on_cpu_and_equals_the_local_backend(ray_local, tmp_path):
    out = tmp_path / "ray"
    logs = []
    RayStudy(Study(TINY, out, log=logs.append), progress=False).run()
    assert "[ray] train: 4 tasks (0 runs done, skipped); lerobot-train asks {'num_cpus': 2}" in logs
    assert "[ray] record 1/1 tasks, train 4/4 tasks, eval 4/4 tasks, 16 trials written" in logs
    for seed in TINY.train_seeds:
        assert trained_steps(out / "train" / f"tact_seed{seed}") == TINY.steps
    timings = [json.loads(line) for line in (out / "timings.jsonl").read_text().splitlines()]
    assert {t["device"] for t in timings if t["stage"] == "train" and t["policy"] == "tact"} == {"cpu"}
    assert "| eval | 16 trials |" in (out / "results.md").read_text()
    _assert_same_report(out, _local_eval_of(out, TINY, tmp_path, jobs=2))


DRIVER = """
import sys, ray
from lerobot_tact.commands.reproduce import run_study
from lerobot_tact.study import Study
from lerobot_tact.study_ray import RayStudy
from tests.lerobot_tact.test_study import TINY
ray.init(address="local", num_cpus=2, include_dashboard=False)
study = RayStudy(Study(TINY, sys.argv[1], log=lambda m: print(m, flush=True)), progress=False)
sys.exit(run_study(study, ["record", "train", "eval", "report"]))
"""


def _trainers_of(out: pathlib.Path) -> list[int]:
    """Pids of the lerobot-train processes writing under ``out``."""
    pids = []
    for proc in pathlib.Path("/proc").iterdir():
        try:
            cmd = (proc / "cmdline").read_bytes().replace(b"\0", b" ").decode()
        except (OSError, ValueError):
            continue
        if "lerobot_train" in cmd and str(out) in cmd:
            pids.append(int(proc.name))
    return pids


def _train_commands(log: pathlib.Path) -> int:
    """How many times a trainer was started on a run (each start writes its command line to the run's log)."""
    return sum("lerobot.scripts.lerobot_train" in line for line in log.read_text().splitlines())


@pytest.mark.slow  # the tiny study twice over (stopped after its first training, then resumed): 3-6 min
def test_a_driver_stopped_after_the_first_training_resumes_without_redoing_anything(ray_local, tmp_path):
    out = tmp_path / "ray"
    env = {**os.environ, "MUJOCO_GL": "egl", "HF_HUB_OFFLINE": "1"}
    with (tmp_path / "driver.txt").open("w") as log:
        proc = subprocess.Popen(
            [sys.executable, "-c", DRIVER, str(out)], env=env, stdout=log, stderr=subprocess.STDOUT
        )
    runs = [out / "train" / f"tact_seed{s}" for s in TINY.train_seeds]
    deadline = time.time() + 400
    while not any(trained_steps(r) >= TINY.steps for r in runs):
        if proc.poll() is not None or time.time() > deadline:
            proc.kill()
            pytest.fail(f"no training finished:\n{(tmp_path / 'driver.txt').read_text()[-3000:]}")
        time.sleep(0.5)
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=120) == 128 + signal.SIGTERM
    text = (tmp_path / "driver.txt").read_text()
    assert "stopped by SIGTERM" in text and "rerun the same command to resume" in text
    deadline = time.time() + 30
    while _trainers_of(out) and time.time() < deadline:  # a trainer in flight dies with its Ray worker
        time.sleep(0.5)
    assert _trainers_of(out) == []
    finished = [r for r in runs if trained_steps(r) >= TINY.steps]
    assert finished and all(_train_commands(r.parent / f"{r.name}.log") == 1 for r in finished)
    kept = _records(out) if (out / "trials.jsonl").exists() else []

    left = sum(not Study(TINY, out)._finished(r, s) for s in TINY.train_seeds for r in ("tact", "replay"))
    logs = []
    RayStudy(Study(TINY, out, log=logs.append), progress=False).run()
    assert (
        f"[ray] train: {left} tasks ({4 - left} runs done, skipped); lerobot-train asks {{'num_cpus': 2}}"
        in logs
    )
    for r in finished:  # not trained again: one trainer start, one timing line
        assert _train_commands(r.parent / f"{r.name}.log") == 1
    timings = [json.loads(line) for line in (out / "timings.jsonl").read_text().splitlines()]
    for r in finished:  # at most one: a run done on disk whose result had not reached the driver has none
        assert [t["run"] for t in timings if t["stage"] == "train"].count(r.name) <= 1
    assert all(trained_steps(r) == TINY.steps for r in runs)
    recs = _records(out)
    assert len(recs) == len({trial_key(r) for r in recs}) == len(trials(TINY))  # complete, none twice
    assert recs[: len(kept)] == kept  # the trials written before the stop were kept as they were
    assert f"[ray] eval: {len(kept)} trials done, {16 - len(kept)} to run" in " ".join(logs)
    _assert_same_report(out, _local_eval_of(out, TINY, tmp_path, jobs=2))
    with open(out / "summary.csv") as f:
        assert sum(1 for _ in csv.DictReader(f)) == 18  # 2 policies x 3 conditions (with all) x 3 seeds (all)
