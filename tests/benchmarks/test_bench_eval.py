"""benchmarks/bench_eval.py: argument checks, the throughput table, RSS roles and the profile's groups."""

from __future__ import annotations

import importlib.util
import os
import pathlib
import subprocess
import sys
import time

import numpy as np
import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]


def _load():
    spec = importlib.util.spec_from_file_location("bench_eval", ROOT / "benchmarks" / "bench_eval.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules["bench_eval"] = module  # dataclasses look their module up while the class is built
    spec.loader.exec_module(module)
    return module


be = _load()


# ---------------------------------------------------------------------------------------------- arguments
def test_batch_sizes_parse_in_order_and_a_bad_one_is_named():
    assert be.parse_batch_sizes("1,2,4") == [1, 2, 4]
    assert be.parse_batch_sizes(" 4, 1") == [4, 1]
    with pytest.raises(ValueError, match=r"--batch-sizes '1,x': 'x' is not an integer"):
        be.parse_batch_sizes("1,x")
    with pytest.raises(ValueError, match=r"--batch-sizes '1,0': 0 is not >= 1"):
        be.parse_batch_sizes("1,0")
    with pytest.raises(ValueError, match=r"--batch-sizes '2,2': 2 is given twice"):
        be.parse_batch_sizes("2,2")


def test_check_args_names_the_value_and_what_is_allowed():
    be.check_args(4, [1, 2, 4], 50, 1)  # the defaults pass
    be.check_args(10, [5], 1, 3)
    with pytest.raises(ValueError, match=r"--episodes 11: valid: 1\.\.10"):
        be.check_args(11, [1], 50, 1)
    with pytest.raises(ValueError, match=r"--episodes 0: valid: 1\.\.10"):
        be.check_args(0, [1], 50, 1)
    with pytest.raises(ValueError, match=r"3 does not divide --episodes 4 .*valid: 1, 2, 4$"):
        be.check_args(4, [1, 3], 50, 1)
    with pytest.raises(ValueError, match=r"8 does not divide --episodes 4"):
        be.check_args(4, [8], 50, 1)
    with pytest.raises(ValueError, match=r"--max-steps 0: valid: an integer >= 1"):
        be.check_args(4, [1], 0, 1)
    with pytest.raises(ValueError, match=r"--rounds 0: valid: an integer >= 1"):
        be.check_args(4, [1], 5, 0)


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--episodes", "12"], "--episodes 12: valid: 1..10"),
        (["--batch-sizes", "1,3"], "3 does not divide --episodes 4"),
        (["--batch-sizes", "two"], "'two' is not an integer"),
        (["--profile-rate", "0"], "--profile-rate 0: valid: 1..1000"),
        (["--task", "juggle"], "--task 'juggle': valid: reorient, lift, carry"),
    ],
)
def test_main_refuses_bad_arguments_before_doing_anything(argv, message, capsys, tmp_path):
    work = tmp_path / "work"
    with pytest.raises(SystemExit) as e:
        be.main([*argv, "--workdir", str(work)])
    assert e.value.code == 2
    assert message in capsys.readouterr().err
    assert not work.exists()  # nothing built


def test_eval_command_carries_the_run_settings(tmp_path):
    cmd = be.eval_command(tmp_path / "ckpt", tmp_path / "out", "KaleidoBoxLift-v8", 4, 2, 30)
    assert cmd[:3] == [sys.executable, "-m", "lerobot.scripts.lerobot_eval"]
    for arg in (
        f"--policy.path={tmp_path / 'ckpt'}",
        "--env.type=kaleido_box",
        "--env.task=KaleidoBoxLift-v8",
        "--env.episode_length=30",
        "--eval.n_episodes=4",
        "--eval.batch_size=2",
        f"--output_dir={tmp_path / 'out'}",
    ):
        assert arg in cmd


# ---------------------------------------------------------------------------------------------- steps
def test_stepped_counts_every_env_of_a_batch_until_its_longest_episode():
    assert be.stepped([5, 5, 3, 4], 1) == 17
    assert be.stepped([5, 2, 3, 4], 2) == 2 * 5 + 2 * 4
    assert be.stepped([5, 2, 3, 4], 4) == 4 * 5


def test_video_lengths_are_the_frames_of_each_episode_video_in_episode_order(tmp_path):
    import av

    videos = tmp_path / "videos" / "kaleido_box_0"
    videos.mkdir(parents=True)
    for i, n in ((0, 3), (1, 5), (10, 2), (2, 4)):
        with av.open(str(videos / f"eval_episode_{i}.mp4"), mode="w") as c:
            stream = c.add_stream("libx264", rate=10)
            stream.width, stream.height, stream.pix_fmt = 32, 24, "yuv420p"
            for k in range(n):
                frame = av.VideoFrame.from_ndarray(np.full((24, 32, 3), 20 * k, np.uint8), format="rgb24")
                c.mux(stream.encode(frame))
            c.mux(stream.encode())
    assert be.video_lengths(tmp_path / "videos") == [3, 5, 4, 2]  # 0, 1, 2, 10: by number, not by name


# ---------------------------------------------------------------------------------------------- memory
def test_process_roles_of_a_forkserver_tree():
    fs = "python -c from multiprocessing.forkserver import main; main(8, 9)"
    procs = {
        100: (1, "python -m lerobot.scripts.lerobot_eval"),
        101: (100, fs),
        102: (100, "python -c from multiprocessing.resource_tracker import main;main(5)"),
        103: (101, fs),  # the workers run the forkserver's command line
        104: (101, fs),
        105: (100, "python other_child.py"),
    }
    roles = be.process_roles(procs, 100)
    assert roles == {100: "main", 101: "helper", 102: "helper", 103: "worker", 104: "worker", 105: "worker"}


def test_rss_poller_sees_the_root_and_a_child_worker():
    code = "import time; x = b'x' * (64 * 2**20); time.sleep(1.0)"  # filled: its pages are resident
    parent = subprocess.Popen(
        [sys.executable, "-c", f"import subprocess, sys; subprocess.run([sys.executable, '-c', {code!r}])"]
    )
    with be.RssPoller(parent.pid, interval=0.05) as poller:
        parent.wait(timeout=20)
    s = poller.summary()
    assert s["workers"] == 1
    assert s["worker_rss_mb"] > 64  # the child's 64 MiB buffer
    assert 0 < s["main_rss_mb"] < s["worker_rss_mb"]
    assert s["tree_rss_mb"] >= s["worker_rss_mb"]


def test_proc_fallback_reads_this_process_tree():
    child = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(2)"])
    try:
        deadline = time.monotonic() + 5
        tree = be._proc_tree(os.getpid())
        while child.pid not in tree and time.monotonic() < deadline:
            time.sleep(0.05)
            tree = be._proc_tree(os.getpid())
        assert tree[os.getpid()][2] > 0
        assert tree[child.pid][0] == os.getpid()
        assert "time.sleep(2)" in tree[child.pid][1]
    finally:
        child.kill()
        child.wait()
    assert be._proc_tree(child.pid) == {}


# ---------------------------------------------------------------------------------------------- table
def _run(b, wall, loop, steps=100, main=1000.0, worker=None, tree=1000.0):
    lengths = [steps // 4] * 4
    return {
        "batch_size": b,
        "wall_s": wall,
        "loop_s": loop,
        "lengths": lengths,
        "ep_steps": sum(lengths),
        "env_steps": be.stepped(lengths, b),
        "main_rss_mb": main,
        "worker_rss_mb": worker,
        "workers": 0 if worker is None else b,
        "tree_rss_mb": tree,
    }


def test_median_runs_takes_each_metric_median_and_rates_per_run():
    m = be.median_runs([_run(1, 50.0, 40.0), _run(1, 60.0, 20.0), _run(1, 40.0, 25.0)])
    assert m["wall_s"] == 50.0 and m["loop_s"] == 25.0 and m["rounds"] == 3
    assert m["steps_per_s"] == pytest.approx(100 / 50)
    assert m["loop_steps_per_s"] == pytest.approx(100 / 25)  # the median of 2.5, 5, 4
    assert m["worker_rss_mb"] is None


def test_ratios_and_table_against_the_first_batch_size():
    rows = [
        be.median_runs([_run(1, 50.0, 40.0, tree=1000.0)]),
        be.median_runs([_run(2, 40.0, 20.0, main=900.0, worker=1100.0, tree=3000.0)]),
    ]
    (r1, r2) = be.ratios(rows)
    assert (r1["process_speedup"], r1["loop_speedup"], r1["tree_rss_ratio"]) == (1.0, 1.0, 1.0)
    assert r2["process_speedup"] == pytest.approx(50 / 40)
    assert r2["loop_speedup"] == pytest.approx(2.0)
    assert r2["tree_rss_ratio"] == pytest.approx(3.0)
    lines = be.table(rows)
    assert lines[0].split()[:3] == ["batch", "wall", "s"]
    assert lines[1].split() == [
        "1",
        "50.0",
        "40.0",
        "10.0",
        "100",
        "100",
        "2.00",
        "2.50",
        "1000",
        "-",
        "0",
        "1000",
    ]
    assert lines[2].split() == [
        "2",
        "40.0",
        "20.0",
        "20.0",
        "100",
        "100",
        "2.50",
        "5.00",
        "900",
        "1100",
        "2",
        "3000",
    ]
    assert lines[3].startswith("against batch size 1")
    assert lines[-1].split() == ["2", "1.25", "2.00", "3.00"]


# ---------------------------------------------------------------------------------------------- profile
M = "thread (11): MainThread"
EP = "eval_policy (lerobot_eval.py:50)"
RO12 = f"{M};{EP};rollout (lerobot_eval.py:12)"
RAW = "\n".join(
    [
        f"{M};<module> (lerobot_eval.py:9);{EP};rollout (lerobot_eval.py:4) 7",
        f"{M};<module> (lerobot_eval.py:9);{EP};rollout (lerobot_eval.py:12);"
        "step (envs/kaleido_box_env.py:30) 20",
        f"{RO12};step (envs/kaleido_box_env.py:31);tick (controllers/whole_body_controller.py:7) 30",
        f"{RO12};step (envs/kaleido_box_env.py:33);_observation (envs/kaleido_box_env.py:60);"
        "render_head (envs/kaleido_box_env.py:70) 5",
        f"{RO12};Wrapper.step (gymnasium/core.py:342) 3",
        f"{M};{EP};rollout (lerobot_eval.py:14);"
        "ACTPolicy.select_action (lerobot/policies/act/modeling_act.py:111) 25",
        f"{M};{EP};rollout (lerobot_eval.py:13) 10",
        f"{M};{EP} 40",
        f"{M};<module> (lerobot_eval.py:1);_find_and_load (<frozen importlib._bootstrap>:1360) 50",
        "thread (11) 10",
        "thread (12): Thread-3;Thread.run (threading.py:1010);write_video (lerobot/utils/io_utils.py:66) 8",
        "thread (13): Thread-4;Thread.run (threading.py:1010);other (x.py:1) 4",
    ]
)


def _groups():
    R, E = "lerobot_eval.py", "kaleido_box_env.py"
    step = be.Group(
        "KaleidoBoxEnv.step",
        (be.Pattern("step", E),),
        [
            be.Group("controller tick", (be.Pattern("step", E, frozenset({31})),)),
            be.Group(
                "_observation",
                (be.Pattern("step", E, frozenset({33})),),
                [be.Group("head camera render", (be.Pattern("render_head", E),))],
            ),
        ],
    )
    rollout = be.Group(
        "rollout",
        (be.Pattern("rollout", R),),
        [
            be.Group(be.RESET, (be.Pattern("rollout", R, frozenset({1, 2, 3, 4, 5})),)),
            be.Group("env.step", (be.Pattern("rollout", R, frozenset({12})),), [step]),
            be.Group("policy select_action", (be.Pattern("rollout", R, frozenset({14})),)),
        ],
    )
    return be.Group("main thread", (), [be.Group("eval_policy", (be.Pattern("eval_policy", R),), [rollout])])


def test_parse_raw_reads_threads_frames_and_counts():
    samples = be.parse_raw(RAW)
    assert len(samples) == 12 and sum(s.count for s in samples) == 212
    s = samples[1]
    assert s.thread == "thread (11): MainThread" and s.count == 20
    assert s.frames[-1] == be.Frame("step", "envs/kaleido_box_env.py", 30)
    assert samples[9].frames == () and samples[9].thread == "thread (11)"
    assert samples[8].frames[-1] == be.Frame("_find_and_load", "<frozen importlib._bootstrap>", 1360)
    assert be.main_thread(samples) == "11"
    assert be.thread_id("thread (12): Thread-3") == "12"
    with pytest.raises(ValueError, match="no sample count"):
        be.parse_raw("thread (1): MainThread;f (a.py:1)")


def test_main_thread_without_a_name_is_the_busiest():
    samples = be.parse_raw("thread (5);f (a.py:1) 3\nthread (6);g (b.py:2) 9\n")
    assert be.main_thread(samples) == "6"


def test_pattern_matches_the_last_part_of_the_name_the_end_of_the_path_and_the_lines():
    p = be.Pattern("step", "kaleido_box_env.py", frozenset({30}))
    assert p.matches(be.Frame("KaleidoBoxEnv.step", "/work/x/envs/kaleido_box_env.py", 30))
    assert p.matches(be.Frame("step", "envs\\kaleido_box_env.py", 30))
    assert not p.matches(be.Frame("KaleidoBoxEnv.step", "envs/kaleido_box_env.py", 31))
    assert not p.matches(be.Frame("substep", "envs/kaleido_box_env.py", 30))
    assert not p.matches(be.Frame("step", "envs/other_env.py", 30))
    assert be.Pattern("step", "kaleido_box_env.py").matches(be.Frame("step", "kaleido_box_env.py", None))


def test_classify_takes_the_deepest_group_whose_frames_follow_in_order():
    g = _groups()
    f = be.parse_raw(RAW)
    rollout = ("main thread", "eval_policy", "rollout")
    assert be.classify(f[2].frames, g) == (*rollout, "env.step", "KaleidoBoxEnv.step", "controller tick")
    assert be.classify(f[3].frames, g)[-2:] == ("_observation", "head camera render")
    assert be.classify(f[4].frames, g)[-1] == "env.step"  # in the wrappers, not yet in the env's step
    assert be.classify(f[6].frames, g)[-1] == "rollout"  # a rollout line no group names
    assert be.classify(f[8].frames, g) == ("main thread",)
    # a child's frame must be deeper than its parent's: an env step above the rollout is not in it
    above = (
        be.Frame("eval_policy", "lerobot_eval.py", 50),
        be.Frame("step", "kaleido_box_env.py", 31),
        be.Frame("rollout", "lerobot_eval.py", 12),
    )
    assert be.classify(above, g) == (*rollout, "env.step")


def test_aggregate_and_inclusive_counts():
    main = [s for s in be.parse_raw(RAW) if be.thread_id(s.thread) == "11"]
    own = be.aggregate(main, _groups())
    step = ("main thread", "eval_policy", "rollout", "env.step")
    assert own[(*step, "KaleidoBoxEnv.step")] == 20
    assert own[(*step, "KaleidoBoxEnv.step", "controller tick")] == 30
    assert own[step] == 3
    incl = be.inclusive(own)
    assert incl[step] == 20 + 30 + 5 + 3
    assert incl[("main thread", "eval_policy", "rollout")] == 7 + 58 + 25 + 10
    assert incl[("main thread",)] == sum(s.count for s in main) == 200


def test_profile_shares_of_a_step_on_constructed_samples():
    sh = be.profile_shares(be.parse_raw(RAW), _groups(), steps=10, wall_s=2.0)
    assert sh["samples"] == 200 and sh["ms_per_sample"] == pytest.approx(10.0)
    per_step = 58 + 25 + 10  # the rollout without its reset (7)
    assert sh["step_ms"] == pytest.approx(per_step * 10.0 / 10)
    rows = {name: (depth, share, ms) for depth, name, share, ms in sh["rows"]}
    assert be.RESET not in rows
    assert rows["env.step"] == pytest.approx((0, 58 / per_step, 58.0))
    assert rows["controller tick"] == pytest.approx((2, 30 / per_step, 30.0))
    assert rows["head camera render"] == pytest.approx((3, 5 / per_step, 5.0))
    assert rows["the rest (action checks, info)"] == pytest.approx((2, 20 / per_step, 20.0))
    assert rows["gymnasium wrappers, vector env"] == pytest.approx((1, 3 / per_step, 3.0))
    assert rows["policy select_action"] == pytest.approx((0, 25 / per_step, 25.0))
    assert rows["rollout loop (the rest)"] == pytest.approx((0, 10 / per_step, 10.0))
    top = [share for depth, _, share, _ in sh["rows"] if depth == 0]
    assert sum(top) == pytest.approx(1.0)  # the top level covers the step
    assert sh["reset_s"] == pytest.approx(0.07)
    assert sh["outside_s"] == pytest.approx((200 - 100) * 0.01)
    assert sh["video_thread_s"] == pytest.approx(0.08)  # Thread-3 only
    lines = be.profile_report(sh, 10)
    assert lines[0].startswith("200 samples of the main thread (10.0 ms each); 10 env steps; a step: 93.0 ms")
    assert any(line.split()[-2:] == ["32.3", "30.00"] and "controller tick" in line for line in lines)
    with pytest.raises(ValueError, match="no samples of the main thread"):
        be.profile_shares([], _groups(), 10, 1.0)


def _fake_rollout(env, policy):
    obs = env.reset()
    n = 0
    while n < 3:
        obs = preprocess_observation(obs)  # noqa: F821
        action = policy.select_action(obs)
        obs = env.step(action)
        n += 1
    return obs


def test_source_lines_and_the_lines_outside_the_loop():
    import inspect

    lines, first = inspect.getsourcelines(_fake_rollout)
    at = {text.strip(): first + k for k, text in enumerate(lines)}
    assert be.source_lines(_fake_rollout, r"\benv\.step\(") == {at["obs = env.step(action)"]}
    assert be.source_lines(_fake_rollout, r"\.select_action\(", r"\bpreprocess_observation\(") == {
        at["action = policy.select_action(obs)"],
        at["obs = preprocess_observation(obs)  # noqa: F821"],
    }
    outside = be.outside_loop(_fake_rollout)
    assert at["obs = env.reset()"] in outside and at["return obs"] in outside
    assert at["while n < 3:"] not in outside and at["n += 1"] not in outside


def test_eval_groups_read_the_lines_of_the_env_step_and_the_vector_env():
    """The env's step and gymnasium's SyncVectorEnv.step as installed; LeRobot's rollout is a stand-in here
    (importing LeRobot takes seconds: the slow test below reads the real one)."""
    import linecache

    from lerobot_tact.envs.kaleido_box_env import KaleidoBoxEnv

    g = be.eval_groups(rollout=_fake_rollout)
    found = {}

    def collect(node):
        found[node.name] = node
        for c in node.children:
            collect(c)

    collect(g)
    path = pathlib.Path(sys.modules[KaleidoBoxEnv.__module__].__file__)
    for name, text in (
        ("controller tick", ".tick("),
        ("physics mj_step", "mj_step("),
        ("_observation", "_observation("),
    ):
        (p,) = found[name].patterns
        assert p.lines, name
        assert all(text in linecache.getline(str(path), n) for n in p.lines), name
    (auto,) = found[be.AUTORESET].patterns
    assert auto.lines and auto.file == "sync_vector_env.py"
    (pol,) = found["policy select_action"].patterns
    assert len(pol.lines) == 1


@pytest.mark.slow
@pytest.mark.timeout(600)
def test_tiny_run_end_to_end_with_the_profile(tmp_path, capsys):
    """One episode of 3 steps at batch size 1, and its profile: lerobot-eval twice (about a minute)."""
    out = tmp_path / "out.json"
    be.main(["--episodes=1", "--batch-sizes=1", "--max-steps=3", "--profile", f"--out={out}"])
    text = capsys.readouterr().out
    assert "against batch size 1" in text and "share of a step" in text
    import json

    payload = json.loads(out.read_text())
    (run,) = payload["runs"]["1"]
    assert run["lengths"] == [3] and run["ep_steps"] == run["env_steps"] == 3
    assert run["wall_s"] > run["loop_s"] > 0
    rows = {name: share for _, name, share, _ in payload["profile"]["rows"]}
    assert rows["env.step"] > 0 and rows["policy select_action"] > 0 and rows["controller tick"] > 0


@pytest.mark.slow
def test_eval_groups_find_every_statement_of_lerobots_rollout():
    """LeRobot's rollout as installed (importing it takes seconds): each group's statement is found."""
    import linecache

    from lerobot.scripts import lerobot_eval

    g = be.eval_groups()
    (rollout,) = g.children[0].children
    source = lerobot_eval.__file__
    for group, text in zip(
        rollout.children[1:],
        (
            "env.step(",
            ".select_action(",
            "preprocessor(",
            "postprocessor(",
            "env_p",
            "preprocess_obs",
            "render_",
        ),
        strict=True,
    ):
        (p,) = group.patterns
        assert p.lines and all(text in linecache.getline(source, n) for n in p.lines), group.name
