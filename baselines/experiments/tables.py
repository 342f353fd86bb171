"""The benchmark's report: one row per cell (:data:`ROW_COLUMNS`), the CSV and Markdown tables
(every mean with its 95 % Student-t confidence interval), the trained operators' paired
differences against PD, and the summary that checks the paper's statements on the numbers.
Everything here is re-exported by :mod:`baselines.experiments.benchmark`.
"""

from __future__ import annotations

import csv
import io

from consensus_env.cell import DYNAMIC, KINEMATIC
from consensus_env.scenarios import CONFIGURATIONS

from ..policies import registry
from .statistics import METRICS, paired_difference

__all__ = [
    "cell_row",
    "csv_text",
    "format_markdown",
    "paired_with_pd",
    "summarise",
    "ci_key",
    "certificate_summary",
    "ROW_COLUMNS",
]

#: Row fields, in CSV order, with units (None: no unit).
#: ``episodes``: the episodes the cell ran; ``deterministic``: every seed gives the same episode
#: (:func:`baselines.experiments.cells.deterministic_cell`), so the cell ran one for all of
#: ``seeds_represented`` (the seeds the row stands for).
#: ``ci95_*`` is the 95 % t confidence interval of the mean ([low, high]; None with one episode).
#: ``KD``: the damping of a ``joint_pd`` cell (None elsewhere, where ``alpha`` is None instead for
#: ``joint_pd``).  ``certificate_ratio``: the worst gain-certificate ratio measured / bound over
#: the cell's episodes and the rows whose assumptions they meet, ``certificate_episodes``: how many
#: episodes had such a row (both None when the sweep ran without certificates; the ratio None
#: when no episode had one).
ROW_COLUMNS: dict[str, str | None] = {
    "config": None,
    "controller": None,
    "alpha": None,
    "KI": None,
    "KD": "N m s/rad",
    "plant": None,
    "operator": None,
    "model": None,
    "episodes": None,
    "seed": None,
    "deterministic": None,
    "seeds_represented": None,
    "duration": "s",
    "engage_time": "s",
    "target": "m",
    **{
        f"{s}_{m}": u
        for m, u in (
            ("return", None),
            ("effort_l2", "N^2 s"),
            ("effort_l1", "N s"),
            ("final_distance", "m"),
            ("shift", "m"),
        )
        for s in ("mean", "std", "ci95")
    },
    "gain": "m/(N s^1/2)",
    "std_gain": "m/(N s^1/2)",
    "ci95_gain": "m/(N s^1/2)",
    "gain_episodes": None,
    "failures": None,
    "statuses": None,
    "all_ok": None,
    "certificate_ratio": None,
    "certificate_episodes": None,
}


# --- rows, table, summary ---------------------------------------------------------------------------
def _status_text(statuses: list[str]) -> str:
    counts = {s: statuses.count(s) for s in dict.fromkeys(statuses)}
    if len(counts) == 1:
        return next(iter(counts))
    return "; ".join(f"{s} x{n}" for s, n in counts.items())


def _certificates(per_episode: list[dict]) -> tuple[float | None, int | None]:
    """The worst ``certificate_ratio`` over the episodes and how many had one (None, None
    without certificates)."""
    if not any("certificate_ratio" in e for e in per_episode):
        return None, None
    vals = [e["certificate_ratio"] for e in per_episode if e.get("certificate_ratio") is not None]
    return (max(vals) if vals else None), len(vals)


def cell_row(cell: dict) -> dict:
    s, r = cell["settings"], cell["result"]
    worst, with_cert = _certificates(r["per_episode"])
    row = {
        "config": s.get("config", "paper"),
        "controller": s["controller"],
        "alpha": s["alpha"],
        "KI": s["KI"],
        "KD": s.get("KD"),
        "plant": r["plant"],
        "operator": s["operator"],
        "model": (s.get("model") or {}).get("file"),
        "episodes": r["episodes"],
        "seed": s["seed"],
        "deterministic": bool(r.get("deterministic", False)),
        "seeds_represented": list(r.get("seeds_represented", r["seeds"])),
        "duration": r["duration"],
        "engage_time": r["engage_time"],
        "target": s["target"],
    }
    for m in METRICS:
        row[f"mean_{m}"], row[f"std_{m}"], row[f"ci95_{m}"] = r[f"mean_{m}"], r[f"std_{m}"], r[f"ci95_{m}"]
    row.update(
        gain=r["gain"],
        std_gain=r["std_gain"],
        ci95_gain=r["ci95_gain"],
        gain_episodes=r["gain_episodes"],
        failures=r["failures"],
        statuses=_status_text(r["statuses"]),
        all_ok=r["all_ok"],
        certificate_ratio=worst,
        certificate_episodes=with_cert,
    )
    return row


def certificate_summary(rows: list[dict]) -> tuple[bool | None, str]:
    """Whether every gain certificate of the rows holds (every ``certificate_ratio`` at most 1;
    None if no row has one) and a sentence saying so, naming the cells where one does not."""
    measured = [r for r in rows if r.get("certificate_episodes") is not None]
    if not measured:
        return None, ""
    have = [r for r in measured if r["certificate_ratio"] is not None]
    if not have:
        return None, "Gain certificates: no episode meets the assumptions of a bound (consensus_env.certificates)."
    bad = [r for r in have if r["certificate_ratio"] > 1.0]
    n_ep = sum(r["certificate_episodes"] for r in have)
    worst = max(have, key=lambda r: r["certificate_ratio"])
    if bad:
        return False, (
            "A GAIN CERTIFICATE FAILS (measured above its bound on a run that meets its assumptions: a bug in the "
            "controller or in the bound) in "
            + ", ".join(f"{_setting_text(r)} {r['operator']} (ratio {r['certificate_ratio']:.3g})" for r in bad)
            + "."
        )
    return True, (
        f"Gain certificates: every bound holds on the {n_ep} episode(s) of {len(have)} cell(s) that meet its "
        f"assumptions (worst measured/bound {worst['certificate_ratio']:.3g}, {_setting_text(worst)} "
        f"{worst['operator']})."
    )


def _setting_text(r: dict) -> str:
    if r["controller"] == "joint_pd":
        return f"joint_pd K_D={r['KD']:g}"
    return f"{r['controller']} alpha={r['alpha']:g}" + ("" if r["KI"] is None else f" KI={r['KI']:g}")


def csv_text(rows: list[dict]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(list(ROW_COLUMNS))
    for r in rows:
        vals = []
        for k in ROW_COLUMNS:
            v = r[k]
            vals.append("" if v is None else (";".join(f"{x:g}" for x in v) if isinstance(v, list) else v))
        w.writerow(vals)
    return buf.getvalue()


def _g(v, spec: str) -> str:
    return "-" if v is None else format(v, spec)


def _ci_text(ci, spec: str) -> str:
    """A 95 % confidence interval as ``[low, high]``; ``[n/a]`` when undefined (one episode)."""
    return "[n/a]" if ci is None else f"[{format(ci[0], spec)}, {format(ci[1], spec)}]"


def ci_key(mean_key: str) -> str:
    return "ci95_" + (mean_key[5:] if mean_key.startswith("mean_") else mean_key)


def _mci(row: dict, mean_key: str, spec: str, unit: str = "") -> str:
    """A mean with its 95 % confidence interval beside it: ``0.529 m [0.527, 0.531]``, ``[n/a]``
    with one episode; a deterministic row's value alone, ``0.529 m`` (its one episode is every
    seed's)."""
    m = row[mean_key]
    if m is None:
        return "-"
    text = f"{format(m, spec)}{' ' + unit if unit else ''}"
    return text if row.get("deterministic") else f"{text} {_ci_text(row.get(ci_key(mean_key)), spec)}"


def _pm(row: dict, mean_key: str, std_key: str, spec: str, show_std: bool) -> str:
    """A table cell: mean [95 % CI] (``[n/a]`` with one episode), with ``± std`` when the table's
    episodes differ; a deterministic row's value alone."""
    m, s = row[mean_key], row[std_key]
    if m is None:
        return "-"
    if row.get("deterministic"):
        return format(m, spec)
    ci = _ci_text(row.get(ci_key(mean_key)), spec)
    if show_std and s is not None:
        return f"{format(m, spec)} ± {format(s, spec)} {ci}"
    return f"{format(m, spec)} {ci}"


_STD_KEYS = [f"std_{m}" for m in METRICS] + ["std_gain"]


def format_markdown(rows: list[dict], summary: dict | None = None) -> str:
    """The paper configuration's rows as a Markdown table, then (if ``summary`` has any) the
    paired trained - PD differences, the summary sentences, and (if the sweep ran it) the robust
    configuration's table.  Every cell shows its mean with the 95 % Student-t confidence interval
    of the mean over the episodes beside it, ``mean [low, high]`` (``[n/a]`` with one episode per
    cell; ``± std`` (ddof 0) too when some standard deviation of the table is not 0), but for a
    deterministic row (one episode stands for every seed), which shows its value alone; the
    footnote says so once."""
    paper = [r for r in rows if r.get("config", "paper") == "paper"]
    others = [r for r in rows if r.get("config", "paper") != "paper"]
    text = _table(paper, summary)
    for config in dict.fromkeys(r["config"] for r in others):
        opts = ", ".join(f"{k}={v}" for k, v in CONFIGURATIONS[config].items())
        text += (
            f"\n**The {config} configuration** ({opts}; `consensus_env.scenarios.CONFIGURATIONS`), same "
            f"episodes:\n\n" + _table([r for r in others if r["config"] == config], None)
        )
    return text


def _certificate_cell(r: dict) -> str:
    """The certificate column: worst ratio (episodes with a certificate / episodes); bold above 1."""
    ratio, n = r["certificate_ratio"], r["certificate_episodes"]
    if ratio is None:
        return f"n/a (0/{r['episodes']})"
    text = f"{ratio:.3g} ({n}/{r['episodes']})"
    return f"**{text}**" if ratio > 1.0 else text


def _table(rows: list[dict], summary: dict | None) -> str:
    certs = any(r.get("certificate_episodes") is not None for r in rows)
    drawn = [r for r in rows if not r.get("deterministic")]  # the rows whose seeds differ
    multi = any(r["episodes"] > 1 for r in drawn)
    show_std = multi and not all(r[k] in (0.0, None) for r in drawn for k in _STD_KEYS)
    head = [
        "controller",
        "alpha",
        "KI",
        "1/alpha",
        "operator",
        "return",
        "effort ∫‖F‖² dt (N² s)",
        "effort ∫‖F‖ dt (N s)",
        "final distance (m)",
        "shift (m)",
        "gain (m/(N s^½))",
        "status",
    ] + (["certificate measured/bound, worst (episodes with one)"] if certs else [])
    lines = ["| " + " | ".join(head) + " |", "|" + "|".join("---" for _ in head) + "|"]
    for r in rows:
        jpd = r["controller"] == "joint_pd"
        cells = [
            f"joint_pd K_D = {r['KD']:g}" if jpd else r["controller"],
            "-" if jpd else f"{r['alpha']:g}",
            "-" if r["KI"] is None else f"{r['KI']:g}",
            "-" if jpd else "∞" if r["alpha"] == 0 else f"{1 / r['alpha']:g}",
            r["operator"],
            _pm(r, "mean_return", "std_return", ".3f", show_std),
            _pm(r, "mean_effort_l2", "std_effort_l2", ".4g", show_std),
            _pm(r, "mean_effort_l1", "std_effort_l1", ".4g", show_std),
            _pm(r, "mean_final_distance", "std_final_distance", ".4f", show_std),
            _pm(r, "mean_shift", "std_shift", ".4f", show_std),
            _pm(r, "gain", "std_gain", ".3g", show_std),
            r["statuses"],
        ] + ([_certificate_cell(r)] if certs else [])
        lines.append("| " + " | ".join(cells) + " |")
    if rows:
        r0 = rows[0]
        tgt = r0["target"] if isinstance(r0["target"], str) else f"({r0['target'][0]:g}, {r0['target'][1]:g}) m"
        stats = []
        if drawn:
            d0 = drawn[0]
            stats.append(
                (
                    "Mean ± std (ddof 0) [95% t confidence interval of the mean]"
                    if show_std
                    else "Mean [95% t confidence interval of the mean]"
                    if multi
                    else "Mean [95% t confidence interval of the mean: n/a with one episode per cell]"
                )
                + f" over {d0['episodes']} episode(s) per cell"
            )
        if len(drawn) < len(rows):
            stats.append(
                ("Deterministic" if not drawn else "the rows without an interval are deterministic")
                + ": one episode stands for every seed (no measurement noise, a fixed target, a network whose "
                "links draw nothing, an operator that draws nothing), so the value has no interval"
            )
        seeds = r0.get("seeds_represented") or list(range(r0["seed"], r0["seed"] + r0["episodes"]))
        span = _span(seeds)
        lines += [
            "",
            f"{'; '.join(stats)}; seeds {span}, target {tgt}, {r0['duration']:g} s episodes after the env's "
            f"{r0['engage_time']:g} s warm-up. Shift: consensus moved since the operator engaged; gain = shift / "
            "sqrt(effort ∫‖F‖² dt) per episode (undefined without effort). The graph (Fig. 1) and q0 are "
            "a documented reconstruction, not in the paper's text."
            + (
                " Certificate: the largest measured/bound of the gain certificates (consensus_env.certificates: "
                "Theorem 1's bounds, Remark 5's for joint_pd) over the episodes and the bounds whose assumptions "
                "the episode meets; n/a where none applies; above 1 is a bug."
                if certs
                else ""
            )
            + (
                " joint_pd: Remark 5's PD teleoperator (teleoperator_scenario: two arms, 0.5 s delays, K_P = 20; "
                "the operator on the master)."
                if any(r["controller"] == "joint_pd" for r in rows)
                else ""
            ),
        ]
    if summary is not None and summary.get("paired"):
        lines += ["", _paired_table(summary["paired"])]
    if summary is not None:
        lines += ["", summary["text"]]
    return "\n".join(lines) + "\n"


#: Columns of the paired table: metric, heading, format.
_PAIRED_COLUMNS = (
    ("return", "Δ return", ".3f"),
    ("effort_l2", "Δ effort ∫‖F‖² dt (N² s)", ".4g"),
    ("final_distance", "Δ final distance (m)", ".4f"),
)


_PAIRED_SHORT = {"return": "return", "effort_l2": "effort", "final_distance": "distance"}


def _operator_text(operator: str) -> str:
    """How the summary speaks of a trained operator: "the trained operator", "the ppo operator"."""
    return f"the {operator} operator"


def _paired_table(paired: list[dict]) -> str:
    """The trained - PD paired differences as a Markdown table (with an operator column when
    operators other than ``trained`` are paired)."""
    named = any(p.get("operator", "trained") != "trained" for p in paired)
    head = (
        ["controller", "alpha", "KI"]
        + (["operator"] if named else [])
        + ["model"]
        + [h for _, h, _ in _PAIRED_COLUMNS]
        + ["better on" if named else "trained better on"]
    )
    title = "Trained operators - PD" if named else "Trained - PD"
    once = [bool(p.get("deterministic")) for p in paired]
    what = []
    if not all(once):
        what.append("per-seed differences: mean [95% t confidence interval of the mean difference; n/a with one seed]")
    if any(once):
        what.append(
            ("deterministic" if all(once) else "the rows without an interval are deterministic")
            + ": the one difference of the two episodes, each standing for every seed"
        )
    lines = [
        f"**{title}, paired over the same seeds** ({'; '.join(what)}; better: higher return, lower effort, "
        "lower distance):",
        "",
        "| " + " | ".join(head) + " |",
        "|" + "|".join("---" for _ in head) + "|",
    ]
    for p in paired:
        ms = p["metrics"]
        cells = [
            p["controller"],
            f"{p['alpha']:g}",
            "-" if p["KI"] is None else f"{p['KI']:g}",
            *([p.get("operator", "trained")] if named else []),
            p.get("model") or "-",
        ]
        det = p.get("deterministic", False)
        for m, _, spec in _PAIRED_COLUMNS:
            d = ms[m]
            ci = "" if det else " " + _ci_text(d["ci95"], spec)
            cells.append("-" if d["mean"] is None else f"{format(d['mean'], '+' + spec)}{ci}")
        cells.append(
            ", ".join(
                f"{_PAIRED_SHORT[m]} "
                + (("yes" if ms[m]["better"] else "no") if det else f"{ms[m]['better']}/{p['n']}")
                for m, _, _ in _PAIRED_COLUMNS
            )
        )
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def paired_with_pd(cells: list[dict]) -> list[dict]:
    """The trained cells' (every trained operator's: ``trained``, ``cmaes``, ``ppo``, ``sac``)
    paired differences against the PD cell of the same configuration, setting and seeds
    (:func:`baselines.experiments.evaluate.paired_difference` of the two results): one record per
    trained cell with a PD cell, with the cell's ``config``, ``controller``, ``alpha``, ``KI`` and
    ``model`` (file name) added, in table order."""
    out = []
    trained = registry.operator_names("trained")
    for c in cells:
        s = c["settings"]
        if s["operator"] not in trained:
            continue
        key = ("config", "controller", "alpha", "KI", "episodes", "seed", "duration", "target", "plant", "network")
        ref = next(
            (
                d
                for d in cells
                if d["settings"]["operator"] == "pd" and all(d["settings"].get(k) == s.get(k) for k in key)
            ),
            None,
        )
        if ref is None:
            continue
        p = paired_difference(c["result"], ref["result"])
        out.append(
            {
                "config": s.get("config", "paper"),
                "controller": s["controller"],
                "alpha": s["alpha"],
                "KI": s["KI"],
                "model": (s.get("model") or {}).get("file"),
                **p,
            }
        )
    return out


def _span(seeds) -> str:
    """Seeds as ``0..3`` (consecutive) or their list."""
    seeds = list(seeds)
    if len(seeds) > 1 and seeds == list(range(seeds[0], seeds[0] + len(seeds))):
        return f"{seeds[0]}..{seeds[-1]}"
    return ", ".join(str(s) for s in seeds)


def _find(rows, operator, controller, *, alpha=None, KI=None):
    for r in rows:
        if (
            r["operator"] == operator
            and r["controller"] == controller
            and (alpha is None or r["alpha"] == alpha)
            and (KI is None or r["KI"] == KI)
        ):
            return r
    return None


def summarise(rows: list[dict], paired: list[dict] | None = None) -> dict:
    """Check the paper's statements on the rows (PD operator); return ``{"checks": {...}, "text",
    "paired"}``.  Every mean in the text has its 95 % confidence interval beside it (``[n/a]``
    with one episode per cell).

    Checks (None where the grid lacks the cells): ``shift_grows_as_alpha_falls`` (dynamic PD
    shift strictly increasing as alpha decreases), ``gain_grows_as_alpha_falls``,
    ``gain_largest_at_alpha_0``, ``effort_falls_as_alpha_falls``, ``KI_lowers_shift`` (kinematic
    shift at the largest KI below that at the smallest) and ``KI_lowers_gain``; and per trained
    cell ``<operator>_beats_pd_at_alpha_<a>`` (dynamic) or ``<operator>_beats_pd_at_kinematic_KI_<k>``
    (``<operator>``: ``trained``, ``cmaes``, ``ppo`` or ``sac``):
    the trained operator's return is higher than PD's, by the mean of the per-seed differences
    when ``paired`` (:func:`paired_with_pd`, same seeds) has the cell, else by the means.
    ``paired`` is returned under ``"paired"`` (the paper configuration's records).  When the rows
    carry gain certificates, ``certificates_hold`` (:func:`certificate_summary`): every
    certificate ratio is at most 1 (None if no episode meets a bound's assumptions)."""
    checks: dict = {}
    parts = []
    dyn = sorted((r for r in rows if r["operator"] == "pd" and r["controller"] == DYNAMIC), key=lambda r: -r["alpha"])
    if len(dyn) >= 2:
        shifts = [r["mean_shift"] for r in dyn]
        gains = [r["gain"] for r in dyn]
        efforts = [r["mean_effort_l2"] for r in dyn]
        checks["shift_grows_as_alpha_falls"] = all(b > a for a, b in zip(shifts, shifts[1:]))
        ok_g = all(g is not None for g in gains)
        checks["gain_grows_as_alpha_falls"] = ok_g and all(b > a for a, b in zip(gains, gains[1:]))
        checks["effort_falls_as_alpha_falls"] = all(b < a for a, b in zip(efforts, efforts[1:]))
        listing = ", ".join(f"{_mci(r, 'mean_shift', '.3f', 'm')} at alpha = {r['alpha']:g}" for r in dyn)
        parts.append(
            (
                "With the PD operator the equilibrium shift grows as alpha falls ("
                if checks["shift_grows_as_alpha_falls"]
                else "With the PD operator the equilibrium shift does NOT grow monotonically as alpha falls ("
            )
            + listing
            + "), as 1/alpha, Theorem 1's manipulability index, predicts"
            + ("" if checks["shift_grows_as_alpha_falls"] else " (not shown here)")
            + "."
        )
        parts.append(
            f"Its effort ∫‖F‖² dt {'falls' if checks['effort_falls_as_alpha_falls'] else 'changes'} "
            f"from {_mci(dyn[0], 'mean_effort_l2', '.4g')} to {_mci(dyn[-1], 'mean_effort_l2', '.4g')} N² s"
            + ("" if checks["effort_falls_as_alpha_falls"] else " (not monotonically)")
            + ", and the gain "
            "shift/sqrt(effort) "
            + ("grows" if checks["gain_grows_as_alpha_falls"] else "does not grow monotonically")
            + (f" from {_mci(dyn[0], 'gain', '.3g')} to {_mci(dyn[-1], 'gain', '.3g')} m/(N s^½)" if ok_g else "")
            + "."
        )
        zero = [r for r in dyn if r["alpha"] == 0.0]
        if zero and ok_g:
            checks["gain_largest_at_alpha_0"] = all(zero[0]["gain"] >= g for g in gains)
            parts.append(
                "At alpha = 0 (index 1/alpha = ∞: the gain from force to equilibrium shift is unbounded, "
                "any impulse leaves a permanent shift) the empirical gain is "
                + (
                    "the largest of the sweep."
                    if checks["gain_largest_at_alpha_0"]
                    else "NOT the largest of the sweep."
                )
            )
    kin = sorted((r for r in rows if r["operator"] == "pd" and r["controller"] == KINEMATIC), key=lambda r: -r["KI"])
    if len(kin) >= 2:
        hi, lo = kin[0], kin[-1]
        checks["KI_lowers_shift"] = hi["mean_shift"] < lo["mean_shift"]
        checks["KI_lowers_gain"] = hi["gain"] is not None and lo["gain"] is not None and hi["gain"] < lo["gain"]
        parts.append(
            f"Under the PI velocity servo (kinematic, alpha = 0) the integral action lowers the "
            f"manipulability: KI = {hi['KI']:g} shifts {_mci(hi, 'mean_shift', '.3f', 'm')} against "
            f"{_mci(lo, 'mean_shift', '.3f', 'm')} at KI = {lo['KI']:g}"
            if checks["KI_lowers_shift"]
            else f"Under the PI velocity servo (kinematic, alpha = 0) KI = {hi['KI']:g} does NOT shift less "
            f"({_mci(hi, 'mean_shift', '.3f', 'm')}) than KI = {lo['KI']:g} ({_mci(lo, 'mean_shift', '.3f', 'm')})"
        )
        parts[-1] += (
            f" (gain {_mci(hi, 'gain', '.3g')} against {_mci(lo, 'gain', '.3g')} m/(N s^½))."
            if hi["gain"] is not None and lo["gain"] is not None
            else "."
        )
    by_cell = {
        (p.get("operator", "trained"), p["controller"], p["alpha"], p["KI"]): p
        for p in (paired or [])
        if p.get("config", "paper") == "paper"
    }
    names = registry.operator_names("trained")
    trained = [r for r in rows if r["operator"] in names and r.get("config", "paper") == "paper"]
    for t in trained:
        op, who = t["operator"], _operator_text(t["operator"])
        pd = _find(rows, "pd", t["controller"], alpha=t["alpha"], KI=t["KI"])
        if pd is None:
            continue
        where = (
            f"alpha = {t['alpha']:g}"
            if t["controller"] == DYNAMIC
            else f"kinematic alpha = {t['alpha']:g}, KI = {t['KI']:g}"
        )
        key = (
            f"{op}_beats_pd_at_alpha_{t['alpha']:g}"
            if t["controller"] == DYNAMIC
            else f"{op}_beats_pd_at_kinematic_KI_{t['KI']:g}"
        )
        p = by_cell.get((op, t["controller"], t["alpha"], t["KI"]))
        if p is not None and p.get("deterministic"):  # one exact difference, every seed's
            ms = p["metrics"]
            better = ms["return"]["mean"] > 0
            parts.append(
                f"At {where} {who} earns a {'higher' if better else 'lower'} return than PD on every seed "
                f"(deterministic: one episode each stands for seeds {_span(p['seeds_represented'])}): difference "
                f"{ms['return']['mean']:+.3f}; effort ∫‖F‖² dt {ms['effort_l2']['mean']:+.4g} N² s, final distance "
                f"{ms['final_distance']['mean']:+.3f} m."
            )
        elif p is not None:
            ms = p["metrics"]
            better = ms["return"]["mean"] > 0
            ci = ms["return"]["ci95"]
            sure = (
                ""
                if ci is None
                else " (every seed gave the same difference)"
                if ci[0] == ci[1]
                else " (the interval excludes 0)"
                if ci[0] > 0 or ci[1] < 0
                else " (the interval includes 0: not distinguishable on these seeds)"
            )
            parts.append(
                f"At {where} {who} earns a {'higher' if better else 'lower'} return than PD on the "
                f"same {p['n']} seed(s): paired difference {ms['return']['mean']:+.3f} {_ci_text(ci, '.3f')}{sure}, "
                f"better on {ms['return']['better']}/{p['n']}; effort ∫‖F‖² dt "
                f"{ms['effort_l2']['mean']:+.4g} {_ci_text(ms['effort_l2']['ci95'], '.4g')} N² s, final distance "
                f"{ms['final_distance']['mean']:+.3f} {_ci_text(ms['final_distance']['ci95'], '.3f')} m."
            )
        else:  # no per-episode results: the means, each with its interval
            better = t["mean_return"] > pd["mean_return"]
            less = t["mean_effort_l2"] < pd["mean_effort_l2"]
            parts.append(
                f"At {where} {who} earns a {'higher' if better else 'lower'} mean "
                f"return than PD ({_mci(t, 'mean_return', '.3f')} vs {_mci(pd, 'mean_return', '.3f')}) with "
                f"{'less' if less else 'more'} effort ({_mci(t, 'mean_effort_l2', '.4g')} vs "
                f"{_mci(pd, 'mean_effort_l2', '.4g')} N² s), ending {_mci(t, 'mean_final_distance', '.3f')} m (vs "
                f"{_mci(pd, 'mean_final_distance', '.3f')} m) from the target."
            )
        checks[key] = better
    bad = [r for r in rows if not r["all_ok"]]
    if bad:
        parts.append(
            "Cells with episodes that did not end 'ok': "
            + ", ".join(f"{_setting_text(r)} {r['operator']} ({r['statuses']})" for r in bad)
            + "."
        )
    held, text = certificate_summary(rows)
    if text:
        checks["certificates_hold"] = held
        parts.append(text)
    if not parts:
        parts.append("The grid has too few PD cells to check the paper's statements.")
    if any(not r.get("deterministic") for r in rows):
        parts.append("Brackets: the 95% t confidence interval of the mean over the seeds (n/a with one episode).")
    if any(r.get("deterministic") for r in rows):
        parts.append(
            "Values without brackets are deterministic cells' (one episode for all their seeds)."
            if any(not r.get("deterministic") for r in rows)
            else "No brackets: every cell is deterministic (one episode for all its seeds)."
        )
    return {"checks": checks, "text": " ".join(parts), "paired": list(by_cell.values())}
