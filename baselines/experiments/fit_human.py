"""Fit a human operator model to a recorded episode: ``consensus-env fit-human``.

    consensus-env fit-human RECORDING --model delayed_pd|crossover|impedance [--out FIT.json] [--json]

RECORDING is a single-operator recording (``consensus-env play --record DIR``, ``evaluate
--record DIR``).  Each model of :mod:`baselines.policies.human` is linear in some parameters
once the others are fixed, so the fit is a least-squares problem on a grid:

* ``delayed_pd``: ``F = kp L D(-e) + kd L D(-x')`` with ``D`` the delay and ``L`` the lag; for
  each (delay, lag) on the grid, ``kp`` and ``kd`` by linear least squares.
* ``crossover``: the same regression (``K_p = kp``, ``T_L = kd / kp``, ``tau_e`` the delay,
  ``T_I`` the lag); the remnant ratio ``rho`` from the residual variance.
* ``impedance``: ``F = K (r - x) + B (r' - x') - M x''``; for each movement time ``T`` on the
  grid, ``K``, ``B`` and ``M`` by linear least squares (``kappa`` is not fitted: 0).

The regressors are the model itself run on the recorded observations with unit parameters,
so the fit uses the very laws the operator runs.  Steps whose recorded action was clipped
(``|a| >= 1``: the force the person meant is not known) are left out.  The noise coefficient
(``noise`` / ``c``: standard deviation per unit of force) is the root mean square of the
residual per unit of the fitted force.

The linear parameters are constrained to be >= 0 (non-negative least squares, exact by trying
each subset of free parameters).  Reported: the parameters; 95 % confidence intervals (linear
parameters: ordinary least squares on the free ones, ``sigma^2 (X^T X)^{-1}``, optimistic when
the residual is coloured, None for one at its bound 0; grid parameters: the profile
interval ``n log(RSS(theta) / RSS_min) <= 3.84`` over the grid, never narrower than its step);
the variance of the force explained ``1 - RSS / TSS``; the residual's autocorrelation at lags
1-5 (a white residual has them near 0).  ``--out`` writes the fit as a JSON file that
``evaluate --operator human:FILE`` runs.
"""

from __future__ import annotations

import argparse
import json
import math
import sys

import numpy as np

from consensus_env.envs.core import OBS, VEL_SCALE
from consensus_env.files import atomic_write_text
from consensus_env.options import JSON, OUT

from ..arguments import MODEL
from ..policies.human import MODELS, fitted_record
from ..policies.scripted import config_of

__all__ = ["fit", "FITTED", "GRIDS", "add_arguments", "run"]

#: The models :func:`fit` fits: each by a regression of its own law (above), so a model registered
#: with :func:`baselines.policies.registry.register_human_model` is run (``evaluate``, a fitted-model
#: file naming it), not fitted.
FITTED = ("delayed_pd", "crossover", "impedance")

#: The grids of the parameters that enter nonlinearly (s).
GRIDS = {
    "delay": tuple(round(0.025 * i, 3) for i in range(0, 25)),  # 0 .. 0.6 s
    "lag": tuple(round(0.025 * i, 3) for i in range(0, 17)),  # 0 .. 0.4 s
    "T": tuple(round(0.1 * i, 2) for i in range(3, 31)),  # 0.3 .. 3 s
}
_CHI2_1_95 = 3.841458820694124  # the 0.95 quantile of chi-square with 1 degree of freedom
_Z95 = 1.959963984540054


def _episodes(recording):
    """(observations (T, D), actions (T, 2)) of each episode, and the env's config."""
    from consensus_env.recording import load_recording

    rec = load_recording(recording)
    if rec.kind != "gymnasium":
        raise ValueError(
            f"recording={str(recording)!r} is a {rec.kind!r} recording; fit-human reads single-operator ones"
        )
    env = rec.make_env()
    try:
        cfg = config_of(env)
    finally:
        env.close()
    eps = [(np.asarray(ep.observations)[: ep.steps], np.asarray(ep.actions)) for ep in rec.episodes if ep.steps > 0]
    if not eps:
        raise ValueError(f"recording={str(recording)!r} holds no steps")
    return eps, cfg, rec


def _response(cls, cfg, obs, **params) -> np.ndarray:
    """The model's force (N) along the recorded observations, noise off."""
    model = cls(reach=cfg.reach, max_force=cfg.max_force, dt=cfg.action_period, **params)
    model.reset([0])
    return np.stack([model(o[None])[0] for o in obs]).astype(np.float64) * cfg.max_force


def _shift(y: np.ndarray, q: float) -> np.ndarray:
    """``y`` (T, 2) delayed by ``q`` steps with linear interpolation, zero before the start: the
    model's delay line (its delay and lag commute, both linear and starting at rest)."""
    m, f = divmod(q, 1.0)
    m = int(m)
    out = np.zeros_like(y)
    if m < len(y):
        out[m:] = (1.0 - f) * y[: len(y) - m]
    if f and m + 1 < len(y):
        out[m + 1 :] += f * y[: len(y) - m - 1]
    return out


def _regressors(name, eps, cfg, lag_or_T) -> list:
    """Per episode, the columns (one per linear parameter, each (T, 2)) at the lag (delayed_pd,
    crossover: delay still 0) or the movement time (impedance) ``lag_or_T``."""
    if name in ("delayed_pd", "crossover"):  # the crossover model without remnant is a delayed, lagged PD
        common = dict(delay=0.0, lag=lag_or_T, noise=0.0)
        units = [dict(kp=1.0, kd=0.0, **common), dict(kp=0.0, kd=1.0, **common)]
        cls = MODELS["delayed_pd"]
    else:
        common = dict(T=lag_or_T, c=0.0, kappa=0.0)
        units = [dict(K=1.0, B=0.0, M=0.0, **common), dict(K=0.0, B=1.0, M=0.0, **common)]
        units.append(dict(K=0.0, B=0.0, M=1.0, **common))
        cls = MODELS["impedance"]
    return [[_response(cls, cfg, o, **u) for o, _ in eps] for u in units]


def _lstsq(cols, y, mask):
    """Non-negative least squares (every model parameter is >= 0), exactly, by trying every
    subset of free columns (at most three): the feasible subset of least residual."""
    X = np.stack([c[mask].ravel() for c in cols], axis=1)
    yy = y[mask].ravel()
    p = X.shape[1]
    best = None
    for bits in range(1, 2**p):
        free = np.array([(bits >> j) & 1 == 1 for j in range(p)])
        sol, *_ = np.linalg.lstsq(X[:, free], yy, rcond=None)
        if np.any(sol < 0):
            continue
        beta = np.zeros(p)
        beta[free] = sol
        res = yy - X @ beta
        rss = float(res @ res)
        if best is None or rss < best[1]:
            best = (beta, rss, X, yy, res, free)
    if best is None:  # no subset fits with non-negative parameters: all zero
        best = (np.zeros(p), float(yy @ yy), X, yy, yy.copy(), np.zeros(p, dtype=bool))
    return best


def _profile_ci(values, rss, n) -> list:
    """The grid values whose profile deviance ``n log(RSS / RSS_min)`` is within the chi-square
    quantile, as [lowest, highest], widened by half a grid step each side."""
    rss = np.asarray(rss)
    ok = n * np.log(rss / rss.min()) <= _CHI2_1_95
    vals = np.asarray(values, dtype=np.float64)[ok]
    step = (values[1] - values[0]) if len(values) > 1 else 0.0
    return [max(float(vals.min()) - step / 2, 0.0), float(vals.max()) + step / 2]


def fit(recording, model: str) -> dict:
    """Fit ``model`` (``delayed_pd``, ``crossover`` or ``impedance``) to ``recording``; returns
    the fitted-model record (see the module doc)."""
    if model not in FITTED:
        raise ValueError(f"model must be one of the models fit-human fits, {list(FITTED)}, got {model!r}")
    eps, cfg, rec = _episodes(recording)
    F = np.concatenate([a.astype(np.float64) for _, a in eps]) * cfg.max_force
    mask = np.all(np.abs(np.concatenate([a for _, a in eps])) < 1.0, axis=1)
    n = int(mask.sum()) * 2
    if n < 10:
        raise ValueError(f"recording={str(recording)!r} has {n // 2} unclipped step(s); the fit needs at least 5")
    if model == "impedance":
        grid = [(T,) for T in GRIDS["T"]]
        grid_names = ("T",)
    else:
        grid = [(d, g) for d in GRIDS["delay"] for g in GRIDS["lag"]]
        grid_names = ("delay", "lag")
    fits = []
    if model == "impedance":
        for (T,) in grid:
            cols = [np.concatenate(c) for c in _regressors(model, eps, cfg, T)]
            fits.append(((T,), cols, *_lstsq(cols, F, mask)))
    else:
        for lag in GRIDS["lag"]:
            lagged = _regressors(model, eps, cfg, lag)
            for delay in GRIDS["delay"]:
                q = delay / cfg.action_period
                cols = [np.concatenate([_shift(y, q) for y in c]) for c in lagged]
                fits.append(((delay, lag), cols, *_lstsq(cols, F, mask)))
        grid = [f[0] for f in fits]
    rss = [f[3] for f in fits]
    best = int(np.argmin(rss))
    value, cols, beta, rss_min, X, yy, res, free = fits[best]
    sigma2 = rss_min / max(n - int(free.sum()), 1)
    cov = np.full((len(beta), len(beta)), np.nan)  # a parameter at its bound 0 has no OLS interval
    cov[np.ix_(free, free)] = sigma2 * np.linalg.pinv(X[:, free].T @ X[:, free])
    se = np.sqrt(np.maximum(np.diag(cov), 0.0))
    tss = float(((yy - yy.mean()) ** 2).sum())
    explained = 1.0 - rss_min / tss if tss > 0 else None
    fitted = (X @ beta).reshape(-1, 2)
    r2 = res.reshape(-1, 2)
    norm = np.linalg.norm(fitted, axis=1)
    big = norm > 1e-6 * cfg.max_force
    noise = float(np.sqrt(np.mean((r2[big] / norm[big, None]) ** 2))) if big.any() else 0.0
    ci = {}
    for j, name in enumerate(grid_names):
        vals = sorted({v[j] for v in grid})
        prof = [min(r for v, r in zip(grid, rss) if v[j] == x) for x in vals]
        ci[name] = _profile_ci(vals, prof, n)
    lin = {}
    if model == "impedance":
        K, B, M = beta
        params = dict(M=M, B=B, K=K, T=value[0], c=noise, kappa=0.0)
        for j, name in enumerate(("K", "B", "M")):
            lin[name] = [float(beta[j] - _Z95 * se[j]), float(beta[j] + _Z95 * se[j])] if free[j] else None
        ci = {"T": ci["T"], **lin}
    else:
        kp, kd = beta
        for j, name in enumerate(("kp", "kd")):
            lin[name] = [float(beta[j] - _Z95 * se[j]), float(beta[j] + _Z95 * se[j])] if free[j] else None
        if model == "delayed_pd":
            params = dict(kp=kp, kd=kd, delay=value[0], lag=value[1], noise=noise)
            ci = {**lin, **ci}
        else:
            if kp <= 0.0:
                raise ValueError(
                    f"the crossover model does not describe recording={str(recording)!r}: its best K_p is 0"
                )
            T_L = kd / kp
            # delta method for T_L = kd / kp
            g = np.array([-kd / kp**2, 1.0 / kp])
            se_TL = float(np.sqrt(g @ cov @ g))
            # the remnant: white noise of variance rho * (running mean square) on the perceived error
            # and rate, through K_p (T_L s + 1), the delay and the lag (variance gain a / (2 - a))
            a = 1.0 if value[1] == 0 else -math.expm1(-cfg.action_period / value[1])
            q = value[0] / cfg.action_period
            pred = []
            for o, _ in eps:
                steps = np.arange(1, len(o) + 1)[:, None]
                ms_e = np.cumsum((o[:, OBS.OWN_POSITION].astype(np.float64) * cfg.reach) ** 2, axis=0) / steps
                ms_v = np.cumsum((o[:, OBS.OWN_VELOCITY].astype(np.float64) * VEL_SCALE) ** 2, axis=0) / steps
                pred.append(_shift(ms_e + T_L**2 * ms_v, q))
            pred = kp**2 * a / (2.0 - a) * np.concatenate(pred)[mask].ravel()
            rho = float(np.sum(res**2) / np.sum(pred)) if np.sum(pred) > 0 else 0.0
            params = dict(K_p=kp, T_L=max(T_L, 0.0), T_I=value[1], tau_e=value[0], rho=rho)
            ci = {
                "K_p": lin["kp"],
                "T_L": [float(T_L - _Z95 * se_TL), float(T_L + _Z95 * se_TL)] if free.all() else None,
                "tau_e": ci["delay"],
                "T_I": ci["lag"],
            }
    acf = [float(np.mean(res[: -2 * k] * res[2 * k :]) / np.mean(res * res)) for k in range(1, 6)]
    return fitted_record(
        model,
        params,
        ci95=ci,
        variance_explained=explained,
        samples=n,
        clipped_steps_left_out=int((~mask).sum()),
        residual_autocorrelation=acf,
        recording=str(recording),
        recorded_operator=rec.operator,
        grid={k: [GRIDS[k][0], GRIDS[k][-1], round(GRIDS[k][1] - GRIDS[k][0], 9)] for k in grid_names},
    )


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``consensus-env fit-human``."""
    parser.add_argument("recording", metavar="RECORDING", help="a single-operator recording directory")
    MODEL.add(parser, required=True, choices=FITTED, metavar=None, help="the human operator model to fit")
    OUT.add(parser, metavar="FIT.json", help="write the fit here (evaluate --operator human:FILE)")
    JSON.add(parser, help="print the fit as one JSON object")


def run(args: argparse.Namespace) -> int:
    """Fit; print a summary (or the JSON).  Exit 2 on a usage problem (one line on stderr)."""
    try:
        result = fit(args.recording, args.model)
    except ValueError as exc:
        print(f"consensus-env fit-human: {exc}", file=sys.stderr)
        return 2
    text = json.dumps(result, indent=1, allow_nan=False)
    if args.out is not None:
        atomic_write_text(args.out, text + "\n")
    if args.json:
        print(json.dumps(result, allow_nan=False))
    else:
        print(f"{args.model} fitted to {args.recording} ({result['samples']} samples):")
        for k, v in result["parameters"].items():
            ci = result["ci95"].get(k)
            print(f"  {k:<6} {v:10.4g}" + ("" if ci is None else f"   95% [{ci[0]:.4g}, {ci[1]:.4g}]"))
        print(f"  (the delay, lag and movement time grids: {result['grid']}; a value at a grid end is not a fit)")
        ve = result["variance_explained"]
        print(f"  variance of the force explained: {'n/a' if ve is None else format(ve, '.4f')}")
    return 0
