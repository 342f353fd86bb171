"""The operator port's energy tank: a passivity bound on what an operator can inject.

Tank-based bilateral teleoperation bounds the energy a port may put into a network: the port
draws the power it injects, ``P = F . v > 0``, from a tank of at most ``capacity`` joules that
refills at a constant ``refill`` rate (W); when the tank cannot pay for a period, the port's
force is scaled so that it injects exactly what is left (nothing, once the tank is empty).
Withdrawing power (``F . v <= 0``) is always allowed and is never scaled; it does not refill the
tank, so the energy injected over any time window of length ``t`` is at most
``capacity + refill * t``.

The ledger is kept per control period (zero-order hold): the power of period ``k`` is the held
force ``F_k`` against the end-effector velocity ``v_k`` at the period's start (what the port's
own sensor reads), and the energy drawn is ``P_k * dt``.  Each arm that an operator pushes has a
tank of its own (``Scenario.port_energy``, ``Scenario.port_refill``), full at the start of a run.
"""

from __future__ import annotations

import numpy as np

__all__ = ["port_tank", "port_forces"]


def port_tank(
    F: np.ndarray, v: np.ndarray, level: np.ndarray, capacity: float, refill: float, dt: float
) -> tuple[np.ndarray, np.ndarray]:
    """One control period of the tank: the applied forces and the tank levels after the period.

    ``F`` (N, 2) the requested end-effector forces (N), ``v`` (N, 2) the end-effector velocities
    at the period's start (m/s), ``level`` (N,) the tank levels (J).  The tank first refills by
    ``refill * dt`` (up to ``capacity``); a port whose injection ``F . v * dt`` exceeds that has
    its force scaled by ``available / (F . v * dt)`` and the tank is left empty; every other force
    is returned unchanged (the same values, bit for bit).  A power beyond the floats (an
    overflowing ``F . v``) that is not a withdrawal is treated as an injection larger than any
    tank: that force becomes 0.  ``F`` and ``level`` are not modified."""
    available = np.minimum(level + refill * dt, capacity)
    with np.errstate(over="ignore", invalid="ignore"):  # a product beyond the floats: inf or NaN
        drawn = np.einsum("ij,ij->i", F, v) * dt
    over = ~(drawn <= available)  # NaN (opposite infinite terms) counts as injecting
    if not over.any():
        return F, available - np.maximum(drawn, 0.0)
    ok = over & np.isfinite(drawn)
    scale = np.where(ok, available / np.where(ok, drawn, 1.0), np.where(over, 0.0, 1.0))
    applied = np.where(over[:, None], F * scale[:, None], F)
    after = np.where(over, 0.0, available - np.maximum(drawn, 0.0))
    return applied, after


def port_forces(
    F: np.ndarray | None,
    v: np.ndarray,
    level: np.ndarray,
    active: np.ndarray,
    n: int,
    capacity: float,
    refill: float,
    dt: float,
) -> np.ndarray | None:
    """:func:`port_tank` over a closed loop's copies: the forces the ports apply this period.
    ``F`` (B n, 2) or None (no operator: every tank still refills), ``active`` (B,) the copies
    still running; their tanks in ``level`` (B n,) are updated in place, the other copies'
    tanks and forces are left as they are."""
    req = np.zeros_like(v) if F is None else F
    applied, after = port_tank(req, v, level, capacity, refill, dt)
    rows = np.repeat(active, n)
    level[rows] = after[rows]
    if not active.all() and applied is not req:
        applied = np.where(rows[:, None], applied, req)
    return applied if F is not None else None
