"""Directed communication graphs with delays (paper Sec. II-A, Lemma 1, Theorem 1), and the
realistic network models built on them.

Convention (the paper's): ``w_ij > 0`` iff arm ``i`` *receives* from arm ``j``; ``T_ij`` is the
delay of that link, in whole control periods.

Every model is a :class:`Network` (so every API that takes a scenario's network takes it):

* the paper's network: constant delays, every sample delivered, and the paper's *history*
  ``x_oj(t - T_ij) = 0`` while ``t < T_ij`` (``history="zero"``, the default);
* ``history="initial"``: the receiver holds ``x_oj(0)`` until the first sample arrives
  (Theorem 1's final value changes; see :meth:`Network.predicted_consensus`);
* time-varying delays, ``Network(W, Jitter(low, high, process))``: each sample gets its own
  delay in ``[low, high]`` (independent per sample, or a bounded random walk); samples may
  overtake each other;
* packet loss, ``Network(W, T, loss=Bernoulli(p))`` or ``loss=GilbertElliott(...)`` (bursty);
* switching graphs, :class:`SwitchingNetwork`: a cyclic sequence of graphs with dwell times, or
  random switching among a set with a minimum dwell time.

Link semantics shared by every model (the *held sample*).  Each period ``k`` every arm ``j``
sends the pair ``(x_oj(k), x_oj'(k))`` on each of its out-edges that exists at ``k`` (for a
switching network: in the graph active at ``k``), unless the packet is lost; the packet arrives
at period ``k + D`` with ``D`` the edge's delay drawn for that packet.  The receiver keeps the
*newest* sample it has received (the one with the latest send period; an older one arriving
late is discarded) and uses it, value and rate alike, until a newer one arrives: ``x_oj`` and
``x_oj'`` always come from the same sample.  There is no maximum age: after a long loss burst the
receiver keeps holding the last sample it got (held values are stored per edge, so the delay
buffers only need to cover the largest delay).  Before an edge's first sample arrives the
receiver uses the history: 0 (``"zero"``) or ``x_oj(0)`` (``"initial"``); in both cases the
delayed rate ``x_oj'`` is 0 before the first sample (the held initial value is constant).  The
age ``a_ij(k) = k - s`` of the sample in use (sent at period ``s``) is what a constant delay
``T_ij`` is for the paper's network, where ``a_ij(k) = T_ij / dt`` once ``k >= T_ij / dt``.

Randomness (jitter, loss, random switching) comes from a numpy ``Generator`` owned by each
closed-loop copy: with ``seed=None`` (default) it is spawned from the copy's own generator (the
``seed`` of :class:`~consensus_env.simulation.ClosedLoop`, re-spawned from the episode's
generator when an episode restores a snapshot), so episodes and vector worlds see different
realisations and every run is reproducible; with ``seed=<int>`` every copy and every episode sees
the same realisation, continued across snapshots.  Either way a run is a deterministic function
of the scenario and the loop's seed, so the environments' cached warm-up (keyed by the pickled
scenario, which includes every network setting) stays valid.
"""

from __future__ import annotations

import warnings
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np

__all__ = [
    "Network",
    "SwitchingNetwork",
    "Jitter",
    "Bernoulli",
    "GilbertElliott",
    "PAPER_EDGES",
    "HISTORIES",
    "PRESETS",
]

#: The default graph, a documented reconstruction of the paper's Fig. 1 (which is not in the
#: text). 1-based pairs ``(i, j)`` meaning "robot i receives from robot j": a directed ring
#: 1->2->...->6->1 plus 1->5 and 1->6. It gives gamma = (0.4, 0.1, 0.1, 0.1, 0.1, 0.2).
PAPER_EDGES: tuple[tuple[int, int], ...] = ((1, 6), (2, 1), (3, 2), (4, 3), (5, 4), (5, 1), (6, 5), (6, 1))

_DELAY_TOL = 1e-9
#: Longest supported delay (s): each arm keeps max-delay / dt past observer values.
MAX_DELAY = 60.0


#: Smallest control period (s): delays are counted in whole periods of at least this length.
MIN_DT = 1e-6


def _as_matrix(name: str, value, n: int | None = None) -> np.ndarray:
    """A real float array; booleans, complex numbers and non-numbers are refused (never cast)."""
    raw = np.asarray(value, dtype=object) if not isinstance(value, np.ndarray) else value
    kinds = {type(v) for v in np.ravel(raw)} if raw.dtype == object else set()
    if raw.dtype.kind in "bc" or any(issubclass(k, (bool, np.bool_, complex, np.complexfloating)) for k in kinds):
        raise ValueError(f"{name} must be real numbers (not booleans or complex numbers), got {value!r}")
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a numeric array, got {value!r}") from exc
    return arr


#: Delay histories: what the receiver uses before an edge's first sample arrives.
HISTORIES = ("zero", "initial")
#: Jitter processes: a fresh delay for every sample, or a bounded random walk of the delay.
JITTER_PROCESSES = ("iid", "walk")


def _real(name: str, value, lo: float = -np.inf, hi: float = np.inf, *, lo_open=False, hi_open=False) -> float:
    if not isinstance(value, (int, float, np.integer, np.floating)) or isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{name} must be a real number, got {value!r}")
    v = float(value)
    bad = not np.isfinite(v) or v < lo or v > hi or (lo_open and v == lo) or (hi_open and v == hi)
    if bad:
        lb, hb = ("(" if lo_open else "["), (")" if hi_open else "]")
        raise ValueError(f"{name} must be a finite number in {lb}{lo:g}, {hi:g}{hb}, got {value!r}")
    return v


def _whole_periods(name: str, seconds: float, dt: float) -> int:
    steps = round(seconds / dt)
    if abs(steps * dt - seconds) > _DELAY_TOL:
        raise ValueError(
            f"{name}={seconds!r} s must be a whole number of control periods dt={dt} (it is {seconds / dt:.6g} periods)"
        )
    return int(steps)


@dataclass(frozen=True)
class Jitter:
    """Time-varying delays: every sample's delay lies in ``[low, high]`` seconds (whole control
    periods), the same bounds on every edge, an independent realisation per edge.

    ``process="iid"``: each sample draws its delay uniformly from the whole periods in
    ``[low, high]``, independently of every other sample.  ``process="walk"``: each edge's delay
    starts uniform in ``[low, high]`` and moves, every period, by a uniform whole number of
    periods in ``[-step, step]``, reflected at the bounds (clipped if ``step`` exceeds the width).
    In both cases a later sample may arrive before an earlier one; the receiver keeps the newest.
    ``Jitter(T, T)`` is the constant delay ``T`` (same trajectory, bit for bit).
    """

    low: float
    high: float
    process: str = "iid"
    step: int = 1

    def __post_init__(self) -> None:
        low = _real("Jitter low", self.low, 0.0, MAX_DELAY)
        high = _real("Jitter high", self.high, 0.0, MAX_DELAY)
        if high < low:
            raise ValueError(f"Jitter high must be >= low, got low={self.low!r}, high={self.high!r}")
        if self.process not in JITTER_PROCESSES:
            raise ValueError(f"Jitter process must be one of {JITTER_PROCESSES}, got {self.process!r}")
        if not isinstance(self.step, (int, np.integer)) or isinstance(self.step, bool) or self.step < 1:
            raise ValueError(f"Jitter step must be an integer >= 1 (control periods), got {self.step!r}")
        object.__setattr__(self, "low", low)
        object.__setattr__(self, "high", high)
        object.__setattr__(self, "step", int(self.step))

    def bounds(self, dt: float) -> tuple[int, int]:
        """``(low, high)`` in whole control periods of ``dt``."""
        return _whole_periods("Jitter low", self.low, dt), _whole_periods("Jitter high", self.high, dt)


@dataclass(frozen=True)
class Bernoulli:
    """Packet loss: every packet on every edge is lost independently with probability ``p``."""

    p: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "p", _real("Bernoulli p", self.p, 0.0, 1.0, hi_open=True))

    @property
    def mean_loss(self) -> float:
        """Long-run fraction of lost packets."""
        return self.p


@dataclass(frozen=True)
class GilbertElliott:
    """Bursty packet loss: each edge is a two-state Markov chain, good or bad, moving good -> bad
    with probability ``p_gb`` and bad -> good with ``p_bg`` once per period; a packet sent in the
    good (bad) state is lost with probability ``loss_good`` (``loss_bad``).  Each edge starts in
    its stationary distribution, ``P(bad) = p_gb / (p_gb + p_bg)``; bad spells last
    ``1 / p_bg`` periods on average."""

    p_gb: float
    p_bg: float
    loss_good: float = 0.0
    loss_bad: float = 1.0

    def __post_init__(self) -> None:
        for name, lo_open in (("p_gb", False), ("p_bg", True)):
            object.__setattr__(
                self, name, _real(f"GilbertElliott {name}", getattr(self, name), 0.0, 1.0, lo_open=lo_open)
            )
        object.__setattr__(self, "loss_good", _real("GilbertElliott loss_good", self.loss_good, 0.0, 1.0, hi_open=True))
        object.__setattr__(self, "loss_bad", _real("GilbertElliott loss_bad", self.loss_bad, 0.0, 1.0))

    @property
    def p_bad(self) -> float:
        """Stationary probability of the bad state."""
        return self.p_gb / (self.p_gb + self.p_bg)

    @property
    def mean_loss(self) -> float:
        """Long-run fraction of lost packets."""
        return (1.0 - self.p_bad) * self.loss_good + self.p_bad * self.loss_bad


LOSS_MODELS = (Bernoulli, GilbertElliott)


def _graph(W_in, T_in, dt: float, name: str = "weights", n: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Validated ``(W, delay steps)`` of one graph (no spanning-tree check)."""
    W = _as_matrix(name, W_in)
    if W.ndim != 2 or W.shape[0] != W.shape[1] or W.shape[0] == 0:
        raise ValueError(f"{name} must be a non-empty square (n, n) array, got shape {W.shape}")
    if n is not None and W.shape[0] != n:
        raise ValueError(f"{name} must be ({n}, {n}) like the other graphs, got shape {W.shape}")
    if not np.all(np.isfinite(W)):
        raise ValueError(f"{name} must be finite, got {W.tolist()}")
    if np.any(W < 0):
        bad = tuple(int(v) for v in np.argwhere(W < 0)[0])
        raise ValueError(f"{name} must be non-negative, got w[{bad[0]},{bad[1]}]={W[bad]}")
    with np.errstate(over="ignore"):
        degrees = W.sum(axis=1)
    if not np.all(np.isfinite(degrees)):
        raise ValueError(f"{name} are too large: a row sum (an arm's degree) overflows, max weight {W.max()!r}")
    if np.any(np.diag(W) != 0):
        i = int(np.flatnonzero(np.diag(W))[0])
        raise ValueError(f"{name} must have a zero diagonal (w_ii = 0), got w[{i},{i}]={W[i, i]}")
    n = W.shape[0]
    T = _as_matrix("delays", T_in)
    if T.ndim == 0:
        T = np.full((n, n), float(T))
    if T.shape != (n, n):
        raise ValueError(f"delays must be a scalar or an ({n}, {n}) array, got shape {T.shape}")
    if not np.all(np.isfinite(T)):
        raise ValueError(f"delays must be finite, got {T.tolist()}")
    if np.any(T < 0):
        raise ValueError(f"delays must be non-negative, got min {T.min()}")
    if np.any((W > 0) & (T > MAX_DELAY)):
        raise ValueError(
            f"delays must be at most {MAX_DELAY:g} s (the delay buffers grow with the delay), got {T[W > 0].max()!r} s"
        )
    T = np.where(W > 0, T, 0.0)
    steps = np.rint(T / dt)
    off = np.abs(steps * dt - T)
    if np.any(off > _DELAY_TOL):
        i, j = (int(v) for v in np.argwhere(off > _DELAY_TOL)[0])
        raise ValueError(
            f"delays must be whole numbers of control periods dt={dt}: T[{i},{j}]={T[i, j]!r} s "
            f"is {T[i, j] / dt:.6g} periods"
        )
    return W, steps.astype(np.int64)


def _check_dt(dt) -> float:
    if (
        not isinstance(dt, (int, float, np.floating, np.integer))
        or isinstance(dt, bool)
        or not np.isfinite(dt)
        or dt < MIN_DT
    ):
        raise ValueError(f"dt must be a finite number of seconds >= {MIN_DT:g}, got {dt!r}")
    return float(dt)


def _check_options(history, loss, seed) -> None:
    if history not in HISTORIES:
        raise ValueError(f"history must be one of {HISTORIES}, got {history!r}")
    if loss is not None and not isinstance(loss, LOSS_MODELS):
        raise ValueError(f"loss must be None, a Bernoulli or a GilbertElliott, got {loss!r}")
    if seed is not None and (not isinstance(seed, (int, np.integer)) or isinstance(seed, bool) or seed < 0):
        raise ValueError(f"seed must be None or a non-negative integer, got {seed!r}")


def _spanning(W: np.ndarray) -> bool:
    """Whether the digraph of ``W > 0`` (i receives from j) has a directed spanning tree."""
    n = W.shape[0]
    R = (W > 0).T | np.eye(n, dtype=bool)
    for _ in range(int(np.ceil(np.log2(max(n, 2)))) + 1):
        R = R | ((R.astype(np.int64) @ R.astype(np.int64)) > 0)
    return bool(R.all(axis=1).any())


class Network:
    """A weighted directed graph with per-edge communication delays, optionally time-varying
    (:class:`Jitter`), lossy (:class:`Bernoulli`, :class:`GilbertElliott`) and with either delay
    history (see the module docstring for the link semantics).

    Parameters
    ----------
    weights:
        ``(n, n)`` array; ``w_ij > 0`` iff arm ``i`` receives from arm ``j``; zero diagonal.
    delays:
        Scalar (applied to every edge) or ``(n, n)`` array of delays in seconds, or a
        :class:`Jitter` (time-varying delays).  Entries where ``w_ij = 0`` are ignored.  Each
        delay must be a whole number of control periods ``dt`` (within 1e-9 s).
    dt:
        The control period in seconds the delays are counted in (paper: 5 ms).
    history:
        ``"zero"`` (the paper's: ``x_oj(t - T_ij) = 0`` before the first sample arrives) or
        ``"initial"`` (hold ``x_oj(0)``).  The delayed rate is 0 before the first sample either way.
    loss:
        None (every packet arrives), :class:`Bernoulli` or :class:`GilbertElliott`.
    seed:
        None (the realisation of jitter and loss comes from each closed-loop copy's generator)
        or a non-negative integer (one realisation for every copy and episode).

    What the theory gives (see :meth:`predicted_consensus`): ``gamma`` is always Lemma 1's
    vector of the fixed graph; ``delay_scale`` and ``predicted_consensus`` are Theorem 1's
    (with the history's correction) for constant lossless delays and raise ValueError for
    jittered or lossy ones, which have no closed form; :meth:`mean_age_consensus` is the
    heuristic that puts the mean age of the samples in use in place of ``T``.

    Raises
    ------
    ValueError
        if the weights are not square, negative, non-finite, have a non-zero diagonal, the delays
        are negative, non-finite, of the wrong shape or not whole control periods, the graph has
        no directed spanning tree, or an option is not one of the above.
    """

    def __init__(
        self, weights, delays=0.0, *, dt: float = 0.005, history: str = "zero", loss=None, seed: int | None = None
    ):
        dt = _check_dt(dt)
        _check_options(history, loss, seed)
        jitter = delays if isinstance(delays, Jitter) else None
        W, steps = _graph(weights, 0.0 if jitter is not None else delays, dt)
        if jitter is not None:
            lo, hi = jitter.bounds(dt)
            steps = np.where(W > 0, hi, 0).astype(np.int64)
            self._T = np.where(W > 0, 0.5 * (lo + hi) * dt, 0.0)
        else:
            self._T = steps * dt
        self._W = W
        self._steps = steps
        self._dt = dt
        self._history, self._jitter, self._loss, self._seed = (
            history,
            jitter,
            loss,
            (None if seed is None else int(seed)),
        )
        self._members: tuple[tuple[np.ndarray, np.ndarray], ...] = ((W, steps),)
        self._W.setflags(write=False)
        self._T.setflags(write=False)
        self._steps.setflags(write=False)
        root = self._find_root()
        if root is None:
            raise ValueError("the graph has no directed spanning tree: no arm's information reaches every other arm")
        self._gamma = self._left_eigenvector()

    # --- the model -------------------------------------------------------------------------------
    @property
    def history(self) -> str:
        """What the receiver uses before an edge's first sample: ``"zero"`` or ``"initial"``."""
        return self._history

    @property
    def jitter(self) -> Jitter | None:
        """The time-varying delay model, or None for constant delays."""
        return self._jitter

    @property
    def loss(self):
        """The packet-loss model, or None."""
        return self._loss

    @property
    def seed(self) -> int | None:
        """The realisation's seed, or None (each closed-loop copy's generator)."""
        return self._seed

    @property
    def switching(self) -> bool:
        """Whether the graph switches (a :class:`SwitchingNetwork`)."""
        return False

    @property
    def is_paper(self) -> bool:
        """The paper's model: constant delays, no loss, zero history, a fixed graph (the
        controller then runs its original delay line)."""
        return self._history == "zero" and self._jitter is None and self._loss is None and not self.switching

    @property
    def is_random(self) -> bool:
        """Whether the link process draws random numbers (jitter, loss or random switching)."""
        return self._jitter is not None or self._loss is not None

    @property
    def members(self) -> tuple:
        """The graphs the network switches among as ``(weights, delay steps)`` pairs (one for a
        fixed graph)."""
        return self._members

    @property
    def max_delay_steps(self) -> int:
        """The largest delay any sample can have, in control periods (the delay buffers' size - 1)."""
        return int(max(int(s.max()) for _, s in self._members))

    # --- structure -------------------------------------------------------------------------
    @property
    def n(self) -> int:
        """Number of arms."""
        return self._W.shape[0]

    @property
    def dt(self) -> float:
        """Control period the delays are expressed in (s)."""
        return self._dt

    @property
    def weights(self) -> np.ndarray:
        """Weighted adjacency matrix ``W`` (read-only)."""
        return self._W

    @property
    def delays(self) -> np.ndarray:
        """Delay matrix ``T`` in seconds (zero where there is no edge; read-only).  For a
        :class:`Jitter` network the middle of the jitter range (the mean delay of a sample); for a
        switching network the largest delay of the edge over its graphs."""
        return self._T

    @property
    def delay_steps(self) -> np.ndarray:
        """Delays in whole control periods (read-only int array).  For a :class:`Jitter` or
        switching network the largest delay a sample on the edge can have."""
        return self._steps

    @property
    def laplacian(self) -> np.ndarray:
        """Laplacian ``L_w = D_w - W``."""
        return np.diag(self._W.sum(axis=1)) - self._W

    @property
    def edges(self) -> list[tuple[int, int]]:
        """0-based ``(i, j)`` pairs with ``w_ij > 0`` (arm i receives from arm j), row-major."""
        return [(int(i), int(j)) for i, j in np.argwhere(self._W > 0)]

    @property
    def roots(self) -> np.ndarray:
        """Arms that act as a root of the graph (``gamma_i > 0``, Lemma 1 item 3)."""
        reach = self._reachability()
        return np.flatnonzero(reach.all(axis=1))

    def _reachability(self) -> np.ndarray:
        """``R[r, i]`` is True iff information from arm ``r`` reaches arm ``i``."""
        n = self.n
        A = (self._W > 0).T | np.eye(n, dtype=bool)  # A[j, i]: j -> i in one hop
        R = A.copy()
        for _ in range(int(np.ceil(np.log2(max(n, 2)))) + 1):
            R = R | ((R.astype(np.int64) @ R.astype(np.int64)) > 0)
        return R

    def _find_root(self) -> int | None:
        roots = np.flatnonzero(self._reachability().all(axis=1))
        return int(roots[0]) if roots.size else None

    def _left_eigenvector(self) -> np.ndarray:
        # gamma^T L = 0, sum(gamma) = 1: solve the augmented least-squares system.  gamma does not
        # depend on the scale of the weights, so solve with W / max(W) (well conditioned).
        scale = float(self._W.max()) if self._W.max() > 0 else 1.0
        W = self._W / scale
        L = np.diag(W.sum(axis=1)) - W
        A = np.vstack([L.T, np.ones((1, self.n))])
        b = np.zeros(self.n + 1)
        b[-1] = 1.0
        gamma, *_ = np.linalg.lstsq(A, b, rcond=None)
        gamma[np.abs(gamma) < 1e-12] = 0.0
        gamma.setflags(write=False)
        return gamma

    # --- Lemma 1 / Theorem 1 -----------------------------------------------------------------
    @property
    def gamma(self) -> np.ndarray:
        """Non-negative left eigenvector of ``L_w`` for eigenvalue 0, summing to 1 (Lemma 1)."""
        return self._gamma

    def _constant_only(self, what: str) -> None:
        if self.switching:
            raise ValueError(
                f"{what} is not defined for a switching network: gamma changes at every switch, so the "
                f"invariant behind Theorem 1 is not conserved and no closed form is known"
            )
        if self._jitter is not None or self._loss is not None:
            raise ValueError(
                f"{what} is Theorem 1's and needs constant, lossless delays; this network has "
                f"{'jitter' if self._jitter is not None else 'loss'}: use mean_age_consensus(xo0) "
                f"(Theorem 1 with the mean age of the samples in use, a heuristic)"
            )

    @property
    def delay_scale(self) -> float:
        """Theorem 1's factor ``1 / (1 + sum_k sum_l gamma_k w_kl T_kl)`` (either history).

        Raises ValueError for jittered, lossy and switching networks (no closed form)."""
        self._constant_only("delay_scale")
        return 1.0 / (1.0 + float(np.sum(self._gamma[:, None] * self._W * self._T)))

    def predicted_consensus(self, xo0) -> np.ndarray:
        """The final consensus value for ``alpha > 0`` and no external input (Theorem 1).

        History ``"zero"`` (the paper's):
        ``x_i -> [1 / (1 + sum_k sum_l gamma_k w_kl T_kl)] sum_k gamma_k x_ok(0)``.

        History ``"initial"`` (``x_ol(0)`` held on edge ``(k, l)`` until ``t = T_kl``):
        ``x_i -> [sum_k gamma_k x_ok(0) + sum_k sum_l gamma_k w_kl T_kl x_ol(0)]
        / (1 + sum_k sum_l gamma_k w_kl T_kl)``.

        Derivation (both histories).  With ``alpha > 0`` and no input the consensus dynamics is
        ``x_ok' = -sum_l w_kl [x_ok - y_kl] + s*_ok`` with ``y_kl(t) = x_ol(t - T_kl)`` for
        ``t >= T_kl`` and ``y_kl(t) = h_kl`` (the history: 0, or ``x_ol(0)``) before.  Integrate
        from 0 to ``t`` and sum with the weights ``gamma_k``; since ``gamma^T L_w = 0``,
        ``sum_k gamma_k sum_l w_kl x_ok = sum_k sum_l gamma_k w_kl x_ol``, so the coupling terms
        become ``sum_kl gamma_k w_kl int_0^t [x_ol(r) - y_kl(r)] dr
        = sum_kl gamma_k w_kl [int_{t-T_kl}^t x_ol(r) dr - T_kl h_kl]`` (for ``t >= T_kl``).  Hence

            I(t) = sum_k gamma_k [x_ok(t) + sum_l w_kl int_{t-T_kl}^t x_ol(r) dr]
                 = I(0) + sum_k gamma_k int_0^t s*_ok,
            I(0) = sum_k gamma_k x_ok(0) + sum_kl gamma_k w_kl T_kl h_kl,

        where ``I(0)`` is the value of ``I`` with ``x_ol(r) = h_kl`` on ``[-T_kl, 0)``: the held
        initial value contributes ``T_kl x_ol(0)`` over ``[0, T_kl)``, the zero history nothing.
        With ``alpha > 0`` the proof of Theorem 1 gives ``x_o' -> 0``, consensus ``x_ok -> c`` and
        ``v_k = -e_k - alpha int s*_ok -> 0``, so ``int_0^inf s*_ok = 0`` and
        ``I(inf) = c (1 + sum_kl gamma_k w_kl T_kl) = I(0)``: the formulas above.

        Raises ValueError for jittered, lossy and switching networks (no closed form; see
        :meth:`mean_age_consensus`).
        """
        self._constant_only("predicted_consensus")
        xo0 = self._check_xo0(xo0)
        return self._theorem1(xo0, self._T)

    def _check_xo0(self, xo0) -> np.ndarray:
        xo0 = np.asarray(xo0, dtype=float)
        if xo0.ndim != 2 or xo0.shape[0] != self.n:
            raise ValueError(f"xo0 must have shape ({self.n}, m), got {xo0.shape}")
        return xo0

    def _theorem1(self, xo0: np.ndarray, T: np.ndarray) -> np.ndarray:
        gWT = self._gamma[:, None] * self._W * T
        scale = 1.0 / (1.0 + float(np.sum(gWT)))
        if self._history == "zero":
            return scale * (self._gamma @ xo0)
        return scale * (self._gamma @ xo0 + gWT.sum(axis=0) @ xo0)

    def mean_ages(self, periods: int = 20000, seed: int = 0) -> np.ndarray:
        """Mean age (control periods) of the sample in use on each edge, ``(n, n)`` (0 where there
        is no edge), estimated by running the link process alone for ``periods`` periods with a
        generator seeded by ``seed`` (the first ``max_delay_steps + 1`` periods, before every edge
        can have a sample, are left out; periods without any sample yet are not counted).
        For constant lossless delays this is ``delay_steps`` exactly."""
        from .links import mean_ages

        return mean_ages(self, periods, seed)

    def first_arrivals(self, runs: int = 200, seed: int = 0) -> np.ndarray:
        """Mean period at which each edge's first sample arrives (``(n, n)``, 0 where there is no
        edge), over ``runs`` seeded starts of the link process alone.  For constant lossless
        delays this is ``delay_steps`` exactly."""
        from .links import first_arrivals

        return first_arrivals(self, runs, seed)

    def mean_age_consensus(
        self, xo0, ages=None, first=None, *, periods: int = 20000, runs: int = 200, seed: int = 0
    ) -> np.ndarray:
        """Theorem 1's invariant with time-varying ages: a heuristic final value for ``alpha > 0``.

        ``ages`` (``(n, n)``, periods; default :meth:`mean_ages`) is the mean age ``A_kl`` of the
        samples in use, ``first`` (default :meth:`first_arrivals`) the mean period ``F_kl`` of an
        edge's first sample.  The derivation of :meth:`predicted_consensus` goes through with
        ``y_kl(r) = x_ol(r - a_kl(r))``: the coupling integral is
        ``int_0^F h_kl + int_F^t [x_ol(r) - x_ol(r - a_kl(r))] dr`` in place of
        ``T_kl h_kl + int ...``, and ``int_F^inf [x_ol(r) - x_ol(r - a_kl(r))] dr`` is close to
        ``A_kl (c - x_ol(0))`` when the age varies fast compared with ``x_o`` (it is exact for a
        constant age).  With ``A``, ``F`` in seconds this gives

            c (1 + sum_kl gamma_k w_kl A_kl) = sum_k gamma_k x_ok(0)
                + sum_kl gamma_k w_kl (A_kl - F_kl) x_ol(0)      (history "zero"),
            c (1 + sum_kl gamma_k w_kl A_kl) = sum_k gamma_k x_ok(0)
                + sum_kl gamma_k w_kl A_kl x_ol(0)               (history "initial"),

        which is Theorem 1 (:meth:`predicted_consensus`) when ``A = F = T``.  Not a theorem: the
        approximation, and the randomness of ``F`` in one run, leave an error (measured in
        ``docs/networks.md``).  Raises ValueError for a switching network."""
        if self.switching:
            self._constant_only("mean_age_consensus")
        xo0 = self._check_xo0(xo0)
        arrays: list[np.ndarray | None] = []
        for name, value, make in (
            ("ages", ages, lambda: self.mean_ages(periods, seed)),
            ("first", first, lambda: self.first_arrivals(runs, seed)),
        ):
            if name == "first" and self._history == "initial":
                arrays.append(None)
                continue
            a = make() if value is None else np.asarray(value, dtype=float)
            if a.shape != (self.n, self.n) or not np.all(np.isfinite(a)) or np.any(a < 0):
                raise ValueError(f"{name} must be a finite non-negative ({self.n}, {self.n}) array, got {value!r}")
            arrays.append(np.where(self._W > 0, a * self._dt, 0.0))
        A, F = arrays
        gWA = self._gamma[:, None] * self._W * A
        rhs = self._gamma @ xo0
        if self._history == "zero":
            rhs = rhs + (gWA - self._gamma[:, None] * self._W * F).sum(axis=0) @ xo0
        else:
            rhs = rhs + gWA.sum(axis=0) @ xo0
        return rhs / (1.0 + float(np.sum(gWA)))

    # --- builders ------------------------------------------------------------------------------
    @classmethod
    def from_edges(
        cls, n: int, edges: Iterable[Sequence], weight: float = 0.5, delay: float = 0.5, *, dt: float = 0.005, **options
    ) -> Network:
        """Build from 0-based ``(i, j)`` pairs (arm i receives from arm j), or ``(i, j, w)`` or
        ``(i, j, w, T)`` tuples overriding the default weight and delay of that edge.
        ``options`` (``history``, ``loss``, ``seed``) go to :class:`Network`; ``delay`` may be a
        :class:`Jitter` (then no edge may carry its own delay)."""
        n = _check_n(n)
        W = np.zeros((n, n))
        T = np.zeros((n, n))
        jitter = delay if isinstance(delay, Jitter) else None
        for e in edges:
            e = tuple(e)
            if len(e) not in (2, 3, 4):
                raise ValueError(f"edge must be (i, j), (i, j, w) or (i, j, w, T), got {e!r}")
            i, j = e[0], e[1]
            if not all(isinstance(v, (int, np.integer)) and 0 <= v < n for v in (i, j)):
                raise ValueError(f"edge endpoints must be integers in [0, {n}), got {e!r}")
            if jitter is not None and len(e) > 3:
                raise ValueError(f"edge {e!r} gives its own delay but delay={jitter!r} is a Jitter")
            W[i, j] = e[2] if len(e) > 2 else weight
            T[i, j] = e[3] if len(e) > 3 else (0.0 if jitter is not None else delay)
        return cls(W, jitter if jitter is not None else T, dt=dt, **options)

    @classmethod
    def paper(cls, *, dt: float = 0.005, delay=0.5, **options) -> Network:
        """The default six-arm graph (reconstruction of Fig. 1; see :data:`PAPER_EDGES`),
        every weight 0.5 and every delay 0.5 s as in Sec. V-A.  ``delay`` (seconds or a
        :class:`Jitter`) and ``options`` (``history``, ``loss``, ``seed``) give its variants."""
        return cls.from_edges(6, [(i - 1, j - 1) for i, j in PAPER_EDGES], 0.5, delay, dt=dt, **options)

    @classmethod
    def preset(cls, name: str) -> Network:
        """A named network of :data:`PRESETS` (all on the paper's six-arm graph, w = 0.5)."""
        if name not in PRESETS:
            raise ValueError(f"unknown network preset {name!r}; choose from {list(PRESETS)}")
        return PRESETS[name][0]()

    @classmethod
    def ring(cls, n: int, weight: float = 0.5, delay=0.5, *, dt: float = 0.005, **options) -> Network:
        """Directed ring: arm i receives from arm i-1 (mod n).  ``options`` as for :meth:`from_edges`."""
        n = _check_n(n, minimum=2)
        return cls.from_edges(n, [(i, (i - 1) % n) for i in range(n)], weight, delay, dt=dt, **options)

    @classmethod
    def chain(cls, n: int, weight: float = 0.5, delay=0.5, *, dt: float = 0.005, **options) -> Network:
        """Directed chain rooted at arm 0: arm i receives from arm i-1.  ``options`` as for
        :meth:`from_edges`."""
        n = _check_n(n)
        return cls.from_edges(n, [(i, i - 1) for i in range(1, n)], weight, delay, dt=dt, **options)

    @classmethod
    def star(cls, n: int, weight: float = 0.5, delay=0.5, *, hub: int = 0, dt: float = 0.005, **options) -> Network:
        """Star: every arm receives from the hub.  ``options`` as for :meth:`from_edges`."""
        n = _check_n(n)
        if not isinstance(hub, (int, np.integer)) or not 0 <= hub < n:
            raise ValueError(f"hub must be an arm index in [0, {n}), got {hub!r}")
        return cls.from_edges(n, [(i, hub) for i in range(n) if i != hub], weight, delay, dt=dt, **options)

    @classmethod
    def complete(cls, n: int, weight: float = 0.5, delay=0.5, *, dt: float = 0.005, **options) -> Network:
        """Complete digraph: every arm receives from every other arm.  ``options`` as for
        :meth:`from_edges`."""
        n = _check_n(n)
        return cls.from_edges(
            n, [(i, j) for i in range(n) for j in range(n) if i != j], weight, delay, dt=dt, **options
        )

    @classmethod
    def random(
        cls,
        n: int,
        seed,
        *,
        p: float = 0.3,
        weight_range=(0.2, 1.0),
        delay_steps_range=(0, 100),
        dt: float = 0.005,
        **options,
    ) -> Network:
        """Seeded random digraph that contains a directed spanning tree.

        A random spanning tree (random root, each other arm receiving from an earlier arm in a
        random order) is drawn first, then every other ordered pair is added with probability
        ``p``.  Weights are uniform in ``weight_range``; delays uniform whole periods in
        ``delay_steps_range`` (inclusive).  ``options`` (``history``, ``loss``) go to
        :class:`Network`; ``seed`` here is the graph's (for a link seed, rebuild:
        ``Network(net.weights, net.delays, seed=...)``).
        """
        n = _check_n(n)
        if not 0.0 <= p <= 1.0:
            raise ValueError(f"p must lie in [0, 1], got {p!r}")
        lo, hi = weight_range
        if not (0 < lo <= hi and np.isfinite(hi)):
            raise ValueError(f"weight_range must satisfy 0 < low <= high < inf, got {weight_range!r}")
        dlo, dhi = delay_steps_range
        if not (0 <= dlo <= dhi):
            raise ValueError(f"delay_steps_range must satisfy 0 <= low <= high, got {delay_steps_range!r}")
        rng = np.random.default_rng(seed)
        order = rng.permutation(n)
        A = np.zeros((n, n), dtype=bool)
        for k in range(1, n):
            A[order[k], order[rng.integers(0, k)]] = True
        extra = rng.random((n, n)) < p
        np.fill_diagonal(extra, False)
        A |= extra
        W = np.where(A, rng.uniform(lo, hi, (n, n)), 0.0)
        T = np.where(A, rng.integers(dlo, dhi + 1, (n, n)) * dt, 0.0)
        return cls(W, T, dt=dt, **options)

    # --- misc ----------------------------------------------------------------------------------
    def __repr__(self) -> str:
        extra = "".join(
            f", {k}={v!r}"
            for k, v in (
                ("history", self._history),
                ("jitter", self._jitter),
                ("loss", self._loss),
                ("seed", self._seed),
            )
            if v is not None and not (k == "history" and v == "zero")
        )
        return f"Network(n={self.n}, edges={len(self.edges)}, max_delay={self.max_delay_steps * self._dt:g} s{extra})"

    def _options(self) -> dict:
        return dict(history=self._history, loss=self._loss, seed=self._seed)

    def _key(self) -> tuple:
        """Every setting that defines the model (equality, hashing)."""
        members = tuple((W.tobytes(), W.shape, s.tobytes()) for W, s in self._members)
        return (type(self).__name__, self._dt, members, self._jitter, self._history, self._loss, self._seed)

    def __eq__(self, other) -> bool:
        if not isinstance(other, Network):
            return NotImplemented
        return self._key() == other._key()

    def __hash__(self) -> int:
        return hash(self._key())

    def __reduce__(self):
        delays = self._jitter if self._jitter is not None else self._T.copy()
        return (_rebuild_network, (self._W.copy(), delays, self._dt, self._options()))


def _rebuild_network(W, T, dt, options=None):
    return Network(W, T, dt=dt, **(options or {}))


class SwitchingNetwork(Network):
    """A graph that switches among ``graphs``, each with its own weights and constant delays.

    Parameters
    ----------
    graphs:
        Two or more graphs, each a :class:`Network` with constant lossless delays (its weights
        and delays are used), a ``(weights, delays)`` pair or a weights array (no delay).  A
        member need not have a directed spanning tree; their union must.
    dwell:
        ``order="sequence"``: seconds (whole control periods) each graph stays active, one number
        for all or one per graph; the sequence repeats cyclically, starting with ``graphs[0]`` at
        ``t = 0``.  ``order="random"``: the minimum dwell time.
    order:
        ``"sequence"`` or ``"random"``: switching in rounds, each visiting every graph once in a
        random order, each stay a uniform whole number of periods in ``[dwell, max_dwell]`` (a
        graph that ends one round and begins the next stays for both draws).
    max_dwell:
        ``order="random"`` only: the longest stay (default ``dwell``).
    window:
        None, or an interval length (s) for which the union of the graphs active over every
        interval of that length must have a directed spanning tree; if it does not, a
        ``UserWarning`` says so: uniform joint connectivity then fails at that length, and the
        consensus results for switching graphs (which assume it) promise nothing.  See
        :attr:`joint_window` for the shortest length that works.
    dt, history, loss, seed:
        As for :class:`Network`.

    Link semantics: a sample is sent on an edge only while the edge is in the active graph, with
    that graph's delay; the receiver keeps the newest sample it has across switches, and weighs it
    with the weight of the graph active when it is used (0 while the edge is absent).

    What the theory gives: ``weights`` is the time-averaged graph (by dwell share; equal shares
    for ``"random"``), ``gamma`` Lemma 1's vector of that averaged graph (a description, not a
    prediction), ``delays`` each edge's largest delay; ``delay_scale``, ``predicted_consensus``
    and ``mean_age_consensus`` raise ValueError: with switching, gamma changes at every switch,
    the invariant behind Theorem 1 is not conserved and no closed form for ``alpha > 0`` is
    known.  For ``alpha = 0`` consensus is expected when the graphs are uniformly jointly
    connected (every interval of :attr:`joint_window` has a spanning-tree union); the paper's
    Theorem 1 itself covers only a fixed graph.
    """

    ORDERS = ("sequence", "random")

    def __init__(
        self,
        graphs,
        dwell,
        *,
        order: str = "sequence",
        max_dwell=None,
        window=None,
        dt: float = 0.005,
        history: str = "zero",
        loss=None,
        seed: int | None = None,
    ):
        dt = _check_dt(dt)
        _check_options(history, loss, seed)
        if order not in self.ORDERS:
            raise ValueError(f"order must be one of {self.ORDERS}, got {order!r}")
        try:
            graphs = list(graphs)
        except TypeError:
            raise ValueError(f"graphs must be a sequence of graphs, got {graphs!r}") from None
        if len(graphs) < 2:
            raise ValueError(f"graphs must hold at least two graphs, got {len(graphs)}")
        members, n = [], None
        Tg: np.ndarray | float  # a graph's delays: a matrix, or one delay for every edge
        for g, item in enumerate(graphs):
            if isinstance(item, Network):
                if item.switching or item.jitter is not None or item.loss is not None:
                    raise ValueError(
                        f"graphs[{g}] must be a fixed graph with constant lossless delays (the "
                        f"switching network's history, loss and seed apply to it), got {item!r}"
                    )
                if abs(item.dt - dt) > 1e-12:
                    raise ValueError(f"graphs[{g}].dt={item.dt} differs from dt={dt}")
                Wg, Tg = item.weights, item.delays
            elif isinstance(item, tuple) and len(item) == 2:
                Wg, Tg = item
            else:
                Wg, Tg = item, 0.0
            W, steps = _graph(Wg, Tg, dt, name=f"graphs[{g}] weights", n=n)
            n = W.shape[0]
            W.setflags(write=False)
            steps.setflags(write=False)
            members.append((W, steps))
        G = len(members)
        if order == "sequence":
            if max_dwell is not None:
                raise ValueError(f"max_dwell is for order='random' only, got {max_dwell!r}")
            d = list(dwell) if isinstance(dwell, (list, tuple, np.ndarray)) else [dwell] * G
            if len(d) != G:
                raise ValueError(f"dwell must be one number or {G} numbers (one per graph), got {dwell!r}")
            dw = tuple(_whole_periods(f"dwell[{g}]", _real(f"dwell[{g}]", v, dt, np.inf), dt) for g, v in enumerate(d))
        else:
            lo = _whole_periods("dwell", _real("dwell", dwell, dt, np.inf), dt)
            hi = lo if max_dwell is None else _whole_periods("max_dwell", _real("max_dwell", max_dwell, dt, np.inf), dt)
            if hi < lo:
                raise ValueError(f"max_dwell must be >= dwell, got dwell={dwell!r}, max_dwell={max_dwell!r}")
            dw = (lo, hi)
        self._dt, self._order, self._dwell = dt, order, dw
        self._history, self._jitter, self._loss = history, None, loss
        self._seed = None if seed is None else int(seed)
        self._members = tuple(members)
        union = np.any([W > 0 for W, _ in members], axis=0)
        if not _spanning(union.astype(float)):
            raise ValueError(
                "the union of the graphs has no directed spanning tree: some arm never hears, even "
                "indirectly, from any arm every other arm hears from; no consensus is possible"
            )
        share = np.array(dw, dtype=float) / sum(dw) if order == "sequence" else np.full(G, 1.0 / G)
        self._W = np.einsum("g,gij->ij", share, np.array([W for W, _ in members]))
        self._steps = np.max([np.where(W > 0, s, 0) for W, s in members], axis=0).astype(np.int64)
        self._T = self._steps * dt
        for a in (self._W, self._T, self._steps):
            a.setflags(write=False)
        self._gamma = self._left_eigenvector()
        self._joint = self._joint_window()
        self._window = None
        if window is not None:
            window = _real("window", window, dt, np.inf)
            self._window = window
            if window < self._joint * dt - _DELAY_TOL:
                warnings.warn(
                    f"the union of the graphs active over some interval of length window={window:g} s has no "
                    f"directed spanning tree (every interval of {self._joint * dt:g} s has one): the graphs are "
                    f"not uniformly jointly connected at this length, and no consensus result for switching graphs "
                    f"applies",
                    UserWarning,
                    stacklevel=2,
                )

    # --- the model -----------------------------------------------------------------------------------
    @property
    def switching(self) -> bool:
        return True

    @property
    def is_random(self) -> bool:
        return self._loss is not None or self._order == "random"

    @property
    def order(self) -> str:
        """``"sequence"`` or ``"random"``."""
        return self._order

    @property
    def dwell_steps(self) -> tuple:
        """``"sequence"``: each graph's dwell in control periods; ``"random"``: ``(min, max)``."""
        return self._dwell

    @property
    def window(self) -> float | None:
        """The interval length (s) validated at construction, or None."""
        return self._window

    @property
    def joint_window(self) -> float:
        """An interval length (s) such that the union of the graphs active over every interval of
        that length has a directed spanning tree.  ``"sequence"``: the shortest such length
        (checked from every switching instant of a cycle, where the active set is smallest);
        ``"random"``: ``2 G max_dwell``, which always contains a whole round (every graph)."""
        return self._joint * self._dt

    def _joint_window(self) -> int:
        G = len(self._members)
        if self._order == "random":
            return 2 * G * self._dwell[1]
        worst = 0
        for start in range(G):
            union = np.zeros_like(self._members[0][0], dtype=bool)
            need = 0
            for m in range(G):
                g = (start + m) % G
                union = union | (self._members[g][0] > 0)
                if _spanning(union.astype(float)):
                    need += 1  # the window must reach one period into graph g
                    break
                need += self._dwell[g]
            worst = max(worst, need)
        return worst

    def __repr__(self) -> str:
        return (
            f"SwitchingNetwork(n={self.n}, graphs={len(self._members)}, order={self._order!r}, "
            f"dwell_steps={self._dwell}, history={self._history!r}, loss={self._loss!r}, seed={self._seed!r})"
        )

    def _key(self) -> tuple:
        return super()._key() + (self._order, self._dwell, self._window)

    def __reduce__(self):
        graphs = [(W.copy(), s * self._dt) for W, s in self._members]
        kw = dict(order=self._order, window=self._window, dt=self._dt, **self._options())
        if self._order == "sequence":
            dwell = [d * self._dt for d in self._dwell]
        else:
            dwell, kw["max_dwell"] = self._dwell[0] * self._dt, self._dwell[1] * self._dt
        return (_rebuild_switching, (graphs, dwell, kw))


def _rebuild_switching(graphs, dwell, kw):
    with warnings.catch_warnings():  # a pickled network was validated (and warned about) when built
        warnings.simplefilter("ignore")
        return SwitchingNetwork(graphs, dwell, **kw)


def _paper_split() -> list[np.ndarray]:
    """The paper's graph split into three graphs, none with a directed spanning tree, whose
    union is the paper's graph: robot 1 feeding the chain 2-3-4, the chain 4-5-6 with 1 -> 5,
    and the two edges between 1 and 6 (1-based robots)."""
    parts = ([(2, 1), (3, 2), (4, 3)], [(5, 4), (6, 5), (5, 1)], [(1, 6), (6, 1)])
    out = []
    for edges in parts:
        W = np.zeros((6, 6))
        for i, j in edges:
            W[i - 1, j - 1] = 0.5
        out.append(W)
    return out


#: Named networks (builder, description), all on the paper's six-arm graph with w = 0.5.
PRESETS: dict = {
    "paper": (lambda: Network.paper(), "the paper's Sec. V-A network: constant 0.5 s delays, no loss"),
    "jitter": (
        lambda: Network.paper(delay=Jitter(0.3, 0.7)),
        "every sample's delay uniform in 0.3-0.7 s, independently (samples overtake each other)",
    ),
    "lossy": (
        lambda: Network.paper(delay=Jitter(0.3, 0.7), loss=Bernoulli(0.2)),
        "delays jittering in 0.3-0.7 s and 20 % of the packets lost (Bernoulli)",
    ),
    "switching": (
        lambda: SwitchingNetwork([(W, 0.5) for W in _paper_split()], 1.0),
        "the paper's edges split into three graphs (none with a spanning tree), 1 s each in turn, 0.5 s delays",
    ),
}


def _check_n(n, minimum: int = 1) -> int:
    if not isinstance(n, (int, np.integer)) or isinstance(n, bool) or n < minimum:
        raise ValueError(f"n must be an integer >= {minimum}, got {n!r}")
    return int(n)
