"""The frontier grid's tables and figures: the acceptance table (each cell's trained operator
against PD, and a deep operator against the cell's CMA-ES operator), the frontier table, the
effort-accuracy frontier and the learning curves (:mod:`baselines.training.frontier` writes
them)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from consensus_env.files import agg_figure, atomic_write_bytes, png_bytes

__all__ = ["acceptance_table", "frontier_table", "plot_frontier", "plot_curves"]


def _ci(v, fmt=".3f") -> str:
    return "n/a" if v is None else f"[{format(v[0], fmt)}, {format(v[1], fmt)}]"


def acceptance_table(rows) -> str:
    """Markdown: per cell and plant, trained and PD (return, effort, final distance, failures) and
    the paired difference of the returns with its 95 % t interval."""
    head = (
        "| cell | plant | episodes | trained return | PD return | trained - PD (95 % CI) | better | "
        "trained effort (N² s) | PD effort | trained final dist. (m) | PD final dist. | failures (trained/PD) | accepted |\n"
        "|---|---|---:|---:|---:|---|---:|---:|---:|---:|---:|---:|---|"
    )
    linear = any(r.get("against_cmaes") for r in rows)
    if linear:  # a deep grid: the shipped CMA-ES operator on the same episodes
        head = head.replace(" accepted |\n", " accepted | CMA-ES return | trained - CMA-ES (95 % CI) | better |\n")
        head += "---:|---|---:|"
    lines = [head]
    for r in rows:
        d = r["difference"]
        line = (
            f"| {r['cell']} | {r['plant']} | {r['episodes']} | {r['trained_mean_return']:.3f} "
            f"{_ci(r['trained_ci95_return'])} | {r['pd_mean_return']:.3f} {_ci(r['pd_ci95_return'])} | "
            f"{d['mean']:+.3f} {_ci(d['ci95'])} | {d['better']}/{d['n']} | {r['trained_mean_effort_l2']:.0f} | "
            f"{r['pd_mean_effort_l2']:.0f} | {r['trained_mean_final_distance']:.3f} | {r['pd_mean_final_distance']:.3f} | "
            f"{r['trained_failures']}/{r['pd_failures']} | {'yes' if r['accepted'] else 'no'} |"
        )
        if linear:
            c = r.get("against_cmaes")
            line += (
                " n/a | n/a | n/a |"
                if c is None
                else f" {c['mean_return']:.3f} | {c['mean']:+.3f} {_ci(c['ci95'])} | {c['better']}/{c['n']} |"
            )
        lines.append(line)
    return "\n".join(lines)


def frontier_table(points) -> str:
    lines = [
        "| cell | operator | effort int F² dt (N² s) | tracking int (c - x_h)² dt (m² s) | final distance (m) | failures |",
        "|---:|---|---:|---:|---:|---:|",
    ]
    for p in points:
        op = f"trained, w_effort {p['w_effort']:g}" if p["w_effort"] is not None else p["operator"]
        track = "n/a" if p["mean_tracking"] is None else f"{p['mean_tracking']:.3f} {_ci(p['ci95_tracking'])}"
        lines.append(
            f"| {_label(p)} | {op} | {p['mean_effort_l2']:.0f} {_ci(p['ci95_effort_l2'], '.0f')} | {track} | "
            f"{p['mean_final_distance']:.3f} {_ci(p['ci95_final_distance'])} | {p['failures']}/{p['episodes']} |"
        )
    return "\n".join(lines)


def _label(p) -> str:
    return f"alpha = {p['alpha']:g}" if p["controller"] == "dynamic" else f"kinematic KI = {p['KI']:g}"


def plot_frontier(path: Path, points) -> None:
    fig = agg_figure(figsize=(12, 4.6), layout="constrained")
    axes = fig.subplots(1, 2)
    names = list(dict.fromkeys(p["cell"] for p in points))
    colours = {c: f"C{i}" for i, c in enumerate(names)}
    for c in names:
        trained = sorted(
            (p for p in points if p["cell"] == c and p["w_effort"] is not None), key=lambda p: p["w_effort"]
        )
        style = "-o" if trained[0]["controller"] == "dynamic" else "--^"
        for ax, key in zip(axes, ("mean_tracking", "mean_final_distance")):
            xs = [p["mean_effort_l2"] for p in trained if p[key] is not None]
            ys = [p[key] for p in trained if p[key] is not None]
            ax.plot(xs, ys, style, color=colours[c], ms=4, label=_label(trained[0]))
            for op, marker in (("pd", "s"), ("zero", "x")):
                q = next(p for p in points if p["cell"] == c and p["operator"] == op)
                if q[key] is not None:
                    ax.plot([max(q["mean_effort_l2"], 1e-1)], [q[key]], marker, color=colours[c], ms=7, mfc="none")
    for ax, label in zip(axes, ("tracking cost  int |c - x_h|² dt (m² s)", "final distance |c - x_h| (m)")):
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("effort  int |F|² dt (N² s)")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3, which="both")
    axes[0].plot([], [], "s", color="k", mfc="none", label="PD (paper's human)")
    axes[0].plot([], [], "x", color="k", label="zero operator (at 0.1)")
    axes[0].legend(fontsize=7, ncol=2)
    fig.suptitle(
        "Effort-accuracy frontier: trained operators at w_effort in {1e-4 .. 1e-1}, one curve per cell "
        "(dynamic alpha: solid; kinematic KI: dashed)"
    )
    atomic_write_bytes(path, png_bytes(fig))


def plot_curves(path: Path, curves: dict, seeds) -> None:
    n = len(curves)
    cols = min(3, n)
    rows = math.ceil(n / cols)
    fig = agg_figure(figsize=(4 * cols, 2.8 * rows), layout="constrained")
    axes = np.atleast_1d(fig.subplots(rows, cols, squeeze=False)).reshape(-1)
    for ax, (name, runs) in zip(axes, curves.items()):
        t = np.array(runs[0]["timesteps"]) / 1e6
        R = np.array([r["mean_return"] for r in runs if len(r["mean_return"]) == len(t)])
        ax.fill_between(t, R.min(axis=0), R.max(axis=0), alpha=0.25, label=f"min-max over {len(R)} seeds")
        ax.plot(t, R.mean(axis=0), lw=1.5, label="mean")
        ax.axhline(runs[0]["pd_return"], color="k", ls="--", lw=1, label="PD")
        ax.set_title(name, fontsize=9)
        ax.set_xlabel("agent steps (millions)")
        ax.set_ylabel("held-out return")
        ax.grid(alpha=0.3)
    for ax in axes[n:]:
        ax.set_visible(False)
    axes[0].legend(fontsize=7)
    atomic_write_bytes(path, png_bytes(fig))
