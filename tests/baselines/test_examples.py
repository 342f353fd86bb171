"""The examples run as scripts, print what they promise, and agree with an independent
in-process run of the same settings."""

import os

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("MPLBACKEND", "Agg")

import re  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
from pathlib import Path  # noqa: E402

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

import consensus_env as ce  # noqa: E402
from baselines.policies.scripted import PDPolicy  # noqa: E402
from consensus_env.envs import GYM_ID  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
STEPS = 50
NUM = r"(-?\d+(?:\.\d+)?(?:e[-+]?\d+)?)"


def run_script(name, *args):
    env = dict(os.environ, SDL_VIDEODRIVER="dummy", MPLBACKEND="Agg")
    proc = subprocess.run(
        [sys.executable, str(ROOT / "examples" / name), *args],
        cwd=str(ROOT),
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, f"{name} exited {proc.returncode}\nstdout:\n{proc.stdout}\nstderr:\n{proc.stderr}"
    return proc.stdout


@pytest.fixture(scope="module")
def step_loop_output():
    return run_script("step_loop.py", "--steps", str(STEPS))


@pytest.fixture(scope="module")
def multi_operator_output():
    return run_script("multi_operator.py", "--steps", str(STEPS))


STEP_LINE = re.compile(
    rf"^\s*(pd|random): return\s+{NUM}\s+consensus-target {NUM} m\s+effort\s+{NUM} N\^2 s"
    rf"\s+shift {NUM} m\s+status (\w+)\s*$"
)


def parse_step_loop(out):
    rows = {}
    for line in out.splitlines():
        m = STEP_LINE.match(line)
        if m:
            name, ret, dist, effort, shift, status = m.groups()
            rows[name] = dict(ret=float(ret), dist=float(dist), effort=float(effort), shift=float(shift), status=status)
    return rows


def test_step_loop_prints_both_policies(step_loop_output):
    rows = parse_step_loop(step_loop_output)
    assert set(rows) == {"pd", "random"}, step_loop_output
    for name, r in rows.items():
        assert r["status"] == "ok", name
        assert r["ret"] <= 0.0 and r["dist"] > 0.0 and r["effort"] >= 0.0 and r["shift"] >= 0.0, (name, r)
        # the effort integral of ||F||^2 over STEPS steps is bounded by max_force^2 * 2 * time
        assert r["effort"] <= 40.0**2 * 2 * STEPS * 0.05 + 0.05


def test_step_loop_pd_numbers_match_an_independent_run(step_loop_output):
    """The example's PD line: alpha = 0.05, seed 0, the PD policy, STEPS steps (its docstring and
    argument); recomputed here with the Gymnasium env directly."""
    rows = parse_step_loop(step_loop_output)
    env = gym.make(GYM_ID, alpha=0.05)
    obs, info = env.reset(seed=0)
    policy = PDPolicy.for_env(env)
    total = 0.0
    for _ in range(STEPS):
        obs, reward, terminated, truncated, info = env.step(policy(obs))
        total += reward
    env.close()
    pd = rows["pd"]
    assert pd["ret"] == pytest.approx(total, abs=6e-4)
    assert pd["dist"] == pytest.approx(info["distance"], abs=6e-4)
    assert pd["effort"] == pytest.approx(info["effort_l2"], abs=0.06)
    assert pd["shift"] == pytest.approx(info["shift_norm"], abs=6e-4)
    # random pushing costs more effort than the PD operator, which only pushes as far as needed
    assert rows["random"]["effort"] > pd["effort"]


MULTI_LINE = re.compile(
    rf"^\s*(cooperation|tug of war): consensus \[\s*{NUM}\s+{NUM}\s*\]\s+returns left {NUM}, "
    rf"right {NUM}\s+status (\w+)\s*$"
)


def parse_multi(out):
    rows = {}
    for line in out.splitlines():
        m = MULTI_LINE.match(line)
        if m:
            name, cx, cy, left, right, status = m.groups()
            rows[name] = dict(c=np.array([float(cx), float(cy)]), left=float(left), right=float(right), status=status)
    return rows


def test_multi_operator_prints_cooperation_and_tug_of_war(multi_operator_output):
    rows = parse_multi(multi_operator_output)
    assert set(rows) == {"cooperation", "tug of war"}, multi_operator_output
    for _name, r in rows.items():
        assert r["status"] == "ok"
        assert r["left"] <= 0.0 and r["right"] <= 0.0
    # pulling one arm toward (1.6, 0.2) holds the consensus back from the shared (2.6, 0.9)
    xh = np.array([2.6, 0.9])
    assert np.linalg.norm(rows["cooperation"]["c"] - xh) < np.linalg.norm(rows["tug of war"]["c"] - xh)


def test_multi_operator_numbers_match_an_independent_run(multi_operator_output):
    """The example's settings (its source): operators left -> arm 0, right -> arm 3, alpha = 0.05,
    seed 0, the PD policy for both; cooperation targets (2.6, 0.9) for both, the tug of war
    (2.6, 0.9) against (1.6, 0.2)."""
    rows = parse_multi(multi_operator_output)
    for name, targets in (
        ("cooperation", {"left": (2.6, 0.9), "right": (2.6, 0.9)}),
        ("tug of war", {"left": (2.6, 0.9), "right": (1.6, 0.2)}),
    ):
        env = ce.parallel_env(operators={"left": 0, "right": 3}, target=targets, alpha=0.05)
        obs, infos = env.reset(seed=0)
        policy = PDPolicy.for_env(env)
        returns = {"left": 0.0, "right": 0.0}
        for _ in range(STEPS):
            obs, rewards, _, _, infos = env.step({a: policy(obs[a]) for a in env.agents})
            for a, r in rewards.items():
                returns[a] += r
        np.testing.assert_allclose(rows[name]["c"], infos["left"]["consensus"], rtol=0, atol=6e-4)
        assert rows[name]["left"] == pytest.approx(returns["left"], abs=6e-4)
        assert rows[name]["right"] == pytest.approx(returns["right"], abs=6e-4)


def test_examples_reject_bad_arguments():
    env = dict(os.environ, SDL_VIDEODRIVER="dummy")
    proc = subprocess.run(
        [sys.executable, str(ROOT / "examples" / "step_loop.py"), "--steps", "many"],
        cwd=str(ROOT),
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode != 0 and "steps" in proc.stderr
