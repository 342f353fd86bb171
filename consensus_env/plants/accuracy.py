"""Accuracy of the two plants, measured: ``python -m consensus_env.plants.accuracy [--quick] [--json]``.

Three tables, each computed from scratch by :func:`accuracy_report`:

* **trajectory error**: 1 s of random joint torques (uniform in +-3 N m, each held for 0.1 s)
  from the paper's start, largest ``|q - q_ref|`` of each plant against an RK4 integration of
  :mod:`consensus_env.model`'s equations at a quarter of the plant's step;
* **energy drift**: no torque, random joint velocities (uniform in +-1.5 rad/s), largest relative
  change of the kinetic energy ``0.5 q'^T M(q) q'`` over 60 s;
* **Sec. V values**: the final mean end-effector position of every preset of
  :data:`consensus_env.scenarios.PRESETS` on each plant.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from ..model import PAPER_ARMS, coriolis, inertia, vartheta_of
from ..physics import DEFAULT_SUBSTEPS, World
from .analytic import AnalyticWorld

__all__ = ["accuracy_report", "format_report", "reference_period", "kinetic_energy", "main"]

DT = 0.005


def _accel(q, dq, tau, vt):
    M = inertia(q, vt)
    Cdq = np.einsum("nij,nj->ni", coriolis(q, dq, vt), dq)
    return np.linalg.solve(M, (tau - Cdq)[..., None])[..., 0]


def reference_period(q, dq, tau, vt, dt=DT, steps=4 * DEFAULT_SUBSTEPS):
    """RK4 of ``M(q) q'' + C(q, q') q' = tau`` (model.py's M and C, a LAPACK solve) over one
    period of ``steps`` steps with ``tau`` held."""
    h = dt / steps
    for _ in range(steps):
        k1q, k1w = dq, _accel(q, dq, tau, vt)
        k2q, k2w = dq + h / 2 * k1w, _accel(q + h / 2 * k1q, dq + h / 2 * k1w, tau, vt)
        k3q, k3w = dq + h / 2 * k2w, _accel(q + h / 2 * k2q, dq + h / 2 * k2w, tau, vt)
        k4q, k4w = dq + h * k3w, _accel(q + h * k3q, dq + h * k3w, tau, vt)
        q = q + h / 6 * (k1q + 2 * k2q + 2 * k3q + k4q)
        dq = dq + h / 6 * (k1w + 2 * k2w + 2 * k3w + k4w)
    return q, dq


def kinetic_energy(q, dq, vt):
    """The arms' kinetic energy ``q'^T M(q) q' / 2``, one per arm."""
    return 0.5 * np.einsum("ni,nij,nj->n", dq, inertia(q, vt), dq)


def _set_pymunk_velocities(world: World, dq: np.ndarray) -> None:
    """Joint velocities ``dq`` (n, 2) on the pymunk arms of group 0 at their current angles."""
    bodies = list(world.spaces[0].bodies)
    for i, a in enumerate(world.arms):
        b1, b2 = bodies[2 * i], bodies[2 * i + 1]
        w1, w12 = dq[i, 0], dq[i, 0] + dq[i, 1]
        q1, q12 = world.q[i, 0], world.q[i, 0] + world.q[i, 1]
        u1, u12 = np.array([-np.sin(q1), np.cos(q1)]), np.array([-np.sin(q12), np.cos(q12)])
        b1.angular_velocity, b2.angular_velocity = w1, w12
        b1.velocity = tuple(a.lc1 * w1 * u1)
        b2.velocity = tuple(a.l1 * w1 * u1 + a.lc2 * w12 * u12)
    world.read()


def trajectory_errors(seeds=(0, 1, 2), substeps=(1, 2, DEFAULT_SUBSTEPS, 2 * DEFAULT_SUBSTEPS), seconds=1.0) -> list:
    from ..scenarios import PAPER_Q0

    arms, q0, vt = PAPER_ARMS, np.array(PAPER_Q0), vartheta_of(PAPER_ARMS)
    periods = int(round(seconds / DT))
    out = []
    for sub in substeps:
        for seed in seeds:
            rng = np.random.default_rng(seed)
            taus = np.repeat(rng.uniform(-3.0, 3.0, (-(-periods // 20), len(arms), 2)), 20, axis=0)[:periods]
            a, p = AnalyticWorld(arms, q0, substeps=sub), World(arms, q0, substeps=sub)
            q, dq = q0.copy(), np.zeros_like(q0)
            ea = ep = 0.0
            for tau in taus:
                q, dq = reference_period(q, dq, tau, vt, steps=4 * sub)
                a.step(tau)
                p.step(tau)
                ea = max(ea, float(np.abs(a.q - q).max()))
                ep = max(ep, float(np.abs(p.q - q).max()))
            out.append(
                {"substeps": sub, "seed": seed, "analytic": ea, "pymunk": ep, "motion": float(np.abs(q - q0).max())}
            )
    return out


def energy_drift(seconds=60.0, seed=5) -> dict:
    from ..scenarios import PAPER_Q0

    arms, q0, vt = PAPER_ARMS, np.array(PAPER_Q0), vartheta_of(PAPER_ARMS)
    dq0 = np.random.default_rng(seed).uniform(-1.5, 1.5, q0.shape)
    a = AnalyticWorld(arms, q0)
    a.restore(0, np.concatenate([q0, dq0], axis=1))
    p = World(arms, q0)
    _set_pymunk_velocities(p, dq0)
    e0 = kinetic_energy(q0, dq0, vt)
    zero = np.zeros_like(q0)
    drift = {"analytic": 0.0, "pymunk": 0.0}
    for k in range(int(round(seconds / DT))):
        a.step(zero)
        p.step(zero)
        if k % 20 == 19:
            for name, w in (("analytic", a), ("pymunk", p)):
                drift[name] = max(drift[name], float(np.abs(kinetic_energy(w.q, w.dq, vt) / e0 - 1).max()))
    return {"seconds": seconds, **drift}


def section_v_values(names=None) -> list:
    from ..scenarios import PRESETS, preset
    from ..simulation import PDOperator, simulate

    out = []
    for name in names or list(PRESETS):
        p = PRESETS[name]
        op = PDOperator() if p["operator"] else None
        row = {"preset": name, "paper_x": p["paper_x"]}
        for plant in ("pymunk", "analytic"):
            t0 = time.perf_counter()
            traj = simulate(preset(name).replace(plant=plant), p["duration"], operator=op, record_every=100)
            row[plant] = traj.final_mean.tolist()
            row[plant + "_status"] = traj.status
            row[plant + "_seconds"] = time.perf_counter() - t0
        row["difference"] = float(np.abs(np.subtract(row["analytic"], row["pymunk"])).max())
        out.append(row)
    return out


def accuracy_report(quick: bool = False) -> dict:
    """All three tables; ``quick`` runs one seed, 10 s of energy and the first two presets."""
    from ..scenarios import PRESETS

    return {
        "trajectory": trajectory_errors(seeds=(0,) if quick else (0, 1, 2)),
        "energy": energy_drift(10.0 if quick else 60.0),
        "section_v": section_v_values(list(PRESETS)[:2] if quick else None),
    }


def format_report(rep: dict) -> str:
    lines = [
        "| substeps | seed | motion (rad) | analytic error (rad) | pymunk error (rad) |",
        "|---:|---:|---:|---:|---:|",
    ]
    for r in rep["trajectory"]:
        lines.append(f"| {r['substeps']} | {r['seed']} | {r['motion']:.2f} | {r['analytic']:.1e} | {r['pymunk']:.1e} |")
    e = rep["energy"]
    lines += [
        "",
        f"| kinetic-energy drift over {e['seconds']:g} s | analytic | pymunk |",
        "|---|---:|---:|",
        f"| largest relative change | {e['analytic']:.1e} | {e['pymunk']:.1e} |",
        "",
        "| preset | paper X | pymunk (X, Y) m | analytic (X, Y) m | largest difference (mm) |",
        "|---|---:|---:|---:|---:|",
    ]
    for r in rep["section_v"]:
        px = "-" if r["paper_x"] is None else f"{r['paper_x']:.4f}"
        pm, an = r["pymunk"], r["analytic"]
        lines.append(
            f"| {r['preset']} | {px} | ({pm[0]:.4f}, {pm[1]:.4f}) | ({an[0]:.4f}, {an[1]:.4f}) | "
            f"{1e3 * r['difference']:.3f} |"
        )
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m consensus_env.plants.accuracy", description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="one seed, 10 s of energy, two presets")
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of the tables")
    args = parser.parse_args(argv)
    rep = accuracy_report(quick=args.quick)
    print(json.dumps(rep, indent=2) if args.json else format_report(rep))
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
