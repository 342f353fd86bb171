"""The benchmark's figures: effort, equilibrium shift and gain against alpha (log axis, alpha = 0
drawn at a marked position left of the axis break), the kinematic KI sweep (error bars: the 95 %
confidence intervals) and the PD operator's consensus against time.  :func:`write_figures`
writes them all; :mod:`baselines.experiments.benchmark` calls it.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from consensus_env.cell import DYNAMIC, KINEMATIC
from consensus_env.files import agg_figure, atomic_write

from .tables import ci_key

__all__ = ["write_figures"]

_COLOURS = {
    "zero": "0.45",
    "pd": "tab:blue",
    "proportional": "tab:orange",
    "trained": "tab:green",
    "cmaes": "tab:olive",
    "ppo": "tab:purple",
    "sac": "tab:brown",
}
_LABELS = {
    "zero": "zero",
    "pd": "PD (paper's human)",
    "proportional": "proportional (consensus)",
    "trained": "trained (shipped model)",
    "cmaes": "CMA-ES (shipped linear operator)",
    "ppo": "PPO (shipped model)",
    "sac": "SAC (shipped model)",
}


def _figure(size=(6.4, 4.2)):
    fig = agg_figure(figsize=size)
    fig.set_layout_engine("constrained", rect=(0.0, 0.03, 1.0, 0.97))  # room for the footnote
    return fig


def _save(fig, path: Path) -> None:
    fig.text(
        0.995,
        0.003,
        "error bars: 95% t confidence interval of the mean over the seeds (none with one episode); "
        "graph (Fig. 1) and q0: a reconstruction, not in the paper's text",
        ha="right",
        va="bottom",
        fontsize=6,
        color="0.4",
    )
    atomic_write(path, lambda f: fig.savefig(f, format="png", dpi=110))


def _alpha_axis(alphas: list[float]):
    """Log-axis positions of the alphas: alpha = 0 sits one and a half decades left of the
    smallest positive alpha (or at 1 if there is none).  Returns (position of alpha, x of 0, break x)."""
    pos = [a for a in alphas if a > 0]
    if not pos:
        return (lambda a: 1.0), 1.0, None
    lo = min(pos)
    x0 = lo / 10**1.5
    brk = lo / 10**0.75
    return (lambda a: x0 if a == 0 else a), x0, brk


def _yerr(rows: list[dict], key: str, logy: bool) -> np.ndarray:
    """Error bars (2, N) of the means ``key`` of ``rows``: their 95 % confidence intervals (0 where
    undefined); on a log axis the lower bar stops short of 0."""
    lo, hi = [], []
    for r in rows:
        ci, m = r.get(ci_key(key)), r[key]
        down, up = (0.0, 0.0) if ci is None else (m - ci[0], ci[1] - m)
        lo.append(min(down, 0.999 * m) if logy else down)
        hi.append(up)
    return np.asarray([lo, hi], dtype=float)


def _plot_vs_alpha(path: Path, rows: list[dict], key: str, ylabel: str, title: str, *, logy: bool, skip=()) -> bool:
    dyn = [
        r
        for r in rows
        if r["controller"] == DYNAMIC and r["operator"] not in skip and r[key] is not None and (not logy or r[key] > 0)
    ]
    if not dyn:
        return False
    alphas = sorted({r["alpha"] for r in dyn})
    xpos, x0, brk = _alpha_axis(alphas)
    fig = _figure()
    ax = fig.add_subplot()
    for op in dict.fromkeys(r["operator"] for r in dyn):
        rs = sorted((r for r in dyn if r["operator"] == op), key=lambda r: r["alpha"])
        c = _COLOURS.get(op, None)
        posr = [r for r in rs if r["alpha"] > 0]
        if posr:
            ax.errorbar(
                [r["alpha"] for r in posr],
                [r[key] for r in posr],
                yerr=_yerr(posr, key, logy),
                marker="o",
                ms=4,
                lw=1.4,
                capsize=2,
                color=c,
                label=_LABELS.get(op, op),
            )
        zr = [r for r in rs if r["alpha"] == 0]
        if zr:
            ax.errorbar(
                [x0],
                [zr[0][key]],
                yerr=_yerr(zr[:1], key, logy),
                marker="*",
                ms=10,
                capsize=2,
                color=c,
                ls="none",
                label=None if posr else _LABELS.get(op, op),
            )
            if posr:
                ax.plot([x0, posr[0]["alpha"]], [zr[0][key], posr[0][key]], ls=":", lw=1.0, color=c)
    ax.set_xscale("log")
    ticks = sorted({xpos(a) for a in alphas})
    ax.set_xticks(ticks, ["0\n(off the log scale)" if t == x0 and 0.0 in alphas else f"{t:g}" for t in ticks])
    ax.minorticks_off()
    if brk is not None and 0.0 in alphas:  # the axis break between alpha = 0 and the log scale
        ax.axvline(brk, color="0.6", lw=0.8, ls="--")
    if logy:
        ax.set_yscale("log")
    ax.set_xlabel("alpha (integral gain of eq. 6; 1/alpha = manipulability index)")
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=10)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    _save(fig, path)
    return True


def _plot_ki(path: Path, rows: list[dict]) -> bool:
    kin = [r for r in rows if r["controller"] == KINEMATIC]
    if not kin:
        return False
    KIs = sorted({r["KI"] for r in kin}, reverse=True)
    fig = _figure((9.6, 3.6))
    axes = fig.subplots(1, 3)
    panels = [
        ("mean_effort_l2", "effort ∫‖F‖² dt (N² s)"),
        ("mean_shift", "equilibrium shift (m)"),
        ("gain", "gain shift/sqrt(effort) (m/(N s^½))"),
    ]
    for ax, (key, label) in zip(axes, panels):
        for op in dict.fromkeys(r["operator"] for r in kin):
            rs = [r for r in kin if r["operator"] == op and r[key] is not None]
            if not rs or (key != "mean_shift" and op == "zero"):
                continue
            rs.sort(key=lambda r: KIs.index(r["KI"]))
            ax.errorbar(
                [KIs.index(r["KI"]) for r in rs],
                [r[key] for r in rs],
                yerr=_yerr(rs, key, False),
                marker="o",
                ms=4,
                capsize=2,
                color=_COLOURS.get(op),
                label=_LABELS.get(op, op),
            )
        ax.set_xticks(range(len(KIs)), [f"{k:g}" for k in KIs])
        ax.set_xlabel("PI servo integral gain KI")
        ax.set_ylabel(label, fontsize=8)
        ax.grid(True, alpha=0.3)
    axes[1].legend(fontsize=7)
    fig.suptitle(
        "Kinematic mode (alpha = 0, PI velocity servo): integral action lowers the manipulability", fontsize=10
    )
    _save(fig, path)
    return True


def _plot_trajectories(path: Path, cells: list[dict]) -> bool:
    pd = [c for c in cells if c["settings"]["operator"] == "pd"]
    if not pd:
        return False
    dyn = sorted((c for c in pd if c["settings"]["controller"] == DYNAMIC), key=lambda c: -c["settings"]["alpha"])
    kin = sorted((c for c in pd if c["settings"]["controller"] == KINEMATIC), key=lambda c: -c["settings"]["KI"])
    cols = [
        (title, group)
        for title, group in (("dynamic controller", dyn), ("kinematic (alpha = 0, PI servo)", kin))
        if group
    ]
    fig = _figure((5.6 * len(cols), 5.6))
    axes = np.atleast_2d(fig.subplots(2, len(cols), squeeze=False))
    for j, (title, group) in enumerate(cols):
        for k, axis in enumerate("XY"):
            ax = axes[k, j]
            for i, c in enumerate(group):
                s, tr = c["settings"], c["trajectory"]
                xy = np.asarray(tr["consensus"])
                label = f"alpha = {s['alpha']:g}" if s["controller"] == DYNAMIC else f"KI = {s['KI']:g}"
                ax.plot(tr["t"], xy[:, k], lw=1.3, label=label, color=f"C{i}")
            target = group[0]["trajectory"]["target"][k]
            ax.axhline(target, color="tab:red", ls="--", lw=1.0, label=f"target x_h: {target:.3g} m")
            ax.set_xlabel("time t (s)")
            ax.set_ylabel(f"consensus {axis} (m)")
            ax.grid(True, alpha=0.3)
            if k == 0:
                ax.set_title(f"PD operator on robot 1, {title}", fontsize=9)
                ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    fig.suptitle(
        f"Consensus (mean end-effector position) under the PD operator, seed {pd[0]['settings']['seed']}; "
        f"the operator engages at t = {pd[0]['result']['engage_time']:g} s",
        fontsize=10,
    )
    _save(fig, path)
    return True


def write_figures(fig_dir: Path, rows: list[dict], cells: list[dict]) -> list[Path]:
    fig_dir.mkdir(parents=True, exist_ok=True)
    made = []
    plots = [
        (
            "effort_vs_alpha.png",
            lambda p: _plot_vs_alpha(
                p,
                rows,
                "mean_effort_l2",
                "effort ∫‖F‖² dt (N² s)",
                "Operator effort against alpha (dynamic controller)",
                logy=True,
                skip=("zero",),
            ),
        ),
        (
            "shift_vs_alpha.png",
            lambda p: _plot_vs_alpha(
                p,
                rows,
                "mean_shift",
                "equilibrium shift ‖c − c(engagement)‖ (m)",
                "Equilibrium shift against alpha (dynamic controller)",
                logy=False,
            ),
        ),
        (
            "gain_vs_alpha.png",
            lambda p: _plot_vs_alpha(
                p,
                rows,
                "gain",
                "gain shift / sqrt(effort) (m/(N s^½))",
                "Empirical manipulability against alpha (dynamic controller)",
                logy=True,
                skip=("zero",),
            ),
        ),
        ("kinematic_KI.png", lambda p: _plot_ki(p, rows)),
        ("trajectories.png", lambda p: _plot_trajectories(p, cells)),
    ]
    for name, plot in plots:
        path = fig_dir / name
        if plot(path):
            made.append(path)
    return made
