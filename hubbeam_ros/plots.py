"""Plots a person would rather look at than read (matplotlib, Agg backend, PNG)."""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np

__all__ = ["plot_spot"]

_PHASE_COLOURS = {"idle": "#dddddd", "coarse": "#fde0c5", "fine": "#d4e6f7", "hold": "#d5f0d5", "fault": "#f7c5c5"}


def plot_spot(t: np.ndarray, spot: np.ndarray, timeline: Sequence[tuple[float, str, str]], path: str | Path,
              *, capture_radius: float, fine_bound: float, title: str = "") -> Path:
    """|true spot| on a log scale over time, with the PSD range and the fine bound, phases shaded."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(9, 4.5), dpi=110)
    a = np.abs(np.asarray(spot, dtype=float))
    ax.semilogy(t, np.maximum(a, 1e-7), lw=0.8, color="k", label="|true spot|")
    ax.axhline(capture_radius, color="tab:orange", ls="--", lw=1, label=f"PSD range {capture_radius * 1e3:.0f} mm")
    ax.axhline(fine_bound, color="tab:green", ls="--", lw=1, label=f"fine bound {fine_bound * 1e6:.0f} um")
    edges = list(timeline) + [(float(t[-1]) if len(t) else 0.0, "", "")]
    for (t0, ph, _), (t1, _, _) in zip(edges[:-1], edges[1:]):
        ax.axvspan(t0, t1, color=_PHASE_COLOURS.get(ph, "#eeeeee"), alpha=0.6, lw=0)
        ax.text(t0, 0.98, " " + ph, transform=ax.get_xaxis_transform(), fontsize=7, va="top", rotation=90)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("spot position (m)")
    ax.set_ylim(1e-7, max(1.0, float(np.nanmax(a)) * 2 if len(a) else 1.0))
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(loc="upper right", fontsize=8)
    if title:
        ax.set_title(title, fontsize=10)
    fig.tight_layout()
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    plt.close(fig)
    return out
