"""Plot of the joint-position token's attention over time (paper Fig. E)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

GROUP_ORDER = ("latent", "state", "env_state", "tactile", "image")
"""Plotting order of the token groups returned by ``TACTPolicy.get_attention_weights``."""


def plot_attention(
    weights_over_time: Sequence[Mapping[str, float]],
    path: str | Path,
    *,
    dt: float = 0.1,
    title: str = "Attention of the joint-position token",
) -> Path:
    """Plot token-group attention weights against time and save the figure.

    Args:
        weights_over_time: one ``TACTPolicy.get_attention_weights()`` dict per step (values: floats or
            one-element tensors).
        path: output image file (its suffix picks the format, e.g. ``.png``, ``.pdf``).
        dt: time between consecutive entries [s] (one env step at 10 Hz by default).
        title: figure title.

    Returns:
        The path written.

    Raises:
        ValueError: if ``weights_over_time`` is empty.
    """
    if not weights_over_time:
        raise ValueError("weights_over_time is empty: nothing to plot")
    # A bare Figure renders with Agg and leaves pyplot's global backend and figure list alone.
    from matplotlib.figure import Figure

    present = {k for w in weights_over_time for k in w}
    groups = [g for g in GROUP_ORDER if g in present] + sorted(present - set(GROUP_ORDER))
    t = [i * dt for i in range(len(weights_over_time))]
    fig = Figure(figsize=(6.0, 3.0), layout="constrained")
    ax = fig.subplots()
    for g in groups:
        ax.plot(t, [float(w.get(g, float("nan"))) for w in weights_over_time], label=g)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("attention weight")
    ax.set_title(title)
    ax.set_ylim(bottom=0.0)
    ax.legend(loc="upper right", fontsize="small")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    return path
