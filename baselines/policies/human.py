r"""Human operator models from the manual-control and motor-control literature.

Each model is an operator policy like :class:`~baselines.policies.scripted.PDPolicy` (built
with ``Model.for_env(env, **parameters)``, called as ``action = policy(obs)`` on one
observation ``(D,)`` or a batch ``(B, D)``), but with a state: a reaction delay, a filter, a
movement in progress, a noise generator.  ``policy.reset(seeds)`` starts new episodes (``seeds``
one int, world ``i`` of the next batch then drawing from ``default_rng((seed, i))``, or one
seed per world); a world whose observation shows the start of an episode (elapsed fraction 0)
has its delay line, filter and movement cleared, its generator kept.  All randomness is drawn
from those per-world generators, so a seeded episode is the same bit for bit however the
episodes are batched.  Time is counted in agent steps (``t_k = k dt``, ``k`` the calls since
the episode started, ``dt`` the env's ``action_period``).

The force ``F`` (N) each model produces is returned as the action ``F / max_force`` without
clipping: the env clips it to ``[-1, 1]`` (the force to ``max_force`` per axis) and counts the
clipped steps in ``info["clipped"]``.  Positions are the operated end-effector's relative to the
agent's target, ``e = x - x_h``; velocities ``x'``.

:class:`DelayedPD` -- the paper's PD human (Sec. V-B) with a reaction delay ``d`` and a
first-order neuromuscular lag ``tau``::

    u(t) = -kd x'(t) - kp e(t)                  (the PD force on what is seen)
    F(s) = e^{-d s} / (tau s + 1) * u(s)

The delay line interpolates linearly between agent steps (``u = 0`` before the episode's
first observation); the lag is the exact zero-order-hold discretisation
``y_k = (1 - a) y_{k-1} + a u_k``, ``a = 1 - exp(-dt / tau)`` (``a = 1`` at ``tau = 0``), so a
step in ``u`` at step 0 gives ``y_k = 1 - exp(-(k + 1) dt / tau)``.  Defaults: ``kp = 30 N/m``,
``kd = 15 N s/m`` (the paper's), ``d = 0.2 s`` (visual-motor reaction delays of 0.15-0.25 s
are typical), ``tau = 0.1 s`` (a neuromuscular time constant of about 0.1 s, as in McRuer's
precision model).  ``noise`` (default 0) adds the signal-dependent noise of
:class:`ImpedanceOperator` to the force.  With ``delay = lag = noise = 0`` it is PD exactly.

:class:`CrossoverOperator` -- McRuer's crossover model: near the crossover frequency the
operator adapts so that operator times plant is about ``omega_c e^{-tau_e s} / s``; the
operator's describing function is::

    Y_p(s) = K_p (T_L s + 1) / (T_I s + 1) * e^{-tau_e s}

acting on the perceived error ``-e`` and its rate ``-x'`` (the lead ``T_L s`` is the rate, read
from the velocity observation).  Remnant (Levison, Baron and Kleinman's observation-noise
model): each perceived signal carries white noise whose variance is a fixed fraction ``rho`` of
the signal's own variance, ``var(n_e) = rho * mean(e^2)``, ``var(n_v) = rho * mean(x'^2)``
(running mean squares over the episode so far, per axis); a noise-to-signal ratio of about
-20 dB (``rho = 0.01``) is the value the optimal-control model uses.  Defaults ``K_p = 30 N/m``
and ``T_L = 0.5 s`` keep the paper's PD at low frequency (``kp = K_p``, ``kd = K_p T_L``);
``T_I = 0.1 s`` (the lag), ``tau_e = 0.3 s`` (McRuer and Jex report effective delays of
about 0.2-0.5 s, larger for plants that need lead).  Against an effective end-effector mass
``m`` the loop near crossover is ``K_p T_L / (m s) e^{-tau_e s}``: ``omega_c = K_p T_L / m``.

:class:`ImpedanceOperator` -- the hand as a mass-spring-damper attached to the end-effector,
driven along a minimum-jerk reference from where the episode starts to the target (Flash and
Hogan)::

    r(t) - x_h = e_0 (1 - s(t / T)),   s(u) = 10 u^3 - 15 u^4 + 6 u^5   (u clipped to [0, 1])
    F = K_eff (r - x) + B (r' - x') - M x'',   K_eff = K (1 + kappa |F_prev|)
    F_noisy = F + c |F| n,   n ~ N(0, I_2)

``e_0`` is the episode's first observed ``e``, ``x''`` the backward difference of the observed
velocity (0 at the first step), ``|F_prev|`` the previous step's force.  The signal-dependent
noise (Harris and Wolpert: the standard deviation of the motor noise grows in proportion to the
force) has standard deviation ``c |F|`` per axis.  Defaults: ``M = 0.554 kg``,
``B = 6.45 N s/m``, ``K = 135 N/m`` (a measured point of human arm endpoint impedance),
``T = 1.5 s`` (a chosen movement time), ``c = 0.05`` (a chosen coefficient of variation;
isometric-force studies report a few percent), ``kappa = 0`` (stiffness rising with force
is optional).
"""

from __future__ import annotations

import math

import numpy as np

from consensus_env.envs.core import OBS, VEL_SCALE

from .scripted import PDPolicy, config_of

__all__ = [
    "HumanModel",
    "check_model",
    "DelayedPD",
    "CrossoverOperator",
    "ImpedanceOperator",
    "minimum_jerk",
    "MODELS",
    "FITTED_FORMAT",
    "fitted_record",
    "load_fitted",
]


def minimum_jerk(u):
    """The minimum-jerk profile ``s(u) = 10 u^3 - 15 u^4 + 6 u^5`` and its derivative
    ``s'(u) = 30 u^2 - 60 u^3 + 30 u^4``, with ``u`` clipped to [0, 1]."""
    u = np.clip(np.asarray(u, dtype=np.float64), 0.0, 1.0)
    return u**3 * (10.0 + u * (-15.0 + 6.0 * u)), 30.0 * u**2 * (1.0 + u * (-2.0 + u))


def _param(name: str, value, *, positive: bool = False) -> float:
    ok = isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool)
    if not ok or not math.isfinite(value) or value < 0 or (positive and value == 0):
        raise ValueError(f"{name} must be a finite number {'> 0' if positive else '>= 0'}, got {value!r}")
    return float(value)


class HumanModel:
    """The shared machinery: parameters, per-world generators and episode state, time from the
    observation, a linear-interpolation delay line and a first-order lag.

    A model subclasses it with its :data:`PARAMETERS`, its :data:`NOISE` parameters and
    ``_force(k, obs, e, v)``: the force ``(B, 2)`` (N) at agent steps ``k`` ``(B,)`` from the
    observations ``obs`` ``(B, D)``, the offsets ``e = x - x_h`` and the velocities ``x'`` (m,
    m/s), drawing from ``self._normal``; the building blocks ``_delayed``, ``_lagged`` and
    ``_signal_noise``, and the episode state hooks ``_new_state`` / ``_clear_state``, are its
    to use (:func:`check_model`)."""

    #: parameter name -> (default, must be > 0)
    PARAMETERS: dict = {}
    #: The parameters that scale the model's draws: with all of them 0 it draws nothing.
    NOISE: tuple = ()

    def __init__(self, *, reach: float, max_force: float, dt: float, **params):
        unknown = sorted(set(params) - set(self.PARAMETERS))
        if unknown:
            raise ValueError(
                f"unknown parameter(s) {unknown} of {type(self).__name__}; its parameters are {list(self.PARAMETERS)}"
            )
        self.reach = _param("reach", reach, positive=True)
        self.max_force = _param("max_force", max_force, positive=True)
        self.dt = _param("dt", dt, positive=True)
        for name, (default, positive) in self.PARAMETERS.items():
            setattr(self, name, _param(name, params.get(name, default), positive=positive))
        self._seeds: list | int = 0
        self._rngs: list = []
        self._B = 0

    @classmethod
    def for_env(cls, env, **params):
        """The model for ``env``'s settings (reach, max_force, action_period, episode steps)."""
        cfg = config_of(env)
        return cls(reach=cfg.reach, max_force=cfg.max_force, dt=cfg.action_period, **params)

    @property
    def deterministic(self) -> bool:
        """Whether the model draws nothing (every :data:`NOISE` parameter 0): its episodes are then
        the same whatever the seeds of :meth:`reset` (``baselines.policies.registry.deterministic_operator``)."""
        return all(getattr(self, name) == 0.0 for name in self.NOISE)

    def params(self) -> dict:
        """The model's parameters (name -> value)."""
        return {name: getattr(self, name) for name in self.PARAMETERS}

    def __repr__(self) -> str:
        return f"{type(self).__name__}({', '.join(f'{k}={v!r}' for k, v in self.params().items())})"

    # --- episodes and generators
    def reset(self, seeds) -> None:
        """Start new episodes: ``seeds`` an int (world ``i`` draws from ``default_rng((seed, i))``)
        or a sequence of one seed per world."""
        if isinstance(seeds, (int, np.integer)) and not isinstance(seeds, bool) and seeds >= 0:
            self._seeds = int(seeds)
            self._B = 0  # worlds made at the next call, when their number is known
            return
        if isinstance(seeds, (str, bytes)) or not hasattr(seeds, "__iter__"):
            raise ValueError(f"seeds must be an int >= 0 or a sequence of them, got {seeds!r}")
        seeds = list(seeds)
        if not seeds or any(not isinstance(s, (int, np.integer)) or isinstance(s, bool) or s < 0 for s in seeds):
            raise ValueError(f"seeds must be an int >= 0 or a non-empty sequence of them, got {seeds!r}")
        self._seeds = [int(s) for s in seeds]
        self._start(len(seeds))

    def _start(self, B: int) -> None:
        if isinstance(self._seeds, int):
            self._rngs = [np.random.default_rng((self._seeds, i)) for i in range(B)]
        else:
            if len(self._seeds) != B:
                raise ValueError(f"the policy was reset for {len(self._seeds)} world(s), got a batch of {B}")
            self._rngs = [np.random.default_rng(s) for s in self._seeds]
        self._B = B
        self._k = np.zeros(B, dtype=np.int64)  # each world's agent step
        self._u = np.zeros((B, 64, 2))  # the delay line: the signal at each agent step (grows)
        self._y = np.zeros((B, 2))  # the lag's state
        self._new_state(B)

    def _new_state(self, B: int) -> None:
        """Model-specific episode state (all worlds)."""

    def _clear(self, b: int) -> None:
        self._k[b] = 0
        self._u[b] = 0.0
        self._y[b] = 0.0
        self._clear_state(b)

    def _clear_state(self, b: int) -> None:
        """Model-specific episode state of world ``b``."""

    def _normal(self, size: int) -> np.ndarray:
        """``(B, size)`` standard normals, world ``b``'s from its own generator."""
        return np.stack([rng.standard_normal(size) for rng in self._rngs])

    # --- the building blocks
    def _delayed(self, k: np.ndarray, u: np.ndarray, delay: float) -> np.ndarray:
        """Store ``u`` (B, 2) at steps ``k`` and return the signal ``delay`` seconds earlier,
        linearly interpolated between steps (zero before step 0)."""
        rows = np.arange(len(k))
        self._u[rows, k] = u
        q = delay / self.dt
        if abs(q - round(q)) < 1e-9:  # a whole number of steps up to rounding: exactly that
            q = float(round(q))
        m, f = divmod(q, 1.0)
        m = int(m)
        j0, j1 = k - m, k - m - 1
        a = np.where(j0[:, None] >= 0, self._u[rows, np.maximum(j0, 0)], 0.0)
        if f == 0.0:
            return a
        b = np.where(j1[:, None] >= 0, self._u[rows, np.maximum(j1, 0)], 0.0)
        return (1.0 - f) * a + f * b

    def _lagged(self, u: np.ndarray, tau: float) -> np.ndarray:
        """One step of the first-order lag ``1 / (tau s + 1)`` (exact for ``u`` held over the step)."""
        a = 1.0 if tau == 0.0 else -math.expm1(-self.dt / tau)
        self._y = (1.0 - a) * self._y + a * u
        return self._y

    def _signal_noise(self, F: np.ndarray, c: float) -> np.ndarray:
        """``F + c |F| n`` with ``n`` standard normal per axis (nothing drawn when ``c = 0``)."""
        if c == 0.0:
            return F
        return F + c * np.linalg.norm(F, axis=-1, keepdims=True) * self._normal(2)

    # --- the call
    def __call__(self, obs):
        obs = np.asarray(obs, dtype=np.float64)
        single = obs.ndim == 1
        batch = obs[None] if single else obs
        if batch.ndim != 2 or batch.shape[-1] < OBS.LOCAL_SIZE:
            raise ValueError(f"obs must be an operator observation (D,) or a batch (B, D), got shape {obs.shape}")
        B = batch.shape[0]
        if B != self._B:
            self._start(B)
        for b in np.flatnonzero(batch[:, OBS.ELAPSED] == 0.0):  # an episode starts
            self._clear(int(b))
        k = self._k.copy()
        self._k += 1
        if k.max() >= self._u.shape[1]:
            self._u = np.concatenate([self._u, np.zeros_like(self._u)], axis=1)
        e = batch[:, OBS.OWN_POSITION] * self.reach
        v = batch[:, OBS.OWN_VELOCITY] * VEL_SCALE
        F = self._force(k, batch, e, v)
        act = (F / self.max_force).astype(np.float32)
        return act[0] if single else act

    def _force(self, k, obs, e, v) -> np.ndarray:
        raise NotImplementedError


class DelayedPD(HumanModel):
    """The paper's PD human with a reaction delay and a first-order neuromuscular lag (see the
    module doc): ``F = e^{-delay s} / (lag s + 1) (-kd x' - kp e)``, plus ``noise |F| n``."""

    PARAMETERS = {
        "kp": (30.0, False),
        "kd": (15.0, False),
        "delay": (0.2, False),
        "lag": (0.1, False),
        "noise": (0.0, False),
    }
    NOISE = ("noise",)

    def _new_state(self, B: int) -> None:
        self._pd = PDPolicy(reach=self.reach, max_force=self.max_force, kd=self.kd, kp=self.kp)

    def _force(self, k, obs, e, v):
        u = self._pd.force(obs)  # the paper's PD law, on what is seen now
        return self._signal_noise(self._lagged(self._delayed(k, u, self.delay), self.lag), self.noise)


class CrossoverOperator(HumanModel):
    """McRuer's crossover model with Levison's remnant (see the module doc):
    ``F = K_p (T_L s + 1) / (T_I s + 1) e^{-tau_e s}`` on the perceived error and rate, each
    perceived with white noise of variance ``rho`` times its running mean square."""

    PARAMETERS = {
        "K_p": (30.0, False),
        "T_L": (0.5, False),
        "T_I": (0.1, False),
        "tau_e": (0.3, False),
        "rho": (0.01, False),
    }
    NOISE = ("rho",)

    def _new_state(self, B: int) -> None:
        self._ms = np.zeros((B, 2, 2))  # running sums of e^2 and x'^2, per axis

    def _clear_state(self, b: int) -> None:
        self._ms[b] = 0.0

    def _force(self, k, obs, e, v):
        if self.rho > 0.0:
            self._ms[:, 0] += e**2
            self._ms[:, 1] += v**2
            sd = np.sqrt(self.rho * self._ms / (k + 1)[:, None, None])
            n = self._normal(4).reshape(-1, 2, 2)
            e = e + sd[:, 0] * n[:, 0]
            v = v + sd[:, 1] * n[:, 1]
        u = -self.K_p * (e + self.T_L * v)  # K_p (T_L s + 1) on the error -e
        return self._lagged(self._delayed(k, u, self.tau_e), self.T_I)


class ImpedanceOperator(HumanModel):
    """The hand as a mass-spring-damper on a minimum-jerk reference to the target, with
    signal-dependent noise (see the module doc):
    ``F = K (1 + kappa |F_prev|) (r - x) + B (r' - x') - M x''`` and ``F + c |F| n``."""

    PARAMETERS = {
        "M": (0.554, False),
        "B": (6.45, False),
        "K": (135.0, False),
        "T": (1.5, True),
        "c": (0.05, False),
        "kappa": (0.0, False),
    }
    NOISE = ("c",)

    def _new_state(self, B: int) -> None:
        self._e0 = np.full((B, 2), np.nan)
        self._v_prev = np.zeros((B, 2))
        self._F_prev = np.zeros(B)

    def _clear_state(self, b: int) -> None:
        self._e0[b] = np.nan  # set from the episode's first observation
        self._v_prev[b] = 0.0
        self._F_prev[b] = 0.0

    def reference(self, k, e0):
        """The minimum-jerk reference at agent steps ``k`` from the start offset ``e0``:
        ``(r - x_h, r')`` with ``r - x_h = e0 (1 - s(t / T))``, ``t = k dt``."""
        s, ds = minimum_jerk(np.asarray(k, dtype=np.float64) * self.dt / self.T)
        return e0 * (1.0 - s)[..., None], -e0 * (ds / self.T)[..., None]

    def _force(self, k, obs, e, v):
        first = np.isnan(self._e0[:, 0])
        self._e0[first] = e[first]
        r, dr = self.reference(k, self._e0)
        acc = np.where((k > 0)[:, None], (v - self._v_prev) / self.dt, 0.0)
        stiff = self.K * (1.0 + self.kappa * self._F_prev)[:, None]
        F = stiff * (r - e) + self.B * (dr - v) - self.M * acc
        F = self._signal_noise(F, self.c)
        self._v_prev = v
        self._F_prev = np.linalg.norm(np.clip(F, -self.max_force, self.max_force), axis=-1)
        return F


#: The models by registry name: the shipped three, and those that
#: :func:`baselines.policies.registry.register_human_model` adds (it makes each an operator of kind
#: ``"human"`` too; it lives there because the operator registry imports this module).
MODELS = {"delayed_pd": DelayedPD, "crossover": CrossoverOperator, "impedance": ImpedanceOperator}

#: Constructor arguments of every model: a parameter may not be called so.
_RESERVED = ("reach", "max_force", "dt")


def check_model(cls) -> type:
    """``cls`` if it is a human operator model: a :class:`HumanModel` subclass with a ``_force``
    of its own, ``PARAMETERS`` a dict of ``name -> (default, must be > 0)`` (names that are
    identifiers, valid defaults), ``NOISE`` a tuple of some of those names, and built with its
    defaults; else a ValueError naming what is wrong."""
    if not isinstance(cls, type) or not issubclass(cls, HumanModel) or cls is HumanModel:
        raise ValueError(f"cls must be a subclass of HumanModel, got {cls!r}")
    if cls._force is HumanModel._force:
        raise ValueError(f"cls {cls.__name__} must define _force(k, obs, e, v), the force (B, 2) in N")
    params = cls.PARAMETERS
    if not isinstance(params, dict):
        raise ValueError(f"{cls.__name__}.PARAMETERS must be a dict name -> (default, positive), got {params!r}")
    for name, spec in params.items():
        if (
            not isinstance(name, str)
            or not name.isidentifier()
            or name.startswith("_")
            or name in _RESERVED
            or hasattr(HumanModel, name)
        ):
            raise ValueError(
                f"{cls.__name__}.PARAMETERS: {name!r} must be an identifier without a leading '_' that is not "
                f"one of {_RESERVED} nor a HumanModel attribute"
            )
        if not isinstance(spec, tuple) or len(spec) != 2 or not isinstance(spec[1], bool):
            raise ValueError(f"{cls.__name__}.PARAMETERS[{name!r}] must be (default, positive: bool), got {spec!r}")
        try:
            _param(name, spec[0], positive=spec[1])
        except ValueError as exc:
            raise ValueError(f"{cls.__name__}.PARAMETERS default: {exc}") from None
    noise = cls.NOISE
    if not isinstance(noise, tuple) or not all(n in params for n in noise):
        raise ValueError(f"{cls.__name__}.NOISE must be a tuple of names of its PARAMETERS, got {noise!r}")
    cls(reach=1.0, max_force=1.0, dt=1.0)
    return cls


# --- fitted models ------------------------------------------------------------------------------
#: The ``format`` field of a fitted-model file (written by ``consensus-env fit-human``).
FITTED_FORMAT = "consensus_env.human_fit"


def fitted_record(model: str, parameters: dict, **extra) -> dict:
    """The JSON record of a fitted model: its registry name, its parameters (checked by the
    model) and whatever else the fit reports (``extra``)."""
    if model not in MODELS:
        raise ValueError(f"model must be one of {list(MODELS)}, got {model!r}")
    MODELS[model](reach=1.0, max_force=1.0, dt=1.0, **parameters)  # checks them
    return {
        "format": FITTED_FORMAT,
        "model": model,
        "parameters": {k: float(v) for k, v in parameters.items()},
        **extra,
    }


def load_fitted(path) -> tuple[str, dict]:
    """``(model name, parameters)`` of a fitted-model file; ValueError if it is not one."""
    import json
    from pathlib import Path

    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise ValueError(f"path={str(path)!r} is not a readable fitted-model JSON file: {exc}") from None
    if not isinstance(data, dict) or data.get("format") != FITTED_FORMAT:
        raise ValueError(f"path={str(path)!r} is not a fitted-model file (format {FITTED_FORMAT!r})")
    rec = fitted_record(data.get("model"), dict(data.get("parameters") or {}))
    return rec["model"], rec["parameters"]
