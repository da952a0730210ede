"""Plots of a study in the paper's Fig. sim-result style: success rate per policy and condition group.

Each bar is the success over every training seed's trials, with its Wilson 95 % interval as the error bar;
the black dots on it are the training seeds' own success rates (when there are several).
"""

from __future__ import annotations

import pathlib
from collections import defaultdict

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from lerobot_tact.study_stats import wilson  # noqa: E402

# Order of the x axis inside each condition group; "baseline" is the reference point of every group.
GROUPS: dict[str, tuple[str, tuple[tuple[str, str], ...]]] = {
    "A_baseline": ("(A) baseline", (("baseline", "baseline"),)),
    "C_data": (
        "(C) fraction of demonstrations",
        (
            ("baseline", "100 %"),
            ("data_80", "80 %"),
            ("data_60", "60 %"),
            ("data_40", "40 %"),
            ("data_20", "20 %"),
        ),
    ),
    "D_size": (
        "(D) box size",
        (
            ("size_+8", "+8 %"),
            ("size_+4", "+4 %"),
            ("baseline", "0 %"),
            ("size_-4", "-4 %"),
            ("size_-8", "-8 %"),
        ),
    ),
    "E_texture": (
        "(E) texture",
        (
            ("baseline", "sponge"),
            ("texture_checker_yellow", "yellow checker"),
            ("texture_checker_red", "red checker"),
        ),
    ),
    "F_admittance": ("(F) admittance", (("baseline", "on"), ("admittance_off", "off"))),
    "T1_lift": (
        "Table I: lift, box width",
        (
            ("lift_small", "small 0.44 m"),
            ("lift_medium", "medium 0.27 m"),
            ("lift_large", "large 0.21 m"),
            ("lift_unseen", "unseen 0.35 m"),
        ),
    ),
    "S5_bag_hug": ("Sec. V: soft bag hug", (("bag_baseline", "baseline"),)),
}


def success_table(records: list[dict]) -> dict[tuple[str, str], tuple[int, int]]:
    """(policy, condition) -> (successes, trials)."""
    acc: dict[tuple[str, str], list[int]] = defaultdict(lambda: [0, 0])
    for r in records:
        a = acc[(r["policy"], r["condition"])]
        a[0] += bool(r["success"])
        a[1] += 1
    return {k: (s, n) for k, (s, n) in acc.items()}


def seed_rates(records: list[dict]) -> dict[tuple[str, str], list[float]]:
    """(policy, condition) -> success rate of each training seed, in seed order (records without one: one)."""
    acc: dict[tuple[str, str, int], list[int]] = defaultdict(lambda: [0, 0])
    for r in records:
        a = acc[(r["policy"], r["condition"], int(r.get("train_seed", 0)))]
        a[0] += bool(r["success"])
        a[1] += 1
    out: dict[tuple[str, str], list[float]] = defaultdict(list)
    for (pol, cond, _), (s, n) in sorted(acc.items()):
        out[(pol, cond)].append(s / n)
    return dict(out)


def policy_order(records: list[dict], order: list[str] | None = None) -> list[str]:
    """The records' policies: those in ``order`` first, in its order, then the others as they first appear."""
    seen = dict.fromkeys(r["policy"] for r in records)
    order = [p for p in order or () if p in seen]
    return order + [p for p in seen if p not in order]


def plot_all(
    records: list[dict], out_dir: str | pathlib.Path, order: list[str] | None = None
) -> list[pathlib.Path]:
    """One bar plot per condition group with data, plus the baseline's per-position plot; returns the PNGs.

    A group counts as having data when it has a non-baseline condition (group A needs only the baseline).
    Policies appear as :func:`policy_order` puts them.
    """
    out_dir = pathlib.Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    table = success_table(records)
    seeds = seed_rates(records)
    policies = policy_order(records, order)
    conds = {c for _, c in table}
    paths = []
    for name, (title, xs) in GROUPS.items():
        present = [(c, label) for c, label in xs if c in conds]
        if not present or (name != "A_baseline" and all(c == "baseline" for c, _ in present)):
            continue
        paths.append(_bars(table, seeds, policies, present, title, out_dir / f"{name}.png"))
    if "baseline" in conds:
        paths.append(_per_position(records, policies, out_dir / "per_position.png"))
    return paths


def _bars(table, seeds, policies, xs, title, path) -> pathlib.Path:
    fig, ax = plt.subplots(figsize=(1.2 + 1.1 * len(xs) * max(1, len(policies)) / 3, 2.6), dpi=100)
    width = 0.8 / max(1, len(policies))
    several = any(len(v) > 1 for v in seeds.values())
    for i, pol in enumerate(policies):
        x = np.arange(len(xs)) + (i - (len(policies) - 1) / 2) * width
        rates, err = [], [[], []]
        for c, _ in xs:
            s, n = table.get((pol, c), (0, 0))
            lo, hi = wilson(s, n)
            rate = 100 * s / n if n else np.nan
            rates.append(rate)
            err[0].append(rate - 100 * lo if n else np.nan)
            err[1].append(100 * hi - rate if n else np.nan)
        ax.bar(x, rates, width, label=pol, yerr=err, error_kw={"elinewidth": 0.8, "capsize": 1.5})
        if several:
            for xi, (c, _) in zip(x, xs, strict=True):
                ys = [100 * r for r in seeds.get((pol, c), [])]
                ax.scatter([xi + width / 4] * len(ys), ys, s=4, c="k", zorder=3, linewidths=0)
    ax.set_xticks(np.arange(len(xs)), [label for _, label in xs])
    ax.set_ylim(0, 105)
    ax.set_ylabel("success [%]")
    note = "Wilson 95 %" + ("; dots: training seeds" if several else "")
    ax.set_title(f"{title}\n({note})", fontsize=7)
    ax.legend(fontsize=6, ncol=2, loc="upper center", bbox_to_anchor=(0.5, -0.15), frameon=False)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def _per_position(records, policies, path) -> pathlib.Path:
    fig, ax = plt.subplots(figsize=(6, 0.5 + 0.3 * len(policies)), dpi=100)
    for i, pol in enumerate(policies):
        by_p: dict[float, list[bool]] = defaultdict(list)
        for r in records:
            if r["policy"] == pol and r["condition"] == "baseline":
                by_p[round(float(r["p"]), 3)].append(bool(r["success"]))
        ps = sorted(by_p)
        rate = [np.mean(by_p[p]) for p in ps]
        ax.scatter(ps, [i] * len(ps), c=rate, cmap="RdYlGn", vmin=0, vmax=1, s=40, marker="s")
    ax.set_yticks(range(len(policies)), policies, fontsize=7)
    runs = len({(r.get("train_seed"), r["seed"]) for r in records if r["condition"] == "baseline"})
    share = f", the share of {runs} runs (training x evaluation seeds)" if runs > 1 else ""
    ax.set_xlabel(f"box position p [m] (green: success, red: failure{share})", fontsize=7)
    ax.set_title("baseline, per position", fontsize=9)
    for p in (-0.1, 0.0, 0.1):
        ax.axvline(p, color="0.8", lw=0.5, zorder=0)
    ax.set_ylim(-0.6, len(policies) - 0.4)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path
