"""baselines.experiments.evaluate: the metrics, their agreement with single envs, the theory's ordering, the CLI."""

import argparse
import json
import math
import sys
import types

import gymnasium
import numpy as np
import pytest

import consensus_env  # noqa: F401 - registers the env
from baselines.experiments import evaluate as ev
from baselines.policies.scripted import PDPolicy, ProportionalPolicy, ZeroPolicy
from consensus_env.cli import main
from consensus_env.envs import GYM_ID

SUMMARY_KEYS = ["mean_return", "std_return", "mean_effort_l2", "std_effort_l2", "mean_effort_l1", "std_effort_l1",
                "mean_final_distance", "std_final_distance", "mean_shift", "std_shift", "gain", "std_gain"]
SETTING_KEYS = ["operator", "alpha", "controller", "KI", "episodes", "seed", "target", "statuses"]


def _no_nan(text: str):
    def bad(c):
        raise AssertionError(f"non-finite constant {c} in the JSON output")
    return json.loads(text, parse_constant=bad)


def _parser():
    p = argparse.ArgumentParser()
    ev.add_arguments(p)
    return p


def test_cli_json_has_every_key_and_finite_values(capsys):
    rc = main(["evaluate", "--operator", "pd", "--alpha", "0.05", "--episodes", "2", "--seed", "3",
               "--duration", "1", "--json", "--no-progress"])
    out = capsys.readouterr().out
    assert rc == 0
    res = _no_nan(out)
    for key in SUMMARY_KEYS + SETTING_KEYS:
        assert key in res, key
    for key in SUMMARY_KEYS:
        assert isinstance(res[key], float) and math.isfinite(res[key]), (key, res[key])
    assert res["operator"] == "pd" and res["alpha"] == 0.05 and res["controller"] == "dynamic"
    assert res["KI"] is None and res["episodes"] == 2 and res["seed"] == 3
    assert res["target"] == [2.6, 0.9] and res["duration"] == 1.0
    assert res["statuses"] == ["ok", "ok"] and res["all_ok"] is True
    assert [e["seed"] for e in res["per_episode"]] == [3, 4]
    assert res["mean_effort_l2"] > 0 and res["gain"] > 0 and res["gain_episodes"] == 2


def test_cli_summary_is_readable(capsys):
    rc = main(["evaluate", "--operator", "proportional", "--alpha", "0", "--controller", "kinematic", "--KI", "1",
               "--episodes", "1", "--seed", "0", "--duration", "0.5", "--no-progress"])
    out = capsys.readouterr().out
    assert rc == 0
    assert "kinematic" in out and "KI = 1" in out and "equilibrium shift" in out and "gain" in out


def test_zero_operator_spends_exactly_no_effort():
    res = ev.evaluate("zero", episodes=2, seed=0, alpha=0.05, duration=1.0)
    assert res["mean_effort_l2"] == 0.0 and res["mean_effort_l1"] == 0.0
    assert all(e["effort_l2"] == 0.0 for e in res["per_episode"])
    assert res["gain"] is None and res["std_gain"] is None and res["gain_episodes"] == 0
    json.dumps(res, allow_nan=False)  # None, not NaN
    assert math.isfinite(res["mean_shift"]) and math.isfinite(res["mean_return"])


def _single_env_loop(make_policy, *, episodes, seed, **kwargs):
    """The metrics of ``episodes`` single-env episodes, computed here from the infos."""
    rows = []
    for k in range(episodes):
        env = gymnasium.make(GYM_ID, **kwargs)
        policy = make_policy(env)
        obs, info = env.reset(seed=seed + k)
        ret, truncated = 0.0, False
        while not truncated:
            obs, r, terminated, truncated, info = env.step(policy(obs))
            assert not terminated
            ret += r
        e2 = info["effort_l2"]
        rows.append(dict(seed=seed + k, ret=ret, e2=e2, e1=info["effort_l1"], dist=info["distance"],
                         shift=info["shift_norm"], gain=info["shift_norm"] / math.sqrt(e2) if e2 > 0 else None,
                         status=info["status"], target=list(info["target"])))
        env.close()
    return rows


@pytest.mark.parametrize("operator, cls", [("pd", PDPolicy), ("callable", ProportionalPolicy)])
def test_evaluate_equals_a_loop_over_single_envs(operator, cls):
    kwargs = dict(alpha=0.05, target="random", duration=1.5)
    ref = _single_env_loop(cls.for_env, episodes=3, seed=11, **kwargs)
    if operator == "callable":
        env = gymnasium.make_vec(GYM_ID, num_envs=1, vectorization_mode="vector_entry_point",
                                 **kwargs)
        operator = cls.for_env(env)
    # num_envs=2: a chunk of two worlds, then one of one; the numbers must not depend on it
    res = ev.evaluate(operator, episodes=3, seed=11, num_envs=2, **kwargs)
    assert len({tuple(r["target"]) for r in ref}) == 3  # random targets: the seeds matter
    for e, r in zip(res["per_episode"], ref, strict=True):
        assert e["seed"] == r["seed"] and e["target"] == r["target"] and e["status"] == r["status"]
        assert e["return"] == r["ret"] and e["effort_l2"] == r["e2"] and e["effort_l1"] == r["e1"]
        assert e["final_distance"] == r["dist"] and e["shift"] == r["shift"] and e["gain"] == r["gain"]
    for key, col in (("return", "ret"), ("effort_l2", "e2"), ("effort_l1", "e1"), ("final_distance", "dist"),
                     ("shift", "shift")):
        vals = np.array([r[col] for r in ref])
        np.testing.assert_allclose(res[f"mean_{key}"], vals.mean(), rtol=1e-13, atol=0)
        np.testing.assert_allclose(res[f"std_{key}"], vals.std(), rtol=1e-9, atol=1e-15)
    gains = np.array([r["gain"] for r in ref])
    np.testing.assert_allclose(res["gain"], gains.mean(), rtol=1e-13)
    np.testing.assert_allclose(res["std_gain"], gains.std(), rtol=1e-9, atol=1e-15)
    assert res["statuses"] == [r["status"] for r in ref]
    # and the default batching (all three in one vector env) gives the same numbers
    res3 = ev.evaluate(operator, episodes=3, seed=11, **kwargs)
    assert res3["per_episode"] == res["per_episode"]


def test_pd_shift_grows_as_alpha_falls_and_integral_action_lowers_it():
    short = dict(episodes=1, seed=0, duration=20.0)
    dyn = {a: ev.evaluate("pd", alpha=a, **short) for a in (10.0, 0.05, 0.0)}
    kin = {k: ev.evaluate("pd", alpha=0.0, controller="kinematic", KI=k, **short) for k in (10.0, 0.0)}
    for r in list(dyn.values()) + list(kin.values()):
        assert r["all_ok"], r["statuses"]
    s = {a: r["mean_shift"] for a, r in dyn.items()}
    assert s[10.0] < s[0.05] < s[0.0], s
    assert kin[10.0]["mean_shift"] < kin[0.0]["mean_shift"], (kin[10.0]["mean_shift"], kin[0.0]["mean_shift"])
    assert kin[10.0]["KI"] == 10.0 and kin[0.0]["KI"] == 0.0
    # the same push buys more shift per unit effort the smaller alpha is
    assert dyn[10.0]["gain"] < dyn[0.05]["gain"] < dyn[0.0]["gain"]


@pytest.mark.parametrize("kwargs, name", [
    (dict(operator="bogus"), "operator"),
    (dict(episodes=0), "episodes"),
    (dict(episodes=1.5), "episodes"),
    (dict(seed=-1), "seed"),
    (dict(alpha=-0.1), "alpha"),
    (dict(alpha=float("nan")), "alpha"),
    (dict(controller="hybrid"), "controller"),
    (dict(KI=1.0), "KI"),  # KI with the dynamic controller
    (dict(controller="kinematic", KI=-1.0), "KI"),
    (dict(target="nowhere"), "target"),
    (dict(target=(1.0, 2.0, 3.0)), "target"),
    (dict(num_envs=0), "num_envs"),
    (dict(durration=5.0), "durration"),  # unknown env keyword
    (dict(model="m.zip"), "model"),  # model with a scripted operator
])
def test_invalid_arguments_raise_value_error_naming_them(kwargs, name):
    args = dict(operator="pd", episodes=1, seed=0, duration=0.05)
    args.update(kwargs)
    op = args.pop("operator")
    with pytest.raises(ValueError, match=name):
        ev.evaluate(op, **args)


def test_bad_operator_output_shape_is_an_error():
    with pytest.raises(ValueError, match="shape"):
        ev.evaluate(lambda obs: np.zeros(2), episodes=2, seed=0, duration=0.05)


@pytest.mark.parametrize("argv, name", [
    (["--operator", "pd", "--alpha", "-1"], "--alpha"),
    (["--operator", "pd", "--alpha", "abc"], "--alpha"),
    (["--operator", "human", "--alpha", "1"], "--operator"),
    (["--operator", "pd", "--alpha", "1", "--episodes", "0"], "--episodes"),
    (["--operator", "pd", "--alpha", "1", "--seed", "-2"], "--seed"),
    (["--operator", "pd", "--alpha", "1", "--target", "1,2,3"], "--target"),
    (["--operator", "pd", "--alpha", "1", "--duration", "0"], "--duration"),
    (["--alpha", "1"], "--operator"),
])
def test_cli_rejects_bad_arguments(argv, name, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["evaluate"] + argv)
    assert exc.value.code == 2
    assert name in capsys.readouterr().err


def test_cli_ki_with_dynamic_controller_is_a_usage_error(capsys):
    rc = ev.run(_parser().parse_args(["--operator", "pd", "--alpha", "1", "--KI", "10", "--episodes", "1",
                                      "--duration", "0.05", "--no-progress"]))
    assert rc == 2 and "KI" in capsys.readouterr().err


def test_trained_operator_without_the_trained_policies_exits_with_a_clear_message(monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "baselines.policies.trained", None)  # import now raises ImportError
    with pytest.raises(ImportError, match="baselines.policies.trained"):
        ev.evaluate("trained", episodes=1, seed=0, duration=0.05)
    rc = ev.run(_parser().parse_args(["--operator", "trained", "--alpha", "0.05", "--episodes", "1",
                                      "--duration", "0.05", "--no-progress"]))
    assert rc == 2
    err = capsys.readouterr().err
    assert "baselines.policies.trained" in err and "train" in err


def test_trained_operator_goes_through_trained_policy(monkeypatch, capsys):
    calls = []

    def trained_policy(alpha, controller="dynamic", path=None):
        calls.append((alpha, controller, path))
        if alpha != 0.05:
            raise FileNotFoundError(f"no shipped model for alpha={alpha}")
        return ZeroPolicy(reach=4.2, max_force=40.0)

    fake = types.ModuleType("baselines.policies.trained")
    fake.trained_policy = trained_policy
    monkeypatch.setitem(sys.modules, "baselines.policies.trained", fake)
    res = ev.evaluate("trained", episodes=2, seed=4, alpha=0.05, duration=0.5)
    zero = ev.evaluate("zero", episodes=2, seed=4, alpha=0.05, duration=0.5)
    assert res["operator"] == "trained" and calls == [(0.05, "dynamic", None)]
    assert res["per_episode"] == zero["per_episode"]
    rc = ev.run(_parser().parse_args(["--operator", "trained", "--alpha", "10", "--episodes", "1",
                                      "--duration", "0.05", "--no-progress"]))
    assert rc == 2 and "no trained operator" in capsys.readouterr().err
