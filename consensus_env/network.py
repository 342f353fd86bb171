"""Directed communication graph with constant delays (paper Sec. II-A, Lemma 1, Theorem 1).

Convention (the paper's): ``w_ij > 0`` iff arm ``i`` *receives* from arm ``j``; ``T_ij`` is the
delay of that link.  Delayed values follow the paper: ``x_oj(t - T_ij) = 0`` while ``t < T_ij``.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import numpy as np

__all__ = ["Network", "PAPER_EDGES"]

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


class Network:
    """A weighted directed graph with per-edge communication delays.

    Parameters
    ----------
    weights:
        ``(n, n)`` array; ``w_ij > 0`` iff arm ``i`` receives from arm ``j``; zero diagonal.
    delays:
        Scalar (applied to every edge) or ``(n, n)`` array of delays in seconds.  Entries where
        ``w_ij = 0`` are ignored.  Each delay must be a whole number of control periods ``dt``
        (within 1e-9 s).
    dt:
        The control period in seconds the delays are counted in (paper: 5 ms).

    Raises
    ------
    ValueError
        if the weights are not square, negative, non-finite, have a non-zero diagonal, the delays
        are negative, non-finite, of the wrong shape or not whole control periods, or the graph
        has no directed spanning tree.
    """

    def __init__(self, weights, delays=0.0, *, dt: float = 0.005):
        if (not isinstance(dt, (int, float, np.floating, np.integer)) or isinstance(dt, bool)
                or not np.isfinite(dt) or dt < MIN_DT):
            raise ValueError(f"dt must be a finite number of seconds >= {MIN_DT:g}, got {dt!r}")
        W = _as_matrix("weights", weights)
        if W.ndim != 2 or W.shape[0] != W.shape[1] or W.shape[0] == 0:
            raise ValueError(f"weights must be a non-empty square (n, n) array, got shape {W.shape}")
        if not np.all(np.isfinite(W)):
            raise ValueError(f"weights must be finite, got {W.tolist()}")
        if np.any(W < 0):
            bad = tuple(int(v) for v in np.argwhere(W < 0)[0])
            raise ValueError(f"weights must be non-negative, got w[{bad[0]},{bad[1]}]={W[bad]}")
        with np.errstate(over="ignore"):
            degrees = W.sum(axis=1)
        if not np.all(np.isfinite(degrees)):
            raise ValueError(f"weights are too large: a row sum (an arm's degree) overflows, max weight {W.max()!r}")
        if np.any(np.diag(W) != 0):
            i = int(np.flatnonzero(np.diag(W))[0])
            raise ValueError(f"weights must have a zero diagonal (w_ii = 0), got w[{i},{i}]={W[i, i]}")
        n = W.shape[0]
        T = _as_matrix("delays", delays)
        if T.ndim == 0:
            T = np.full((n, n), float(T))
        if T.shape != (n, n):
            raise ValueError(f"delays must be a scalar or an ({n}, {n}) array, got shape {T.shape}")
        if not np.all(np.isfinite(T)):
            raise ValueError(f"delays must be finite, got {T.tolist()}")
        if np.any(T < 0):
            raise ValueError(f"delays must be non-negative, got min {T.min()}")
        if np.any((W > 0) & (T > MAX_DELAY)):
            raise ValueError(f"delays must be at most {MAX_DELAY:g} s (the delay buffers grow with the delay), "
                             f"got {T[W > 0].max()!r} s")
        T = np.where(W > 0, T, 0.0)
        steps = np.rint(T / dt)
        off = np.abs(steps * dt - T)
        if np.any(off > _DELAY_TOL):
            i, j = (int(v) for v in np.argwhere(off > _DELAY_TOL)[0])
            raise ValueError(
                f"delays must be whole numbers of control periods dt={dt}: T[{i},{j}]={T[i, j]!r} s "
                f"is {T[i, j] / dt:.6g} periods"
            )
        self._W = W
        self._T = steps * dt
        self._steps = steps.astype(np.int64)
        self._dt = float(dt)
        self._W.setflags(write=False)
        self._T.setflags(write=False)
        self._steps.setflags(write=False)
        root = self._find_root()
        if root is None:
            raise ValueError("the graph has no directed spanning tree: no arm's information reaches every other arm")
        self._gamma = self._left_eigenvector()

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
        """Delay matrix ``T`` in seconds (zero where there is no edge; read-only)."""
        return self._T

    @property
    def delay_steps(self) -> np.ndarray:
        """Delays in whole control periods (read-only int array)."""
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

    @property
    def delay_scale(self) -> float:
        """Theorem 1's factor ``1 / (1 + sum_k sum_l gamma_k w_kl T_kl)``."""
        return 1.0 / (1.0 + float(np.sum(self._gamma[:, None] * self._W * self._T)))

    def predicted_consensus(self, xo0) -> np.ndarray:
        """Theorem 1's final consensus value for ``alpha > 0`` and no external input.

        ``x_i -> [1 / (1 + sum_k sum_l gamma_k w_kl T_kl)] sum_k gamma_k x_ok(0)``.
        """
        xo0 = np.asarray(xo0, dtype=float)
        if xo0.ndim != 2 or xo0.shape[0] != self.n:
            raise ValueError(f"xo0 must have shape ({self.n}, m), got {xo0.shape}")
        return self.delay_scale * (self._gamma @ xo0)

    # --- builders ------------------------------------------------------------------------------
    @classmethod
    def from_edges(cls, n: int, edges: Iterable[Sequence], weight: float = 0.5, delay: float = 0.5,
                   *, dt: float = 0.005) -> "Network":
        """Build from 0-based ``(i, j)`` pairs (arm i receives from arm j), or ``(i, j, w)`` or
        ``(i, j, w, T)`` tuples overriding the default weight and delay of that edge."""
        n = _check_n(n)
        W = np.zeros((n, n))
        T = np.zeros((n, n))
        for e in edges:
            e = tuple(e)
            if len(e) not in (2, 3, 4):
                raise ValueError(f"edge must be (i, j), (i, j, w) or (i, j, w, T), got {e!r}")
            i, j = e[0], e[1]
            if not all(isinstance(v, (int, np.integer)) and 0 <= v < n for v in (i, j)):
                raise ValueError(f"edge endpoints must be integers in [0, {n}), got {e!r}")
            W[i, j] = e[2] if len(e) > 2 else weight
            T[i, j] = e[3] if len(e) > 3 else delay
        return cls(W, T, dt=dt)

    @classmethod
    def paper(cls, *, dt: float = 0.005) -> "Network":
        """The default six-arm graph (reconstruction of Fig. 1; see :data:`PAPER_EDGES`),
        every weight 0.5 and every delay 0.5 s as in Sec. V-A."""
        return cls.from_edges(6, [(i - 1, j - 1) for i, j in PAPER_EDGES], 0.5, 0.5, dt=dt)

    @classmethod
    def ring(cls, n: int, weight: float = 0.5, delay: float = 0.5, *, dt: float = 0.005) -> "Network":
        """Directed ring: arm i receives from arm i-1 (mod n)."""
        n = _check_n(n, minimum=2)
        return cls.from_edges(n, [(i, (i - 1) % n) for i in range(n)], weight, delay, dt=dt)

    @classmethod
    def chain(cls, n: int, weight: float = 0.5, delay: float = 0.5, *, dt: float = 0.005) -> "Network":
        """Directed chain rooted at arm 0: arm i receives from arm i-1."""
        n = _check_n(n)
        return cls.from_edges(n, [(i, i - 1) for i in range(1, n)], weight, delay, dt=dt)

    @classmethod
    def star(cls, n: int, weight: float = 0.5, delay: float = 0.5, *, hub: int = 0, dt: float = 0.005) -> "Network":
        """Star: every arm receives from the hub."""
        n = _check_n(n)
        if not isinstance(hub, (int, np.integer)) or not 0 <= hub < n:
            raise ValueError(f"hub must be an arm index in [0, {n}), got {hub!r}")
        return cls.from_edges(n, [(i, hub) for i in range(n) if i != hub], weight, delay, dt=dt)

    @classmethod
    def complete(cls, n: int, weight: float = 0.5, delay: float = 0.5, *, dt: float = 0.005) -> "Network":
        """Complete digraph: every arm receives from every other arm."""
        n = _check_n(n)
        return cls.from_edges(n, [(i, j) for i in range(n) for j in range(n) if i != j], weight, delay, dt=dt)

    @classmethod
    def random(cls, n: int, seed, *, p: float = 0.3, weight_range=(0.2, 1.0), delay_steps_range=(0, 100),
               dt: float = 0.005) -> "Network":
        """Seeded random digraph that contains a directed spanning tree.

        A random spanning tree (random root, each other arm receiving from an earlier arm in a
        random order) is drawn first, then every other ordered pair is added with probability
        ``p``.  Weights are uniform in ``weight_range``; delays uniform whole periods in
        ``delay_steps_range`` (inclusive).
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
        return cls(W, T, dt=dt)

    # --- misc ----------------------------------------------------------------------------------
    def __repr__(self) -> str:
        return f"Network(n={self.n}, edges={len(self.edges)}, max_delay={self._T.max():g} s)"

    def __eq__(self, other) -> bool:
        if not isinstance(other, Network):
            return NotImplemented
        return (self._dt == other._dt and np.array_equal(self._W, other._W)
                and np.array_equal(self._steps, other._steps))

    def __hash__(self) -> int:
        return hash((self._W.tobytes(), self._steps.tobytes(), self._dt))

    def __reduce__(self):
        return (_rebuild_network, (self._W.copy(), self._T.copy(), self._dt))


def _rebuild_network(W, T, dt):
    return Network(W, T, dt=dt)


def _check_n(n, minimum: int = 1) -> int:
    if not isinstance(n, (int, np.integer)) or isinstance(n, bool) or n < minimum:
        raise ValueError(f"n must be an integer >= {minimum}, got {n!r}")
    return int(n)
