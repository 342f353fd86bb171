"""The statistics of evaluation results: per-episode metrics summarised over the seeds, the
Student-t confidence interval of a mean, and the paired comparison of two operators on the same
seeds.

:func:`~baselines.experiments.evaluate.evaluate` summarises its episodes with :func:`summarise`;
:func:`paired_difference` compares two of its results; the benchmark's tables and the training
frontier read the same intervals.  Everything here is re-exported by
:mod:`baselines.experiments.evaluate`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from statistics import NormalDist

import numpy as np

from ..arguments import check_int, check_number

__all__ = [
    "t_quantile",
    "confidence_interval",
    "episode_gain",
    "summarise",
    "compact",
    "paired_difference",
    "format_paired",
    "METRICS",
    "BETTER",
    "PAIRED_METRICS",
    "CONFIDENCE",
    "UNITS",
]

#: Per-episode metrics averaged by :func:`~baselines.experiments.evaluate.evaluate` (the gain is
#: handled apart: it can be undefined).
METRICS = ("return", "effort_l2", "effort_l1", "final_distance", "shift")
#: Confidence level of the ``ci95_*`` intervals.
CONFIDENCE = 0.95

#: The unit of each metric (an empty string: no unit).
UNITS = {
    "return": "",
    "effort_l2": "N^2 s",
    "effort_l1": "N s",
    "final_distance": "m",
    "shift": "m",
    "gain": "m/(N s^1/2)",
}


def t_quantile(p: float, df: int) -> float:
    """The ``p`` quantile (0.5 < p < 1) of Student's t distribution with ``df`` >= 1 degrees of
    freedom: the root of the exact finite-series CDF for integer df (Abramowitz & Stegun 26.7.3
    and 26.7.4), by bisection; the normal quantile beyond df = 10 000."""
    p = check_number("p", p)
    if not 0.5 < p < 1.0:
        raise ValueError(f"p must lie in (0.5, 1), got {p!r}")
    df = check_int("df", df, 1)
    if df > 10_000:
        return NormalDist().inv_cdf(p)
    target = 2.0 * p - 1.0  # P(|T| <= t)

    def central(t: float) -> float:
        theta = math.atan(t / math.sqrt(df))
        c2, s = math.cos(theta) ** 2, math.sin(theta)
        if df % 2 == 1:
            term, total = 1.0, 0.0
            if df > 1:
                total = term = math.cos(theta)
                for k in range(1, (df - 1) // 2):
                    term *= c2 * (2 * k) / (2 * k + 1)
                    total += term
            return 2.0 / math.pi * (theta + s * total)
        term = total = 1.0
        for k in range(1, df // 2):
            term *= c2 * (2 * k - 1) / (2 * k)
            total += term
        return s * total

    lo, hi = 0.0, 1.0
    while central(hi) < target:
        hi *= 2.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if central(mid) < target:
            lo = mid
        else:
            hi = mid
        if hi - lo <= 1e-13 * hi:
            break
    return 0.5 * (lo + hi)


def confidence_interval(values, level: float = CONFIDENCE) -> list[float] | None:
    """The Student-t confidence interval ``[low, high]`` of the mean of ``values`` at ``level``
    (mean -/+ t_{(1 + level) / 2, n - 1} s / sqrt(n), s the sample standard deviation, ddof 1);
    None for fewer than two values or a non-finite result."""
    arr = np.asarray(list(values), dtype=np.float64)
    n = len(arr)
    if n < 2:
        return None
    mean, sd = _mean(arr), _std(arr, ddof=1)
    half = t_quantile(0.5 + level / 2.0, n - 1) * sd / math.sqrt(n)
    if not (math.isfinite(mean) and math.isfinite(half)):
        return None
    return [mean - half, mean + half]


def _mean(arr: np.ndarray) -> float:
    """The mean; exactly the value when every value is the same (``np.mean`` of three copies of a
    number can differ from it in the last bit)."""
    return float(arr[0]) if len(arr) and np.all(arr == arr[0]) else float(np.mean(arr))


def _std(arr: np.ndarray, ddof: int = 0) -> float:
    """The standard deviation; exactly 0 when every value is the same."""
    return 0.0 if len(arr) and np.all(arr == arr[0]) else float(np.std(arr, ddof=ddof))


def _stats(values) -> tuple[float | None, float | None, list | None]:
    vals = [v for v in values if v is not None]
    if not vals:
        return None, None, None
    arr = np.asarray(vals, dtype=np.float64)
    mean, std = _mean(arr), _std(arr)
    return (mean if math.isfinite(mean) else None), (std if math.isfinite(std) else None), confidence_interval(arr)


def episode_gain(shift: float, effort_l2: float) -> float | None:
    """shift / sqrt(effort_l2) (m / (N s^1/2)); None when no effort was spent."""
    if not effort_l2 > 0:
        return None
    g = shift / math.sqrt(effort_l2)
    return g if math.isfinite(g) else None


def summarise(per_episode: list[dict]) -> dict:
    """``mean_<m>``/``std_<m>``/``ci95_<m>`` of :data:`METRICS`, ``gain``/``std_gain``/
    ``ci95_gain``/``gain_episodes``, ``returns``, ``failures``."""
    out: dict = {}
    for m in METRICS:
        out[f"mean_{m}"], out[f"std_{m}"], out[f"ci95_{m}"] = _stats([e[m] for e in per_episode])
    gains = [e["gain"] for e in per_episode if e["gain"] is not None]
    out["gain"], out["std_gain"], out["ci95_gain"] = _stats(gains)
    out["gain_episodes"] = len(gains)
    out["returns"] = [e["return"] for e in per_episode]
    out["failures"] = sum(bool(e["failed"]) for e in per_episode)
    return out


def compact(result: dict) -> dict:
    """The summary numbers of an :func:`~baselines.experiments.evaluate.evaluate` result (no
    per-episode lists or settings)."""
    keep = ("episodes", "gain", "std_gain", "ci95_gain", "gain_episodes", "failures")
    return {k: v for k, v in result.items() if k in keep or k.startswith(("mean_", "std_", "ci95_"))}


#: Metrics of :func:`paired_difference` and the direction in which a difference is better: +1
#: higher is better (the return), -1 lower is better (effort, distance); the shift has no
#: better direction (None).
BETTER = {"return": 1, "effort_l2": -1, "effort_l1": -1, "final_distance": -1, "shift": None}
#: Metrics :func:`paired_difference` compares by default.
PAIRED_METRICS = ("return", "effort_l2", "final_distance")


def paired_difference(result: dict, reference: dict, metrics=PAIRED_METRICS) -> dict:
    """The paired comparison of two :func:`~baselines.experiments.evaluate.evaluate` results on the same seeds: per metric the
    per-seed differences ``result - reference`` and their statistics.

    Both results must have run the same seeds in the same order, and their episodes the same
    targets (with ``target="random"`` a seed draws its own); otherwise ValueError naming the
    mismatch.  Other settings may differ (two operators, or two alphas on common random
    numbers); the caller decides what the comparison means.  ``metrics``: names from
    :data:`BETTER` (default :data:`PAIRED_METRICS`).  A deterministic result that ran one episode
    for its seeds (``evaluate(..., once_if_deterministic=True)``) counts as that episode on each
    of its ``seeds_represented``; when both did, the comparison is the one difference of their two
    episodes (``n`` 1, no interval), exact for every seed.

    Returns ``{"operator", "reference", "seeds", "n", "deterministic", "seeds_represented", "level",
    "metrics": {metric: {...}}}`` (``deterministic``: both ran once, ``n`` 1; ``seeds_represented``:
    the seeds the comparison stands for) with,
    per metric, ``differences`` (one per seed), ``mean``, ``std`` (population, ddof 0, as
    ``std_<metric>`` of :func:`~baselines.experiments.evaluate.evaluate`), ``ci95`` (the Student-t interval of the mean
    difference, :func:`confidence_interval`: ``[low, high]``, None with one seed; ``[d, d]`` when
    every seed gives the same difference d), ``n``, ``direction`` (:data:`BETTER`) and ``better``,
    ``worse``, ``ties``: on how many seeds ``result`` is better than, worse than or equal to
    ``reference`` (None for a metric without a direction)."""
    for name, r in (("result", result), ("reference", reference)):
        if not isinstance(r, Mapping) or not isinstance(r.get("per_episode"), list) or not r["per_episode"]:
            raise ValueError(f"{name} must be a result of evaluate() (with per_episode), got {type(r).__name__}")
    if isinstance(metrics, str) or not hasattr(metrics, "__iter__"):
        raise ValueError(f"metrics must be a sequence of names from {list(BETTER)}, got {metrics!r}")
    metrics = tuple(metrics)
    bad = [m for m in metrics if m not in BETTER]
    if bad or not metrics or len(set(metrics)) != len(metrics):
        raise ValueError(f"metrics must name metrics from {list(BETTER)}, each once, got {list(metrics)!r}")
    once_a, once_b = _ran_once(result), _ran_once(reference)
    deterministic = once_a and once_b
    if deterministic and result["seeds_represented"] != reference["seeds_represented"]:
        raise ValueError(
            "paired_difference needs the same seeds: result stands for seeds "
            f"{result['seeds_represented']}, reference for {reference['seeds_represented']}"
        )
    # one side ran once for seeds the other ran one by one: its episode is every seed's
    a = _every_seed(result) if once_a and not once_b else result["per_episode"]
    b = _every_seed(reference) if once_b and not once_a else reference["per_episode"]
    sa, sb = [e["seed"] for e in a], [e["seed"] for e in b]
    if sa != sb:
        raise ValueError(
            f"paired_difference needs the same seeds in the same order: result has seeds {sa}, reference {sb}"
        )
    for ea, eb in zip(a, b):
        if ea["target"] != eb["target"]:
            raise ValueError(
                f"paired_difference needs the same targets: seed {ea['seed']} has target {ea['target']} in "
                f"result and {eb['target']} in reference"
            )
    out: dict = {
        "operator": result.get("operator"),
        "reference": reference.get("operator"),
        # the names shown: a trained operator from a model file reads as the file's stem
        "operator_label": result.get("label", result.get("operator")),
        "reference_label": reference.get("label", reference.get("operator")),
        "seeds": sa,
        "n": len(sa),
        "deterministic": deterministic,
        "seeds_represented": result["seeds_represented"] if deterministic else sa,
        "level": CONFIDENCE,
        "metrics": {},
    }
    for m in metrics:
        diffs = [float(ea[m]) - float(eb[m]) for ea, eb in zip(a, b)]
        arr = np.asarray(diffs, dtype=np.float64)
        mean, std = _mean(arr), _std(arr)
        direction = BETTER[m]
        if direction is None:
            better = worse = ties = None
        else:
            better = sum(direction * d > 0 for d in diffs)
            worse = sum(direction * d < 0 for d in diffs)
            ties = len(diffs) - better - worse
        out["metrics"][m] = {
            "differences": diffs,
            "mean": mean if math.isfinite(mean) else None,
            "std": std if math.isfinite(std) else None,
            "ci95": confidence_interval(arr),
            "n": len(diffs),
            "direction": direction,
            "better": better,
            "worse": worse,
            "ties": ties,
        }
    return out


def _ran_once(result: Mapping) -> bool:
    """Whether ``result`` is a deterministic evaluation that ran one episode for several seeds
    (``evaluate(..., once_if_deterministic=True)``: ``seeds_represented`` beyond its one episode)."""
    return bool(result.get("deterministic")) and len(result.get("seeds_represented", ())) > len(result["per_episode"])


def _every_seed(result: Mapping) -> list[dict]:
    """The one episode of a deterministic result, once per seed it stands for."""
    (episode,) = result["per_episode"]
    return [{**episode, "seed": int(s)} for s in result["seeds_represented"]]


def format_paired(paired: dict, fmt: str = ".4g") -> str:
    """The lines of a :func:`paired_difference`, e.g. ``trained - pd: return +0.412 [0.35, 0.47]
    (t 95 %, 100 paired seeds), better on 97/100``; ``[n/a]`` with one seed; a deterministic
    comparison its one difference, ``... return +0.412 (deterministic: one episode each stands for
    4 seeds), better``."""
    n = paired["n"]
    head = f"{paired.get('operator_label', paired['operator'])} - {paired.get('reference_label', paired['reference'])}:"
    lines = []
    for m, d in paired["metrics"].items():
        unit = UNITS.get(m, "")
        ci = d["ci95"]
        ci_text = "[n/a]" if ci is None else f"[{format(ci[0], fmt)}, {format(ci[1], fmt)}]"
        mean = "n/a" if d["mean"] is None else format(d["mean"], "+" + fmt)
        if paired.get("deterministic"):  # one exact difference, no interval
            k = len(paired["seeds_represented"])
            text = (
                f"{head} {m} {mean}{' ' + unit if unit else ''} (deterministic: one episode each stands for {k} seeds)"
            )
            if d["better"] is not None:
                text += ", " + ("better" if d["better"] else "worse" if d["worse"] else "equal")
            lines.append(text)
            continue
        seeds = f"{n} paired seed{'s' if n != 1 else ''}"
        text = f"{head} {m} {mean}{' ' + unit if unit else ''} {ci_text} (t {round(100 * CONFIDENCE)} %, {seeds})"
        if d["better"] is not None:
            text += f", better on {d['better']}/{n}"
        lines.append(text)
    return "\n".join(lines)
