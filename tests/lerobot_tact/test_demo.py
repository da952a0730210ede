"""``lerobot-tact demo``'s console progress: filters fed real tqdm and LeRobot output; the log follower."""

import io
import os
import signal
import subprocess
import sys
import threading
import time

import pytest
from lerobot.utils.logging_utils import AverageMeter, MetricsTracker
from tqdm import tqdm

from lerobot_tact.commands import demo
from lerobot_tact.errors import TactError


def feed_in_chunks(filt, text, size=37):
    lines = []
    for i in range(0, len(text), size):
        lines += filt.feed(text[i : i + size])
    return lines + filt.finish()


def lerobot_train_output(steps, log_freq, start=0):
    """What lerobot-train writes to its log: the Training bar and LeRobot's metric line every log_freq."""
    buf = io.StringIO()
    tracker = MetricsTracker(8, 400, 4, {"loss": AverageMeter("loss", ":.3f")}, initial_step=start)
    bar = tqdm(total=steps - start, desc="Training", unit="step", file=buf, mininterval=0, leave=True)
    buf.write("INFO 2026-12-17 10:00:00 ot_train.py:598 Start offline training on a fixed dataset\n")
    for step in range(start + 1, steps + 1):
        bar.update(1)
        tracker.step()
        tracker.loss = 1.0 / (1 + (step - 1) // log_freq)  # window k (from 0) averages 1 / (k + 1)
        if step % log_freq == 0:
            buf.write(f"INFO 2026-12-17 10:00:01 ot_train.py:641 {tracker}\n")
            tracker.reset_averages()
    bar.close()
    return buf.getvalue()


def test_train_filter_reports_every_logged_step_exactly_with_its_loss():
    text = lerobot_train_output(steps=2300, log_freq=250)
    assert "step:2K" in text  # LeRobot rounds the step from 1000 on
    lines = feed_in_chunks(demo.TrainFilter(2300, 250), text)
    assert [line.split(" loss ")[0] for line in lines] == [
        f"demo: [train] step {s}/2300" for s in range(250, 2301, 250)
    ]
    assert [line.split(" loss ")[1].split(" (")[0] for line in lines] == [
        f"{1 / k:.3f}" for k in range(1, 10)
    ]
    assert "elapsed" in lines[-1]


def test_train_filter_counts_a_resumed_run_from_its_start():
    lines = feed_in_chunks(demo.TrainFilter(3000, 500), lerobot_train_output(3000, 500, start=2000))
    assert [line.split(" loss ")[0] for line in lines] == [
        "demo: [train] step 2500/3000",
        "demo: [train] step 3000/3000",
    ]


def test_bar_filter_reports_each_quarter_of_a_rollout_once():
    buf = io.StringIO()
    bar = tqdm(total=120, desc="Running rollout with at most 120 steps", file=buf, mininterval=0, leave=False)
    for _ in range(120):
        bar.update(1)
    bar.close()
    text = "Svt[info]: SVT [version]: SVT-AV1 Encoder Lib\n" + buf.getvalue()
    lines = feed_in_chunks(demo.BarFilter("eval", "Running rollout", "step", prefix="p = +0.10 m: "), text)
    assert [line.split(" (")[0] for line in lines] == [
        f"demo: [eval] p = +0.10 m: step {n}/120" for n in (30, 60, 90, 120)
    ]
    assert not any("Svt" in line for line in lines)


def test_record_filter_reports_each_demonstration_and_the_summary():
    buf = io.StringIO()
    bar = tqdm(total=3, desc="record", file=buf, mininterval=0)
    for _ in range(3):
        buf.write("Svt[info]: -------------------------------------------\n")
        bar.update(1)
    bar.close()
    buf.write("kept 3, rejected 1, operator success 75% of 4 attempts, 12 s; per position: {}\n")
    filt = demo.RecordFilter()
    lines = feed_in_chunks(filt, buf.getvalue())
    assert [line.split(" (")[0] for line in lines[:3]] == [
        f"demo: [record] demonstrations {n}/3" for n in (1, 2, 3)
    ]
    assert lines[3].startswith("demo: [record] kept 3, rejected 1")
    assert len(lines) == 4
    assert filt.summary == {"kept": 3, "rejected": 1, "attempts": 4}


def test_bar_filter_rejects_a_fraction_outside_0_1():
    with pytest.raises(ValueError, match="fraction"):
        demo.BarFilter("eval", "x", "step", fraction=0.0)


def test_log_follower_prints_the_new_progress_and_the_tail_of_a_failed_stage(tmp_path):
    log = tmp_path / "stage.log"
    log.write_text("kept 9, rejected 0, operator success 100% of 9 attempts, 1 s; an earlier run\n")
    out = io.StringIO()
    script = (
        "import sys, time\n"
        "print('Svt[info]: banner', flush=True)\n"
        "time.sleep(0.3)\n"
        "print('kept 2, rejected 0, operator success 100% of 2 attempts, 1 s; per position: {}')\n"
        "print('Traceback: something broke', flush=True)\n"
        "sys.exit(3)\n"
    )
    follower = demo.LogFollower(log, demo.RecordFilter(), 0.05, out)
    with pytest.raises(subprocess.CalledProcessError), follower, log.open("a") as f:
        subprocess.run([sys.executable, "-c", script], stdout=f, stderr=subprocess.STDOUT, check=True)
    lines = out.getvalue().splitlines()
    assert lines[0].startswith("demo: [record] kept 2, rejected 0")  # not the earlier run's line
    assert lines[1] == f"demo: [record] last lines of {log}:"
    assert lines[-2:] == ["kept 2, rejected 0, operator success 100% of 2 attempts, 1 s; per position: {}",
                          "Traceback: something broke"]  # fmt: skip
    assert "Svt[info]: banner" in lines  # shown only as part of the failed stage's tail


def test_stderr_to_sends_what_c_libraries_write_to_the_log_and_restores_fd_2(tmp_path):
    log = tmp_path / "report.log"
    before = os.fstat(2)
    with demo.stderr_to(log):
        os.write(2, b"Svt[info]: from C\n")
    after = os.fstat(2)
    assert log.read_text() == "Svt[info]: from C\n"
    assert (after.st_dev, after.st_ino) == (before.st_dev, before.st_ino)


def test_run_logged_patiently_raises_on_failure_naming_the_log(tmp_path):
    from lerobot_tact.errors import TactError

    log = tmp_path / "record.log"
    with pytest.raises(TactError, match="exit status 4"):
        demo.run_logged_patiently([sys.executable, "-c", "import sys; sys.exit(4)"], log)
    assert log.read_text().startswith(sys.executable)


@pytest.mark.parametrize("status, error", [(130, KeyboardInterrupt), (1, TactError)])
def test_a_child_interrupted_by_ctrl_c_is_an_interrupt_not_a_failure(tmp_path, status, error):
    """A child that exits from its SIGINT (130) before this process sees the Ctrl-C is an interrupt."""
    with pytest.raises(error):
        demo.run_logged_patiently([sys.executable, "-c", f"raise SystemExit({status})"], tmp_path / "l.log")


def test_ctrl_c_lets_the_recording_finish_its_save(tmp_path):
    """Ctrl-C reaches the demo and its child; the child's save (0.5 s) completes before the demo stops."""
    log, ready = tmp_path / "record.log", tmp_path / "ready"
    child = (
        "import os, pathlib, signal, sys, time\n"
        "def stop(*_):\n"
        "    time.sleep(0.5); print('saved', flush=True); sys.exit(130)\n"
        "signal.signal(signal.SIGINT, stop)\n"
        f"pathlib.Path({str(ready)!r}).write_text(str(os.getpid()))\n"
        "time.sleep(60)\n"
    )

    def ctrl_c():  # what Ctrl-C in a terminal does: SIGINT to the child and to this process
        deadline = time.monotonic() + 60
        while not (ready.exists() and ready.read_text()) and time.monotonic() < deadline:
            time.sleep(0.02)
        os.kill(int(ready.read_text()), signal.SIGINT)
        os.kill(os.getpid(), signal.SIGINT)

    threading.Thread(target=ctrl_c, daemon=True).start()
    t0 = time.monotonic()
    with pytest.raises(KeyboardInterrupt):
        demo.run_logged_patiently([sys.executable, "-c", child], log, grace=30)
    assert log.read_text().splitlines()[-1] == "saved"
    assert time.monotonic() - t0 < 30  # it waited for the child's exit, not for the grace period
