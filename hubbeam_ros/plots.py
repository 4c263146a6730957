"""Plots a person would rather look at than read (matplotlib, Agg backend, PNG)."""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np

__all__ = ["plot_spot", "plot_identification"]

_PHASE_COLOURS = {"idle": "#dddddd", "coarse": "#fde0c5", "fine": "#d4e6f7", "hold": "#d5f0d5", "fault": "#f7c5c5"}


def _save(fig, path: str | Path) -> Path:
    """Lay out, write the PNG (its directory made), close."""
    import matplotlib.pyplot as plt

    fig.tight_layout()
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    plt.close(fig)
    return out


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
    return _save(fig, path)


def plot_identification(doc: dict, path: str | Path, *, psd_distance: float, encoder_resolution: float) -> Path:
    """``hubbeam identify``'s figure: each rest point's place in its encoder count's cell at the found PSD
    scale and at the nominal one (inside the band [-1/2, 1/2] when the scale is right), and the scale's
    posterior with its 95 % interval."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    e = doc["psd_scale"]
    pts = doc.get("rest_points", [])
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4.2), dpi=110)
    Dq = psd_distance * encoder_resolution
    if pts and e["scale"] is not None:
        x = np.array([p["x"] for p in pts])
        c = np.array([p["count"] for p in pts], dtype=float)
        for scale, colour, label in ((1.0, "tab:red", "nominal scale 1"),
                                     (e["scale"], "tab:blue", f"found scale {e['scale']:.4f}")):
            lo = np.max(x - scale * Dq * (c + 0.5))
            hi = np.min(x - scale * Dq * (c - 0.5))
            off = 0.5 * (lo + hi)  # the offset that centres the points in their cells
            a1.plot(x * 1e3, (x - off) / (scale * Dq) - c, "o", ms=4, color=colour, alpha=0.7, label=label)
        a1.axhspan(-0.5, 0.5, color="#d5f0d5", alpha=0.5, lw=0)
        a1.set_xlabel("PSD reading at rest (mm)")
        a1.set_ylabel("place in the encoder count's cell")
        a1.legend(fontsize=8)
    a1.set_title(f"{e['n_points']} rest points on {e['n_cells']} counts", fontsize=10)
    a1.grid(True, alpha=0.3)
    if e.get("posterior"):
        g = np.array(e["posterior"])
        a2.plot(g[:, 0], g[:, 1], color="k", lw=1)
        lo, hi = e["scale_95"]
        a2.axvspan(lo, hi, color="tab:blue", alpha=0.2, lw=0, label=f"95 % [{lo:.4f}, {hi:.4f}]")
        a2.axvline(1.0, color="tab:red", ls="--", lw=1, label="no tilt")
        win = g[g[:, 1] > 1e-3 * g[:, 1].max(), 0]
        a2.set_xlim(min(win.min(), 0.995), max(win.max(), 1.005))
        a2.legend(fontsize=8)
    a2.set_xlabel("PSD scale 1/cos(tilt)")
    a2.set_ylabel("posterior density")
    a2.set_title(e["reason"][:90], fontsize=8)
    a2.grid(True, alpha=0.3)
    return _save(fig, path)
