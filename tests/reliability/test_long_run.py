"""Long run: ten minutes of simulated time of the default scenario (Sec. V-B, alpha = 10)
with the paper's PD operator from t = 10 s -- 120,000 control periods of ``ClosedLoop`` stepped in a
plain loop.  Checked throughout: the run stays "ok", no NaN/inf anywhere in the loop's state, the
largest pivot gap stays under 1 mm; memory stops growing once the delay buffers are full; and at
the end the consensus still holds where the operator drove it.

Expected end point: the paper's Sec. V-B value, final mean X = 2.1111 m at alpha = 10 (reached by
t = 60 s).  Tolerance 0.015 m, the tolerance of the reproduced Sec. V-B/V-C values on the
reconstructed graph.  On top of that the consensus must not drift between t = 60 s and t = 600 s
(by more than 1 mm): with alpha > 0 and the operator holding still, the equilibrium is fixed.
"""

from __future__ import annotations

import gc
import math
import time
import tracemalloc

import numpy as np
import pytest

import consensus_env as ce

DT = 0.005
STEPS = 120_000  # 600 s
MINUTE = 12_000  # 60 s: memory baseline and the reference consensus
CHECK_EVERY = 200
PAPER_VB_ALPHA10_X = ce.PRESETS["V-B alpha=10"]["paper_x"]  # paper Sec. V-B, final mean X at alpha = 10
X_TOL = 0.015  # the tolerance of the reproduced Sec. V-B values
SPREAD_TOL = 1e-2  # every arm within 1 cm of the mean
DRIFT_TOL = 1e-3  # the consensus does not wander after t = 60 s
GAP_LIMIT = 1e-3  # largest pivot gap, m
MEMORY_GROWTH = 1_000_000  # bytes traced between t = 60 s and t = 600 s


def _all_finite(loop) -> bool:
    return all(
        np.all(np.isfinite(a))
        for a in (loop.q, loop.dq, loop.x, loop.dx, loop.xo, loop.theta_hat, loop.vartheta_hat, loop.tau, loop.force)
    )


@pytest.mark.slow
@pytest.mark.timeout(1800)
def test_ten_minutes_with_the_pd_operator(capsys):
    sc = ce.preset("V-B alpha=10")
    op = ce.PDOperator()  # robot 1, x_h = (2.6, 0.9), kd 15, kp 30, from t = 10 s
    loop = ce.ClosedLoop(sc, seed=0)
    start = time.perf_counter()
    mem_minute = None
    mean_minute = None
    worst_gap_now = 0.0
    try:
        for k in range(1, STEPS + 1):
            status = loop.step(op.force(loop.t, loop.x, loop.dx))
            if status != "ok":
                pytest.fail(f"the run stopped with status {status!r} at t = {loop.t:.3f} s")
            if k % CHECK_EVERY == 0:
                assert _all_finite(loop), f"non-finite state at t = {loop.t:.3f} s"
                worst_gap_now = max(worst_gap_now, float(loop.world.gap.max()))
                assert loop.max_gap < GAP_LIMIT, f"pivot gap {loop.max_gap * 1e3:.3f} mm at t = {loop.t:.1f} s"
            if k == MINUTE:
                mean_minute = loop.x.mean(axis=0).copy()
                gc.collect()
                tracemalloc.start()
                mem_minute = tracemalloc.get_traced_memory()[0]
        gc.collect()
        mem_end, mem_peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    wall = time.perf_counter() - start

    assert loop.t == pytest.approx(STEPS * DT)
    assert _all_finite(loop)
    assert loop.max_gap < GAP_LIMIT
    growth = mem_end - mem_minute
    mean = loop.x.mean(axis=0)
    spread = float(np.max(np.linalg.norm(loop.x - mean, axis=1)))
    with capsys.disabled():
        print(
            f"\n[long run] {STEPS} control periods ({STEPS * DT:.0f} s simulated) in {wall:.1f} s wall "
            f"({wall / STEPS * 1e6:.0f} us/period); largest pivot gap {loop.max_gap * 1e3:.4f} mm; "
            f"memory traced from t = 60 s: {growth / 1e3:+.1f} kB (peak {mem_peak / 1e3:.1f} kB); "
            f"final mean ({mean[0]:.5f}, {mean[1]:.5f}) m, spread {spread:.2e} m"
        )
    assert growth < MEMORY_GROWTH, f"memory grew by {growth} bytes between t = 60 s and t = 600 s"
    assert spread < SPREAD_TOL, f"arms spread {spread:.4f} m around their mean at t = 600 s"
    assert abs(mean[0] - PAPER_VB_ALPHA10_X) < X_TOL, f"final mean X {mean[0]:.4f} m, paper {PAPER_VB_ALPHA10_X}"
    assert np.all(np.abs(mean - mean_minute) < DRIFT_TOL), f"consensus drifted from {mean_minute} to {mean}"
    assert math.isfinite(worst_gap_now)
