"""The study runner: a tiny preset with two training seeds end to end (outputs, schema, statistics), resume,
torn lines, an older run's folder, plots and tables from a fixture."""

from __future__ import annotations

import csv
import dataclasses
import json
import subprocess

import pytest

from lerobot_tact import study_plots
from lerobot_tact.errors import TactError
from lerobot_tact.study import (
    CONDITIONS,
    PRESETS,
    STUDY_TASKS,
    Preset,
    Study,
    TrialJob,
    episode_subset,
    markdown,
    replay_seed,
    summarize,
    trial_seed,
    trials,
)

TINY = Preset(
    name="tiny",
    policies=("tact", "replay"),
    conditions=("baseline", "texture_checker_red"),
    positions=(0.0, 0.1),
    train_positions=(0.0,),
    episodes_per_position=1,
    steps=2,
    batch_size=2,
    size="tiny",
    max_episode_steps=3,
    train_seeds=(1000, 1001),
)

TRIAL_FIELDS = {
    "policy",
    "train_seed",
    "condition",
    "p",
    "seed",
    "preset",
    "env",
    "success",
    "fall",
    "failure_reason",
    "steps",
}


@pytest.fixture(scope="module")
def tiny_study(tmp_path_factory):
    out = tmp_path_factory.mktemp("study")
    logs = []
    Study(TINY, out, log=logs.append).run()
    return out, logs


def _records(out):
    return [json.loads(line) for line in (out / "trials.jsonl").read_text().splitlines()]


@pytest.mark.slow  # the tiny study: two lerobot-train runs, 25-45 s on 2 cores
def test_tiny_preset_writes_every_output_with_its_schema(tiny_study):
    from lerobot_tact.envs.registration import TASK_GYM_IDS

    out, logs = tiny_study
    recs = _records(out)
    assert len(recs) == 2 * 2 * 2 * 2  # policies x training seeds x conditions x positions
    assert all(set(r) >= TRIAL_FIELDS for r in recs)
    assert {(r["policy"], r["train_seed"], r["condition"], r["p"]) for r in recs} == {
        (pol, s, c, p)
        for pol in TINY.policies
        for s in TINY.train_seeds
        for c in TINY.conditions
        for p in TINY.positions
    }
    assert {r["env"] for r in recs} == {TASK_GYM_IDS["reorient"]}
    assert all(1 <= r["steps"] <= TINY.max_episode_steps for r in recs)
    assert all(r["success"] == (r["failure_reason"] == "") for r in recs)
    assert json.loads((out / "preset.json").read_text())["train_seeds"] == [1000, 1001]
    for seed in TINY.train_seeds:  # one lerobot-train run and one Replay per seed, each with its seed
        trained = out / "train" / f"tact_seed{seed}" / "checkpoints" / "last"
        assert json.loads((trained / "training_state" / "training_step.json").read_text())["step"] == 2
        assert json.loads((trained / "pretrained_model" / "train_config.json").read_text())["seed"] == seed
        replay = out / "train" / f"replay_seed{seed}" / "checkpoints" / "last" / "pretrained_model"
        assert json.loads((replay / "config.json").read_text())["seed"] == seed
    assert not (out / "train" / "tact").exists()
    for png in ("A_baseline", "E_texture", "per_position"):
        assert (out / "plots" / f"{png}.png").stat().st_size > 1000


@pytest.mark.slow  # the tiny study: two lerobot-train runs, 25-45 s on 2 cores
def test_tiny_report_has_intervals_per_seed_rows_paired_tests_and_cost(tiny_study):
    out, _ = tiny_study
    recs = _records(out)
    with open(out / "summary.csv") as f:
        rows = list(csv.DictReader(f))
    seeds = ["all", "1000", "1001"]
    assert [(r["policy"], r["condition"], r["train_seed"]) for r in rows] == [
        (pol, c, s)
        for pol in ("tact", "replay")
        for c in ("baseline", "texture_checker_red", "all")
        for s in seeds
    ]
    by = {(r["policy"], r["condition"], r["train_seed"]): r for r in rows}
    for pol in ("tact", "replay"):
        pooled = by[(pol, "baseline", "all")]
        k = sum(r["success"] for r in recs if r["policy"] == pol and r["condition"] == "baseline")
        assert (int(pooled["trials"]), int(pooled["successes"])) == (4, k)  # 2 seeds x 2 positions
        assert 0 <= float(pooled["ci_low"]) <= k / 4 <= float(pooled["ci_high"]) <= 1
        assert float(pooled["ci_high"]) - float(pooled["ci_low"]) > 0.3  # 4 trials: a wide interval
        per_seed = [int(by[(pol, "baseline", s)]["successes"]) for s in ("1000", "1001")]
        assert sum(per_seed) == k and all(int(by[(pol, "baseline", s)]["trials"]) == 2 for s in seeds[1:])
        assert float(pooled["seed_mean"]) == pytest.approx(sum(per_seed) / 4)
        assert pooled["seed_sd"] != ""
        assert int(by[(pol, "all", "all")]["trials"]) == 8
    replay = by[("replay", "baseline", "all")]
    # 2 boxes (positions), each tried with both training seeds: 2 pairs per box, the sign-flip test.
    assert int(replay["vs_tact_pairs"]) == 4 and replay["vs_tact_test"] == "sign-flip permutation"
    assert 0 <= float(replay["vs_tact_p"]) <= 1
    assert by[("replay", "all", "all")]["vs_tact_pairs"] == "8"
    assert by[("tact", "baseline", "all")]["vs_tact_p"] == ""  # TACT is the reference
    md = (out / "results.md").read_text()
    assert "training seeds [1000, 1001]" in md and "2 steps" in md
    assert "| policy | baseline | texture_checker_red | total | falls |" in md
    assert "| tact | 1000 |" in md and "| tact | 1001 |" in md and "| replay | mean ± SD |" in md
    assert "Wilson 95 % interval" in md and "exact McNemar test" in md and "paired binary outcomes" in md
    assert "| replay | baseline | 4 |" in md and "| replay | all conditions | 8 |" in md
    assert "## Cost" in md and "logical cores" in md and "torch device" in md
    for run in ("tact_seed1000", "tact_seed1001", "replay_seed1000", "replay_seed1001"):
        assert f"| train | {run} |" in md
    assert "| eval | 16 trials |" in md and "| record | demonstrations |" in md
    stages = [json.loads(line)["stage"] for line in (out / "timings.jsonl").read_text().splitlines()]
    assert stages == ["record", "train", "train", "train", "train", "eval"]


@pytest.mark.slow  # the tiny study: two lerobot-train runs, 25-45 s on 2 cores
def test_rerun_skips_finished_work_and_reruns_only_a_torn_trial(tiny_study, monkeypatch):
    out, _ = tiny_study
    before = _records(out)

    def no_training(*a, **k):
        raise AssertionError("a finished training run was started again")

    monkeypatch.setattr(subprocess, "call", no_training)
    logs = []
    Study(TINY, out, log=logs.append).run(["record", "train", "eval"])
    assert _records(out) == before
    assert any("16 trials done, 0 to run" in m for m in logs)
    assert any("tact_seed1001: done, skipped" in m for m in logs)
    # A killed run: the last trial was half written.
    lines = (out / "trials.jsonl").read_text().splitlines()
    (out / "trials.jsonl").write_text("\n".join(lines[:-1]) + "\n" + lines[-1][:10])
    logs.clear()
    Study(TINY, out, log=logs.append).run(["eval"])
    assert any("15 trials done, 1 to run" in m for m in logs)
    after = Study(TINY, out).done_trials()
    assert len(after) == 16


def _legacy_copy(out, tmp_path):
    """The tiny study's seed-1000 part as a run from before the seeds would have left it."""
    import shutil

    old = tmp_path / "old"
    for run in ("tact", "replay"):
        shutil.copytree(out / "train" / f"{run}_seed1000", old / "train" / run)
    shutil.copytree(out / "data", old / "data")
    legacy = [{k: v for k, v in r.items() if k not in ("train_seed", "env")} for r in _records(out)]
    legacy = [r for r, full in zip(legacy, _records(out), strict=True) if full["train_seed"] == 1000]
    (old / "trials.jsonl").write_text("".join(json.dumps(r) + "\n" for r in legacy))
    preset = {k: v for k, v in json.loads((out / "preset.json").read_text()).items() if k != "train_seeds"}
    (old / "preset.json").write_text(json.dumps({**preset, "train_seed": 1000}))
    return old


@pytest.mark.slow  # the tiny study: two lerobot-train runs, 25-45 s on 2 cores
def test_an_older_runs_folder_renders_as_it_is_and_its_runs_and_trials_are_reused(
    tiny_study, tmp_path, monkeypatch
):
    from lerobot_tact.cli import main

    old = _legacy_copy(tiny_study[0], tmp_path)
    before = (old / "trials.jsonl").read_bytes()
    assert main(["reproduce", "--report-only", "--out", str(old)]) == 0  # its own preset.json, one seed
    assert (old / "trials.jsonl").read_bytes() == before  # rendered, not rewritten
    md = (old / "results.md").read_text()
    assert "training seeds [1000]" in md and "env id not recorded" in md and "| tact | 1000 |" in md
    assert "mean ± SD" not in md and "No stage times recorded" in md

    def no_training(*a, **k):
        raise AssertionError("a finished training run was started again")

    monkeypatch.setattr(subprocess, "call", no_training)
    logs = []
    one_seed = dataclasses.replace(TINY, train_seeds=(1000,))
    Study(one_seed, old, log=logs.append).run(["train", "eval"])
    assert any("8 trials done, 0 to run" in m for m in logs)
    assert any(m == "[train] tact: done, skipped" for m in logs)  # the old folder, trained with seed 1000
    assert {r["train_seed"] for r in _records(old)} == {1000}  # written into the older trials
    assert not (old / "train" / "tact_seed1000").exists()


FIXTURE = [
    {
        "policy": pol,
        "train_seed": 1000,
        "condition": cond,
        "p": p,
        "seed": 0,
        "success": ok,
        "fall": fall,
        "failure_reason": why,
    }
    for pol, rate in (("tact", 0.9), ("tact_wo_vision", 0.5), ("replay", 0.2))
    for cond in CONDITIONS
    for i, p in enumerate([-0.2 + 0.02 * k for k in range(10)])
    for ok, fall, why in [(i < 10 * rate, pol == "replay" and i == 9, "" if i < 10 * rate else "fall")]
]


def test_plots_and_tables_from_a_fixed_fixture(tmp_path):
    paths = study_plots.plot_all(FIXTURE, tmp_path)
    assert sorted(p.stem for p in paths) == sorted([*study_plots.GROUPS, "per_position"])
    seen = list(dict.fromkeys(r["policy"] for r in FIXTURE))
    assert study_plots.policy_order(FIXTURE) == seen
    assert study_plots.policy_order(FIXTURE, ["nope", seen[-1]]) == [seen[-1], *seen[:-1]]
    assert all(p.stat().st_size > 1000 for p in paths)
    rows = summarize(FIXTURE)
    tact = next(r for r in rows if r["policy"] == "tact" and r["condition"] == "baseline")
    assert (tact["trials"], tact["successes"], tact["success_rate"], tact["falls"]) == (10, 9, 0.9, 0)
    assert (tact["ci_low"], tact["ci_high"]) == pytest.approx((0.5958, 0.9821), abs=1e-4)  # Wilson, 9/10
    replay = [r for r in rows if r["policy"] == "replay" and r["condition"] != "all"]
    assert all(r["falls"] == 1 for r in replay)
    # Replay fails at 8 of the 9 positions TACT succeeds at, and succeeds nowhere TACT fails: p = 2 / 2^7.
    cmp = next(r for r in rows if r["policy"] == "replay" and r["condition"] == "baseline")
    assert (cmp["tact_only"], cmp["other_only"], cmp["vs_tact_diff"]) == (7, 0, 0.7)
    assert cmp["vs_tact_p"] == pytest.approx(2 / 2**7)
    md = markdown(PRESETS["quick"], rows, FIXTURE, paths, tmp_path)
    assert "| tact | 90 [60, 98] (9/10) |" in md and f"| {len(CONDITIONS)}/{10 * len(CONDITIONS)} |" in md
    assert "| replay | baseline | 10 | 7 | 0 | +70 [" in md
    assert "each box placed uniformly within +-0.04 m of its position" in md  # the quick preset's jitter
    assert "placed uniformly" not in markdown(PRESETS["paper"], rows, FIXTURE, paths, tmp_path)


def test_data_subsets_are_the_first_demos_of_each_position():
    eps = [{"episode_index": i, "box_position": [-0.1, 0.0, 0.1][i // 10]} for i in range(30)]
    assert episode_subset(eps, 1.0, (-0.1, 0.0, 0.1)) == list(range(30))
    assert episode_subset(eps, 0.2, (-0.1, 0.0, 0.1)) == [0, 1, 10, 11, 20, 21]
    assert episode_subset(eps, 0.01, (0.0,)) == [10]  # never empty


def _offline_hub(monkeypatch, tmp_path):
    """An empty torch hub cache, and a download that fails as it does without network."""
    import urllib.error

    import torch

    monkeypatch.setattr(torch.hub, "get_dir", lambda: str(tmp_path / "hub"))

    def no_network(url, **kw):
        raise urllib.error.URLError("[Errno -2] Name or service not known")

    monkeypatch.setattr(torch.hub, "load_state_dict_from_url", no_network)


def test_offline_imagenet_backbone_is_refused_before_anything_is_recorded(tmp_path, monkeypatch):
    _offline_hub(monkeypatch, tmp_path)
    pretrained = dataclasses.replace(TINY, pretrained_backbone=True)
    with pytest.raises(TactError, match=r"resnet18-f37072fd\.pth.*not in the torch hub cache.*download"):
        Study(pretrained, tmp_path / "out").run()
    assert not (tmp_path / "out").exists()
    Study(pretrained, tmp_path / "rec").run(stages=["record"])  # recording needs no weights
    assert (tmp_path / "rec" / "data").is_dir()


def test_a_cached_imagenet_backbone_is_used_without_network(tmp_path, monkeypatch):
    from lerobot_tact.training import ensure_backbone_weights

    _offline_hub(monkeypatch, tmp_path)
    cached = tmp_path / "hub" / "checkpoints" / "resnet18-f37072fd.pth"
    cached.parent.mkdir(parents=True)
    cached.write_bytes(b"weights")
    assert ensure_backbone_weights() == cached


TINY_LIFT = Preset(
    name="tiny_lift",
    task="lift",
    policies=("replay",),
    conditions=("lift_large", "lift_unseen"),
    positions=(0.0,),
    train_positions=(0.0,),
    episodes_per_position=2,
    train_widths=(0.21, 0.27),
    steps=2,
    max_episode_steps=3,
    train_seeds=(1000, 1001),
)


def test_tiny_lift_study_records_each_width_and_evaluates_the_unseen_one(tmp_path):
    """The Table I path: demonstrations at the preset's widths in turn, trials at each condition's width.

    Two training seeds (Replay only: no lerobot-train run), their rows in the report, a rerun that skips.
    """
    from lerobot_tact.envs.registration import TASK_GYM_IDS
    from lerobot_tact.recording import read_episode_meta

    Study(TINY_LIFT, tmp_path, log=lambda m: None).run()
    meta = read_episode_meta(tmp_path / "data" / "kaleido_box_lift")
    assert [m["box_width"] for m in meta] == pytest.approx([0.21, 0.27])
    recs = {r["condition"]: r for r in _records(tmp_path)}
    assert set(recs) == {"lift_large", "lift_unseen"}
    assert recs["lift_large"]["options"]["box_width"] == pytest.approx(0.21)
    assert recs["lift_unseen"]["options"]["box_width"] == pytest.approx(0.35)
    md = (tmp_path / "results.md").read_text()
    assert TASK_GYM_IDS["lift"] in md and "| policy | lift_large | lift_unseen | total | falls |" in md
    assert "box widths [0.21, 0.27] m" in md
    assert (tmp_path / "plots" / "T1_lift.png").stat().st_size > 1000
    assert sorted((r["train_seed"], r["condition"]) for r in _records(tmp_path)) == [
        (s, c) for s in (1000, 1001) for c in ("lift_large", "lift_unseen")
    ]
    assert "| replay | 1000 |" in md and "| replay | 1001 |" in md and "| replay | mean ± SD |" in md
    assert "Wilson 95 % interval" in md and "TACT against" not in md  # no TACT: nothing to compare
    assert "| train | replay_seed1001 |" in md and "| eval | 4 trials |" in md
    logs = []
    Study(TINY_LIFT, tmp_path, log=logs.append).run(["train", "eval"])
    assert (
        "[train] replay_seed1001: done, skipped" in logs
        and "[eval] 4 trials done, 0 to run with 1 job(s)" in logs
    )


def test_preset_and_study_errors(tmp_path):
    with pytest.raises(TactError, match="unknown policies"):
        Preset(name="x", policies=("act",), conditions=("baseline",))
    with pytest.raises(TactError, match="unknown conditions"):
        Preset(name="x", policies=("tact",), conditions=("night",))
    with pytest.raises(TactError, match="unknown study task"):
        Preset(name="x", task="juggle", policies=("tact",), conditions=("baseline",))
    with pytest.raises(TactError, match="not reorient conditions; valid: baseline"):
        Preset(name="x", policies=("tact",), conditions=("lift_small",))
    with pytest.raises(TactError, match="not lift conditions; valid: lift_small"):
        Preset(name="x", task="lift", policies=("tact",), conditions=("baseline",))
    with pytest.raises(TactError, match="lift study only"):
        Preset(name="x", policies=("tact",), conditions=("baseline",), train_widths=(0.27,))
    for jitter in (-0.01, 0.05):  # the default positions are 0.1 m apart
        with pytest.raises(TactError, match=rf"train_position_jitter {jitter} m must be >= 0 .* \(0.05 m\)"):
            Preset(name="x", policies=("tact",), conditions=("baseline",), train_position_jitter=jitter)
    with pytest.raises(TactError, match="jobs"):
        Study(TINY, tmp_path, jobs=0)
    with pytest.raises(TactError, match="unknown stages"):
        Study(TINY, tmp_path).run(["fly"])


def test_eval_workers_start_single_threaded_and_the_parent_env_is_restored(monkeypatch):
    import os

    from lerobot_tact import study

    monkeypatch.delenv("OMP_NUM_THREADS", raising=False)
    monkeypatch.setenv("OPENBLAS_NUM_THREADS", "3")  # a user's own choice is kept
    with study._single_threaded_children():
        assert os.environ["OMP_NUM_THREADS"] == "1" and os.environ["OPENBLAS_NUM_THREADS"] == "3"
    assert "OMP_NUM_THREADS" not in os.environ and os.environ["OPENBLAS_NUM_THREADS"] == "3"


def test_a_study_at_a_lower_control_rate_records_and_evaluates_at_it_and_keeps_its_folder(tmp_path):
    """``control_hz`` reaches the demonstrations and the trials; the folder then refuses another rate."""
    from lerobot_tact.recording import read_episode_meta

    slow = dataclasses.replace(TINY_LIFT, control_hz=50)
    Study(slow, tmp_path, log=lambda m: None).run()
    assert {m["control_hz"] for m in read_episode_meta(tmp_path / "data" / "kaleido_box_lift")} == {50}
    assert {r["control_hz"] for r in _records(tmp_path)} == {50}
    assert "Whole-body controller at 50 Hz." in (tmp_path / "results.md").read_text()
    with pytest.raises(TactError, match=r"control_hz 50 \[Hz\], not 500: use the same rate"):
        Study(TINY_LIFT, tmp_path, log=lambda m: None).run(["eval"])
    with pytest.raises(TactError, match="control_hz 30 is not allowed; valid: 500, 250, 100, 50"):
        dataclasses.replace(TINY_LIFT, control_hz=30)


def test_reproduce_takes_subsets_seeds_and_a_control_rate(tmp_path, capsys):
    from lerobot_tact.cli import main

    out = tmp_path / "run"
    args = ["reproduce", "--preset", "lift_quick", "--out", str(out), "--stages", ","]
    assert main([*args, "--policies", "tact,replay", "--control-hz", "100"]) == 0
    written = json.loads((out / "preset.json").read_text())
    assert written["policies"] == ["tact", "replay"] and written["control_hz"] == 100
    assert main([*args, "--policies", "tact,act"]) == 2
    assert "valid are the 'lift_quick' preset's tact, tact_wo_vision" in capsys.readouterr().err
    assert main([*args, "--control-hz", "30"]) == 2
    assert "control_hz 30 is not allowed" in capsys.readouterr().err
    assert main(args) == 2  # the folder holds the 100 Hz run
    assert "control_hz 100 [Hz], not 500" in capsys.readouterr().err
    again = [*args, "--control-hz", "100"]
    assert main([*again, "--seeds", "1001,1002", "--conditions", "lift_unseen"]) == 0
    written = json.loads((out / "preset.json").read_text())  # the folder keeps the earlier run's too
    assert written["train_seeds"] == [1000, 1001, 1002] and "lift_unseen" in written["conditions"]
    chunks = [*args[:4], str(tmp_path / "chunks"), *args[5:]]
    for seed in ("1001", "1000"):
        assert main([*chunks, "--seeds", seed, "--conditions", "lift_small", "--policies", "tact"]) == 0
    written = json.loads((tmp_path / "chunks" / "preset.json").read_text())
    assert written["train_seeds"] == [1001, 1000]
    assert written["conditions"] == ["lift_small"] and written["policies"] == ["tact"]
    assert main([*again, "--seeds", "1001,x"]) == 2
    assert "--seeds '1001,x': give comma-separated integers" in capsys.readouterr().err
    assert main([*again, "--seeds", "7,7"]) == 2
    assert "train_seeds [7, 7] must be one or more distinct integers" in capsys.readouterr().err
    assert main([*again, "--conditions", "baseline"]) == 2
    assert "valid are the 'lift_quick' preset's lift_small" in capsys.readouterr().err
    assert main(["reproduce", "--report-only", "--out", str(out)]) == 2
    assert "--report-only: no trials at" in capsys.readouterr().err


def test_trials_are_the_same_for_every_policy_and_replay_draws_anew_per_training_seed():
    plan = trials(TINY)
    assert len(plan) == 16 and [t["train_seed"] for t in plan[:4]] == [1000] * 4  # a checkpoint's together
    by_policy = {}
    for t in plan:
        by_policy.setdefault(t["policy"], []).append({k: v for k, v in t.items() if k != "policy"})
    assert by_policy["tact"] == by_policy["replay"]
    env_seeds = {(t["train_seed"], t["condition"], t["p"]): trial_seed(t) for t in plan}
    for c in TINY.conditions:  # the same box for every condition, policy and training seed
        for p in TINY.positions:
            assert env_seeds[(1000, c, p)] == env_seeds[(1001, c, p)] == env_seeds[(1000, "baseline", p)]
    assert len(set(env_seeds.values())) == len(TINY.positions)
    # Replay's draw of demonstrations: another per training seed, reproducible.
    draws = {replay_seed(ts, s) for ts in TINY.train_seeds for s in set(env_seeds.values())}
    assert len(draws) == 4 and replay_seed(1000, 100) == replay_seed(1000, 100)


def test_a_trial_job_names_its_checkpoint_env_and_options_and_the_runs_to_train_are_listed_once(tmp_path):
    study = Study(TINY, tmp_path)
    red = next(t for t in trials(TINY) if t["condition"] == "texture_checker_red" and t["policy"] == "tact")
    job = study.trial_job(red)
    assert job == TrialJob(
        checkpoint=str(study.checkpoint("tact", red["train_seed"])),
        env_task="KaleidoBoxReorient-v8",
        trial=red,
        options={"box_position": red["p"], "texture": "checker_red", "size_scale": 1.0, "admittance": True},
        max_episode_steps=3,
        preset="tiny",
        control_hz=500,
    )
    assert list(job.options) == ["box_position", "texture", "size_scale", "admittance"]  # the records' order
    with pytest.raises(dataclasses.FrozenInstanceError):
        job.preset = "other"
    assert study.unfinished_runs() == [("tact", 1000), ("replay", 1000), ("tact", 1001), ("replay", 1001)]
    assert study.unfinished_runs(replay=False) == [("tact", 1000), ("tact", 1001)]


def test_presets_train_three_seeds_and_cover_the_papers_six_conditions():
    from lerobot_tact.study_plots import GROUPS

    for name in ("quick", "lift_quick", "bag_quick"):
        assert PRESETS[name].train_seeds == (1000, 1001, 1002)
    assert PRESETS["paper"].train_seeds == PRESETS["lift_paper"].train_seeds == (1000,)
    quick, data = PRESETS["quick"], PRESETS["quick_data"]
    covered = {c for p in (quick, data) for c in p.conditions}
    for group in ("A_baseline", "C_data", "D_size", "E_texture", "F_admittance"):
        assert {c for c, _ in GROUPS[group][1]} - {"data_20"} <= covered, group
    assert {"tact_gcn1", "tact_gcn2", "tact_gcn3"} <= set(quick.policies)  # B: the GCN variants
    assert data.conditions == ("baseline", "data_80", "data_60", "data_40")
    assert [CONDITIONS[c].options["size_scale"] for c in quick.conditions if c.startswith("size")] == [
        pytest.approx(x) for x in (1.08, 1.04, 0.96, 0.92)
    ]
    assert all(CONDITIONS[c].data_fraction == 1.0 for c in quick.conditions)  # D: evaluation only
    assert data.train_position_jitter == quick.train_position_jitter == 0.04


def test_preset_from_an_older_preset_json_and_seed_errors():
    old = json.loads(json.dumps(dataclasses.asdict(PRESETS["lift_quick"])))
    del old["train_seeds"]
    old["train_seed"] = 1001
    assert Preset.from_dict(old) == dataclasses.replace(PRESETS["lift_quick"], train_seeds=(1001,))
    with pytest.raises(TactError, match=r"unknown preset fields \['colour'\]"):
        Preset.from_dict({**old, "colour": "red"})
    for bad in ((), (1000, 1000), (-1,), (1.5,)):
        with pytest.raises(TactError, match=r"train_seeds .* must be one or more distinct integers"):
            dataclasses.replace(TINY, train_seeds=bad)


def test_bag_preset_has_the_papers_few_demonstrations_and_trials_on_other_seeds_than_theirs():
    bag = PRESETS["bag_quick"]
    assert bag.task == "bag_hug" and STUDY_TASKS["bag_hug"][0] == "KaleidoBagHug-v1"
    assert set(bag.policies) == {"tact", "tact_wo_vision", "tact_wo_tactile", "replay"}
    assert 8 <= len(bag.train_positions) * bag.episodes_per_position <= 10  # the paper's 8 per motion
    assert set(bag.train_positions) <= set(bag.positions)
    demo_seeds = {1000 * i + k for i in range(len(bag.train_positions)) for k in range(10)}  # with retries
    assert not set(bag.seeds) & demo_seeds  # each seed draws the bag's hidden physics
    assert [CONDITIONS[c].task for c in bag.conditions] == ["bag_hug"]
    with pytest.raises(TactError, match="not bag_hug conditions; valid: bag_baseline"):
        dataclasses.replace(bag, conditions=("baseline",))
