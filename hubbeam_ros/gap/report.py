"""``--report DIR``: a Markdown report with PNG plots (matplotlib, Agg backend).

Plots, per bag: the recording against the nominal model's and the winning
model's re-anchored predictions (encoder, strain A, PSD), the residuals over
time in floor units with the regimes shaded, the windowed mode frequencies
(recording vs nominal vs winner free runs) over a spectrogram of the mean
strain; and the ranking of the candidates.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .metric import normalized_residuals
from .model import CHANNELS, nominal_spec
from .predict import predict

__all__ = ["write_report"]

_REGIME_COLOURS = {"hub slewing": "#f4cccc", "settling": "#fff2cc", "hub at rest": "#d9ead3"}


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _series(p, preds):
    """Stitch (G, S, N, 4) segment predictions into (G, n, 4) with NaN between."""
    G = preds.shape[0]
    out = np.full((G, p.rec.n, 4), np.nan)
    idx = p.seg.sample_index()
    for s in range(p.seg.S):
        out[:, idx[s]] = preds[:, s]
    return out


def write_report(diagnosis, out_dir: str | Path) -> Path:
    """Write ``report.md`` and its PNGs under ``out_dir``; return the Markdown path."""
    plt = _plt()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    doc = diagnosis.doc
    v = doc["verdict"]
    rig = diagnosis.rig
    nominal = nominal_spec(rig)
    winner = diagnosis.winner_spec
    specs = [nominal] + ([winner] if winner is not None else [])
    labels = ["nominal"] + ([v["effect"]] if winner is not None else [])
    md = [f"# hubbeam diagnose: {v['effect']}", ""]
    md += [
        f"**Verdict: `{v['effect']}`** — {v['reason']}.",
        "",
        f"Gap on the withheld data: **{v['gap_before']:.3f} → {v['gap_after']:.3f}** (floor {v['floor']:.3f}; "
        f"shrink {v['shrink']:.1%}" + (f", {v['share_closed']:.0%} of the above-floor gap closed" if v.get("share_closed") is not None else "") + ").",
        "",
    ]
    if v.get("params"):
        sig = v.get("param_sigma") or {}
        iv = v.get("param_interval_95") or {}
        md.append("Fitted parameters (1 sigma, " + v.get("sigma_from", "curvature only") + "; 95 % intervals with "
                  "Student's quantile for a spread over few bags): "
                  + ", ".join(f"`{k}` = {x:.5g}" + (f" ± {sig[k]:.2g}" if sig.get(k) else "")
                              + (f" [{iv[k][0]:.4g}, {iv[k][1]:.4g}]" if iv.get(k) else "") for k, x in v["params"].items()))
        md.append("")
    if v.get("best_two"):
        b = v["best_two"]
        md.append(f"Best pair, refitted jointly ({' + '.join(b['effects'])}): gap {b['gap_after']:.3f}"
                  + (" — earns its second effect." if b["beats_best"] else
                     f" — does not earn its second effect (it needed <= {b.get('needed', float('nan')):.3f})."))
        md.append("")
    tilt = (doc.get("identifiability") or {}).get("psd_tilt")
    if tilt:
        md += [f"PSD tilt from the hub's rests in encoder count cells ({tilt['n_points']} rests on {tilt['n_cells']} "
               f"counts): {tilt['reason']}.", ""]
    cons = doc.get("consistency") or {}
    if cons:
        md += ["## Is the explanation a constant of the rig?", "",
               "Each explanation refitted on each validation bag alone: an effect of the rig gives one value whatever "
               "the excitation; one stretched over a wrong structure gives what each bag needs.", "",
               "| explanation | bag | values (± 1 sigma) | sigmas from the fit bag's |", "| --- | --- | --- | --- |"]
        for name, c in cons.items():
            md.append(f"| {name} | fit bag | " + ", ".join(f"{k} = {x:.5g}" for k, x in c["fit_bag"].items()) + " | |")
            for r in c["by_bag"]:
                md.append(f"| | {r['bag']} | " + ", ".join(
                    f"{k} = {x:.5g}" + (f" ± {r['sigma'][k]:.2g}" if r['sigma'].get(k) else "") for k, x in r["values"].items())
                    + " | " + ", ".join(f"{z:.1f}" if z is not None else "-" for z in r["z"].values()) + " |")
        md.append("")
    md += [
        "## The metric",
        "",
        "Every 2 s the model is re-anchored to a Kalman estimate of the state and predicts the next 2 s open loop on the "
        "recorded command. The gap is the RMS of (reading − prediction) / floor, pooled over all valid (channel, sample) "
        "pairs (encoder, strain A, strain B, PSD while in range), where a channel's floor is the RMS error that a perfect "
        "datasheet rig (a many-mode twin through the sensor chain, scored the same way) leaves under the same command. "
        "A model as good as the datasheet allows scores about 1. Shrink = 1 − after/before.",
        "",
        "## Ranking (gap on withheld data)",
        "",
        "| effect | gap after | share of above-floor gap closed | parameters |",
        "| --- | ---: | ---: | --- |",
    ]
    for r in doc["ranking"]:
        sh = "" if r["share_closed"] is None else f"{r['share_closed']:.0%}"
        md.append(f"| {r['effect']} | {r['gap_after']:.3f} | {sh} | " + ", ".join(f"{k}={x:.4g}" for k, x in r["params"].items()) + " |")
    md.append("")
    # ranking plot
    fig, ax = plt.subplots(figsize=(7, 3.6))
    names = [r["effect"] for r in doc["ranking"]][::-1]
    vals = [r["gap_after"] for r in doc["ranking"]][::-1]
    ax.barh(names, vals, color=["#cc4125" if n == v["effect"] else "#6d9eeb" for n in names])
    ax.axvline(v["gap_before"], color="k", ls="--", lw=1, label=f"nominal {v['gap_before']:.2f}")
    ax.axvline(v["floor"], color="g", ls=":", lw=1, label=f"floor {v['floor']:.2f}")
    ax.set_xscale("log")
    ax.set_xlabel("gap on withheld data (floor units)")
    ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "ranking.png", dpi=110)
    plt.close(fig)
    md += ["![ranking](ranking.png)", ""]
    # localisation
    loc = doc["localization"]
    md += ["## Where the gap lies", "", "By regime (nominal model, all bags): " + ", ".join(
        f"{k}: median {x['median_gap']:.2f} over {x['windows']} windows" for k, x in loc["by_regime"].items()), ""]
    md += ["| bag | " + " | ".join(CHANNELS) + " | free-run encoder |", "| --- |" + " ---: |" * (len(CHANNELS) + 1)]
    for b in loc["by_channel"]:
        md.append(f"| {Path(b['bag']).name} | " + " | ".join(
            "—" if b["channels"][c]["gap"] is None else f"{b['channels'][c]['gap']:.2f}" for c in CHANNELS) + f" | {b['free_run_encoder_gap']:.1f} |")
    md += ["", "Mode frequencies per prediction window, median over the windows of each regime "
           "(the recording vs the models' re-anchored predictions of the same window). The nominal model's hub is "
           f"free ({loc['nominal_modes_hz']['hub_free'][0]:.2f} Hz with the beams' first mode; about 1.37 Hz and "
           f"heavily damped with the sliding law's low-speed slope); a stuck hub leaves the cantilever's "
           f"{loc['nominal_modes_hz']['hub_stuck'][0]:.2f} Hz.", ""]
    for bm in loc["by_mode_frequency"]:
        names = bm["models"]
        md += [f"**{Path(bm['bag']).name}**", "", "| signal | regime | mode | windows | real Hz | " + " | ".join(f"{n} Hz" for n in names)
               + " | real ζ | " + " | ".join(f"{n} ζ" for n in names) + " |", "| --- | --- | --- | ---: | ---: |" + " ---: |" * (2 * len(names) + 1)]
        fmt = lambda x, f: "—" if x is None else format(x, f)
        for m in bm["summary"]:
            md.append(f"| {m['signal']} | {m['regime']} | {m['mode']} | {m['windows']} | {m['real_hz']:.3f} | "
                      + " | ".join(fmt(m[f'{n}_hz'], '.3f') for n in names) + f" | {m['real_damping']:.3f} | "
                      + " | ".join(fmt(m[f'{n}_damping'], '.3f') for n in names) + " |")
        md.append("")
    md.append("")
    for bi, p in enumerate(diagnosis.preps):
        name = Path(p.rec.source).name or f"bag{bi}"
        tag = f"bag{bi}"
        preds = predict(specs, p.rec, p.est, p.seg)
        res = normalized_residuals(p.rec, preds, p.seg, rig, p.scale)
        ser = _series(p, preds)
        rser = _series(p, res)
        t = p.rec.t
        # overlays
        fig, axs = plt.subplots(3, 1, figsize=(10, 7.5), sharex=True)
        Y = np.column_stack([p.rec.encoder, p.rec.strain_a, p.rec.strain_b, np.where(p.rec.psd_valid, p.rec.psd_x, np.nan)])
        for ax, c, lab, sc in zip(axs, (0, 1, 3), ("encoder (mrad)", "strain A (microstrain)", "PSD x (mm)"), (1e3, 1e6, 1e3)):
            ax.plot(t, Y[:, c] * sc, "k", lw=0.8, label="recording")
            for g, l in enumerate(labels):
                yp = ser[g, :, c] if c != 3 else np.where(p.rec.psd_valid, ser[g, :, c], np.nan)
                ax.plot(t, yp * sc, lw=0.8, label=f"{l} (re-anchored every {p.seg.N * p.rec.dt:.0f} s)")
            if c == 0:
                ax.plot(t, p.free_nominal[:, 0] * sc, ":", lw=0.8, color="gray", label="nominal free run")
            ax.set_ylabel(lab)
        if p.rec.psd_valid.any():
            axs[2].set_ylim(-11, 11)
            axs[2].set_ylabel("PSD x (mm), in range only")
        axs[0].legend(fontsize=7, loc="upper right")
        axs[-1].set_xlabel("t (s)")
        fig.suptitle(f"{name} ({p.role}): recording vs models")
        fig.tight_layout()
        fig.savefig(out / f"{tag}_overlay.png", dpi=100)
        plt.close(fig)
        # residuals
        fig, axs = plt.subplots(len(CHANNELS), 1, figsize=(10, 7.5), sharex=True)
        for c, ax in enumerate(axs):
            for s, a in enumerate(p.seg.starts):
                ax.axvspan(t[a], t[min(a + p.seg.N, p.rec.n - 1)], color=_REGIME_COLOURS[p.regimes[s]], lw=0)
            for g, l in enumerate(labels):
                ax.plot(t, rser[g, :, c], lw=0.7, label=l)
            ax.set_ylabel(f"{CHANNELS[c]}\n(floor units)")
        axs[0].legend(fontsize=7, loc="upper right", title="red: slewing, yellow: settling, green: hub at rest", title_fontsize=7)
        axs[-1].set_xlabel("t (s)")
        fig.suptitle(f"{name}: residuals over time")
        fig.tight_layout()
        fig.savefig(out / f"{tag}_residuals.png", dpi=100)
        plt.close(fig)
        # windowed frequencies over a spectrogram
        fig, ax = plt.subplots(figsize=(10, 4))
        y = 0.5 * (p.rec.strain_a + p.rec.strain_b)
        ax.specgram(y - y.mean(), NFFT=4096, Fs=1.0 / p.rec.dt, noverlap=3584, cmap="Greys")
        bm = loc["by_mode_frequency"][bi]
        marks = {"real": ("o", "k", "recording")}
        for n, (mk, col) in zip(bm["models"], (("x", "tab:blue"), ("+", "tab:red"))):
            marks[n] = (mk, col, f"{n} (re-anchored)")
        for key, (mk, col, lab) in marks.items():
            for sigk, ms in (("strain", 5), ("psd", 4)):
                xs = [(w["t0"] + w["t1"]) / 2 for w in bm["windows"] if sigk in w for m in w[sigk][key]]
                ys = [m["hz"] for w in bm["windows"] if sigk in w for m in w[sigk][key]]
                ax.plot(xs, ys, mk, color=col, ms=ms + (2 if mk == "+" else 0), alpha=1.0 if sigk == "strain" else 0.5,
                        label=f"{lab}, {sigk}" if xs else None)
        for hz, ls in ((loc["nominal_modes_hz"]["hub_free"][0], "--"), (loc["nominal_modes_hz"]["hub_stuck"][0], ":")):
            ax.axhline(hz, color="tab:green", ls=ls, lw=1)
        ax.set_ylim(0, 10)
        ax.set_xlabel("t (s)")
        ax.set_ylabel("Hz")
        ax.set_title(f"{name}: mean-strain spectrogram, modes per window (green: hub free {loc['nominal_modes_hz']['hub_free'][0]:.2f} Hz --, stuck {loc['nominal_modes_hz']['hub_stuck'][0]:.2f} Hz :)", fontsize=9)
        ax.legend(fontsize=7, loc="upper right")
        fig.tight_layout()
        fig.savefig(out / f"{tag}_modes.png", dpi=100)
        plt.close(fig)
        md += [f"## {name} ({p.role})", "", f"![overlay]({tag}_overlay.png)", "", f"![residuals]({tag}_residuals.png)", "", f"![modes]({tag}_modes.png)", ""]
    path = out / "report.md"
    path.write_text("\n".join(md))
    return path
