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

A tank bounds energy, not force: a force held against a joint's stop does no work (the joint
does not move), so it costs the tank nothing while the plant's stop, not the controller, holds
it.  The stop-aware port (``Scenario.port_stop_band``, with ``Scenario.elbow_limits``) removes
the part of the force that pushes the elbow further into a stop it is within ``band`` rad of
(:func:`port_stop`), the virtual fixture of a haptic device at its workspace boundary.  It acts
before the tank, so the tank pays for the force applied.
"""

from __future__ import annotations

import numpy as np

__all__ = ["port_tank", "port_stop", "port_forces", "apply_port"]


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


def port_stop(F: np.ndarray, q: np.ndarray, limits: tuple[float, float], band: float) -> np.ndarray:
    """The forces with the part that pushes an elbow into its stop removed, near the stop.

    ``F`` (N, 2) end-effector forces (N), ``q`` (N, 2) joint angles (rad), ``limits`` the elbow's
    ``(low, high)`` stops, ``band`` (rad, less than half the range).  The elbow torque of ``F`` is
    ``tau_2 = (J^T F)_2 = l_2 u . F`` with ``u = (-sin(q_1 + q_2), cos(q_1 + q_2))``, whatever the
    link lengths; it pushes into the high stop when ``u . F > 0`` and into the low one when
    ``u . F < 0``.  That component, ``(u . F) u``, is removed with a weight rising linearly from 0
    at ``band`` from the stop to 1 on it (and beyond), so the applied force is continuous in the
    state and its elbow torque into a stop is 0 on the stop.  A force that pulls the elbow away
    from the stop, and every force farther than ``band`` from both stops, is returned as it is
    (the same array when no force is changed).  ``F`` is not modified."""
    lo, hi = limits
    q2 = q[:, 1]
    phi = q[:, 0] + q2
    u = np.stack([-np.sin(phi), np.cos(phi)], axis=-1)
    along = np.einsum("ij,ij->i", u, F)
    w_hi = np.clip((q2 - (hi - band)) / band, 0.0, 1.0)
    w_lo = np.clip(((lo + band) - q2) / band, 0.0, 1.0)
    into = w_hi * np.maximum(along, 0.0) + w_lo * np.minimum(along, 0.0)
    if not np.any(into != 0.0):
        return F
    return np.where((into != 0.0)[:, None], F - into[:, None] * u, F)


def apply_port(F: np.ndarray | None, loop, active: np.ndarray) -> np.ndarray | None:
    """The forces a closed loop's operator ports apply this period: the stop-aware port
    (:func:`port_stop`, ``Scenario.port_stop_band``), then the energy tank (:func:`port_forces`,
    ``Scenario.port_energy``).  ``loop`` is the :class:`~consensus_env.simulation.ClosedLoop`; its
    true joint angles and end-effector velocities are the port's sensors; ``active`` (B,) the
    copies still running (the others' forces and tanks are left as they are)."""
    sc = loop.scenario
    if F is not None and sc.port_stop_band is not None:
        assert sc.elbow_limits is not None  # Scenario checks it
        stopped = port_stop(F, loop.q, sc.elbow_limits, sc.port_stop_band)
        if stopped is not F and not active.all():
            stopped = np.where(np.repeat(active, loop.n)[:, None], stopped, F)
        F = stopped
    if loop.port_level is None:
        return F
    return port_forces(F, loop.dx, loop.port_level, active, loop.n, sc.port_energy, sc.port_refill, loop.dt)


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
