"""``lerobot-tact reproduce``: the paper's simulation study, end to end and resumable."""

from __future__ import annotations

import argparse


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Add the ``reproduce`` subcommand."""
    from lerobot_tact.study import PRESETS, STAGES

    p = subparsers.add_parser(
        "reproduce",
        help=(
            "record, train every policy with lerobot-train (once per training seed), evaluate at the 21"
            " positions, write tables with confidence intervals and paired tests, and plots"
        ),
    )
    p.add_argument("--preset", default="quick", choices=sorted(PRESETS), help="study size (see README)")
    p.add_argument("--out", default=None, help="output folder (default: outputs/reproduce/<preset>)")
    p.add_argument("--jobs", type=int, default=1, help="parallel evaluation processes (--backend local)")
    p.add_argument(
        "--backend",
        default="local",
        choices=("local", "ray"),
        help="local: processes on the local host (default); ray: Ray tasks on a cluster (needs pip install"
        " 'lerobot_policy_tact[ray]' and an --out shared by every node; see docs/scaling.md)",
    )
    p.add_argument(
        "--address",
        default=None,
        help="--backend ray: the cluster to join, 'auto' (started with 'ray start' on this node) or HOST:PORT"
        " (default: Ray's choice, RAY_ADDRESS or a new Ray on the local host)",
    )
    p.add_argument("--stages", default=",".join(STAGES), help=f"comma-separated subset of {','.join(STAGES)}")
    p.add_argument(
        "--policies", default=None, help="comma-separated subset of the preset's policies (default: all)"
    )
    p.add_argument(
        "--conditions",
        default=None,
        help="comma-separated subset of the preset's conditions (default: all); a later run with more adds"
        " their trials",
    )
    p.add_argument(
        "--seeds",
        default=None,
        help="comma-separated lerobot-train seeds, e.g. 1000,1001,1002 (default: the preset's); every policy"
        " is trained once per seed and evaluated on the same trials",
    )
    p.add_argument(
        "--control-hz",
        type=int,
        default=None,
        help="whole-body controller rate [Hz] for recording and evaluation: 500 (default, the paper's), 250,"
        " 100 or 50; a run's output folder keeps one rate",
    )
    p.add_argument(
        "--report-only",
        action="store_true",
        help="only re-render results.md, summary.csv and the plots from the folder's trials.jsonl, with the"
        " preset of its preset.json (also a folder of an older run); writes nothing else",
    )
    return p


def _subset(arg: str, name: str, preset_name: str, allowed: tuple[str, ...]) -> tuple[str, ...]:
    from lerobot_tact.errors import TactError

    chosen = [x.strip() for x in arg.split(",") if x.strip()]
    bad = [x for x in chosen if x not in allowed]
    if bad or not chosen:
        raise TactError(f"--{name} {arg!r}: valid are the {preset_name!r} preset's {', '.join(allowed)}")
    return tuple(chosen)


def _seeds(arg: str) -> tuple[int, ...]:
    from lerobot_tact.errors import TactError

    try:
        return tuple(int(x) for x in arg.split(",") if x.strip())
    except ValueError:
        raise TactError(f"--seeds {arg!r}: give comma-separated integers, e.g. 1000,1001,1002") from None


def run(args) -> int:
    """Run the stages (or only the report); a rerun skips finished work."""
    import dataclasses
    import json
    import pathlib

    from lerobot_tact.errors import TactError
    from lerobot_tact.study import PRESETS, Preset, Study

    out = pathlib.Path(args.out or f"outputs/reproduce/{args.preset}")
    preset = PRESETS[args.preset]
    if args.report_only and (out / "preset.json").is_file():
        preset = Preset.from_dict(json.loads((out / "preset.json").read_text()))
    if args.policies is not None:
        preset = dataclasses.replace(
            preset, policies=_subset(args.policies, "policies", preset.name, preset.policies)
        )
    if args.conditions is not None:
        preset = dataclasses.replace(
            preset, conditions=_subset(args.conditions, "conditions", preset.name, preset.conditions)
        )
    if args.seeds is not None:
        preset = dataclasses.replace(preset, train_seeds=_seeds(args.seeds))
    if args.control_hz is not None:
        preset = dataclasses.replace(preset, control_hz=args.control_hz)
    study = Study(preset, out, jobs=args.jobs, log=lambda m: print(m, flush=True))
    if args.report_only:
        if not study.trials_path.is_file():
            raise TactError(f"--report-only: no trials at {study.trials_path}; run the eval stage first")
        print(f"results: {study.report()}")
        return 0
    runner = study
    backend = getattr(args, "backend", "local")
    address = getattr(args, "address", None)
    if backend == "ray":
        if args.jobs != 1:
            raise TactError(f"--jobs {args.jobs} applies to --backend local; Ray schedules by resources")
        from lerobot_tact.study_ray import RayStudy, import_ray

        import_ray()  # a missing extra: one clear line before anything runs
        runner = RayStudy(study, address=address)
    elif address is not None:
        raise TactError(f"--address {address!r} applies to --backend ray only")
    rc = run_study(runner, [s.strip() for s in args.stages.split(",") if s.strip()])
    if rc == 0 and (study.out / "results.md").is_file():
        print(f"results: {study.out / 'results.md'}")
    return rc


def run_study(study, stages: list[str]) -> int:
    """Run a study's stages; Ctrl-C, SIGTERM and SIGHUP end it cleanly with ``128 + signal``.

    ``study``: a :class:`~lerobot_tact.study.Study` or a :class:`~lerobot_tact.study_ray.RayStudy`.

    What is finished stays (every trial is in ``trials.jsonl`` once its line is written; the recording keeps
    every saved episode), a one-line message says how many trials are kept, and the same command resumes.
    """
    import signal
    import sys

    from lerobot_tact.crash_safe import Interrupted, StopSignals

    try:
        with StopSignals():
            study.run(stages)
    except KeyboardInterrupt as e:
        signum = e.signum if isinstance(e, Interrupted) else int(signal.SIGINT)
        n = len(study.done_trials())
        print(
            f"lerobot-tact reproduce: stopped by {signal.Signals(signum).name}: {n} trials kept in "
            f"{study.trials_path}; rerun the same command to resume",
            file=sys.stderr,
            flush=True,
        )
        return 128 + signum
    return 0
