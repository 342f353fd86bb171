"""baselines.experiments.evaluate: the metrics, their agreement with single envs, the theory's ordering, the CLI."""

import argparse
import json
import math
import statistics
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

SUMMARY_KEYS = [
    "mean_return",
    "std_return",
    "mean_effort_l2",
    "std_effort_l2",
    "mean_effort_l1",
    "std_effort_l1",
    "mean_final_distance",
    "std_final_distance",
    "mean_shift",
    "std_shift",
    "gain",
    "std_gain",
]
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
    rc = main(
        [
            "evaluate",
            "--operator",
            "pd",
            "--alpha",
            "0.05",
            "--episodes",
            "2",
            "--seed",
            "3",
            "--duration",
            "1",
            "--json",
            "--no-progress",
        ]
    )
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
    rc = main(
        [
            "evaluate",
            "--operator",
            "proportional",
            "--alpha",
            "0",
            "--controller",
            "kinematic",
            "--KI",
            "1",
            "--episodes",
            "1",
            "--seed",
            "0",
            "--duration",
            "0.5",
            "--no-progress",
        ]
    )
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
        rows.append(
            dict(
                seed=seed + k,
                ret=ret,
                e2=e2,
                e1=info["effort_l1"],
                dist=info["distance"],
                shift=info["shift_norm"],
                gain=info["shift_norm"] / math.sqrt(e2) if e2 > 0 else None,
                status=info["status"],
                target=list(info["target"]),
            )
        )
        env.close()
    return rows


@pytest.mark.parametrize("operator, cls", [("pd", PDPolicy), ("callable", ProportionalPolicy)])
def test_evaluate_equals_a_loop_over_single_envs(operator, cls):
    kwargs = dict(alpha=0.05, target="random", duration=1.5)
    ref = _single_env_loop(cls.for_env, episodes=3, seed=11, **kwargs)
    if operator == "callable":
        env = gymnasium.make_vec(GYM_ID, num_envs=1, vectorization_mode="vector_entry_point", **kwargs)
        operator = cls.for_env(env)
    # num_envs=2: a chunk of two worlds, then one of one; the numbers must not depend on it
    res = ev.evaluate(operator, episodes=3, seed=11, num_envs=2, **kwargs)
    assert len({tuple(r["target"]) for r in ref}) == 3  # random targets: the seeds matter
    for e, r in zip(res["per_episode"], ref, strict=True):
        assert e["seed"] == r["seed"] and e["target"] == r["target"] and e["status"] == r["status"]
        assert e["return"] == r["ret"] and e["effort_l2"] == r["e2"] and e["effort_l1"] == r["e1"]
        assert e["final_distance"] == r["dist"] and e["shift"] == r["shift"] and e["gain"] == r["gain"]
    for key, col in (
        ("return", "ret"),
        ("effort_l2", "e2"),
        ("effort_l1", "e1"),
        ("final_distance", "dist"),
        ("shift", "shift"),
    ):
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


@pytest.mark.parametrize(
    "kwargs, name",
    [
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
    ],
)
def test_invalid_arguments_raise_value_error_naming_them(kwargs, name):
    args = dict(operator="pd", episodes=1, seed=0, duration=0.05)
    args.update(kwargs)
    op = args.pop("operator")
    with pytest.raises(ValueError, match=name):
        ev.evaluate(op, **args)


def test_bad_operator_output_shape_is_an_error():
    with pytest.raises(ValueError, match="shape"):
        ev.evaluate(lambda obs: np.zeros(2), episodes=2, seed=0, duration=0.05)


@pytest.mark.parametrize(
    "argv, name",
    [
        (["--operator", "pd", "--alpha", "-1"], "--alpha"),
        (["--operator", "pd", "--alpha", "abc"], "--alpha"),
        (["--operator", "human", "--alpha", "1"], "--operator"),
        (["--operator", "pd", "--alpha", "1", "--episodes", "0"], "--episodes"),
        (["--operator", "pd", "--alpha", "1", "--seed", "-2"], "--seed"),
        (["--operator", "pd", "--alpha", "1", "--target", "1,2,3"], "--target"),
        (["--operator", "pd", "--alpha", "1", "--duration", "0"], "--duration"),
        (["--alpha", "1"], "--operator"),
        (["--operator", "pd", "--weights", "effort=-1"], "weights['effort']"),
        (["--operator", "pd", "--weights", "nope=1"], "nope"),
        (["--operator", "pd", "--weights", "effort=1,effort=2"], "--weights"),
        (["--operator", "pd", "--weights", "effort"], "--weights"),
    ],
)
def test_cli_rejects_bad_arguments(argv, name, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["evaluate"] + argv)
    assert exc.value.code == 2
    assert name in capsys.readouterr().err


def test_cli_ki_with_dynamic_controller_is_a_usage_error(capsys):
    rc = ev.run(
        _parser().parse_args(
            ["--operator", "pd", "--alpha", "1", "--KI", "10", "--episodes", "1", "--duration", "0.05", "--no-progress"]
        )
    )
    assert rc == 2 and "KI" in capsys.readouterr().err


def test_trained_operator_without_the_trained_policies_exits_with_a_clear_message(monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "baselines.policies.trained", None)  # import now raises ImportError
    with pytest.raises(ImportError, match="baselines.policies.trained"):
        ev.evaluate("trained", episodes=1, seed=0, duration=0.05)
    rc = ev.run(
        _parser().parse_args(
            ["--operator", "trained", "--alpha", "0.05", "--episodes", "1", "--duration", "0.05", "--no-progress"]
        )
    )
    assert rc == 2
    err = capsys.readouterr().err
    assert "baselines.policies.trained" in err and "train" in err


def test_trained_operator_goes_through_trained_policy(monkeypatch, capsys):
    calls = []

    def trained_policy(alpha, controller="dynamic", path=None, *, KI=None, algo=None):
        calls.append((alpha, controller, path, KI))
        if alpha != 0.05 and controller == "dynamic":
            raise FileNotFoundError(f"no shipped model for alpha={alpha}")
        return ZeroPolicy(reach=4.2, max_force=40.0)

    fake = types.ModuleType("baselines.policies.trained")
    fake.trained_policy = trained_policy
    monkeypatch.setitem(sys.modules, "baselines.policies.trained", fake)
    res = ev.evaluate("trained", episodes=2, seed=4, alpha=0.05, duration=0.5)
    zero = ev.evaluate("zero", episodes=2, seed=4, alpha=0.05, duration=0.5)
    assert res["operator"] == "trained" and calls == [(0.05, "dynamic", None, None)]
    assert res["per_episode"] == zero["per_episode"]
    # a kinematic cell names its KI: the one given, or the scenario's default 10
    calls.clear()
    ev.evaluate("trained", episodes=1, seed=0, alpha=0.0, controller="kinematic", KI=1.0, duration=0.05)
    ev.evaluate("trained", episodes=1, seed=0, alpha=0.0, controller="kinematic", duration=0.05)
    assert calls == [(0.0, "kinematic", None, 1.0), (0.0, "kinematic", None, 10.0)]
    rc = ev.run(
        _parser().parse_args(
            ["--operator", "trained", "--alpha", "10", "--episodes", "1", "--duration", "0.05", "--no-progress"]
        )
    )
    assert rc == 2 and "operator 'trained': no shipped model for alpha=10" in capsys.readouterr().err


def _zero_linear_operator(path, **env_kwargs):
    """A JSON linear operator with zero weights over the PD base of the env's settings: it is PD."""
    from baselines.policies.linear import LinearOperator, save_operator

    env = gymnasium.make(GYM_ID, **env_kwargs)
    base = PDPolicy.for_env(env)
    env.close()
    assert base.max_force == 40.0
    return save_operator(path, LinearOperator(np.zeros((2, 9)), np.zeros(2), base=base))


def test_a_zero_weight_linear_operator_is_pd_and_kinematic_cells_load_their_own_model(tmp_path, monkeypatch):
    """operator 'trained' finds the shipped model of the kinematic cell (alpha, KI) and not another
    one; a zero-weight residual over PD acts exactly as PD (paired differences exactly 0)."""
    from baselines.policies import trained

    models = tmp_path / "models"
    models.mkdir()
    kin = dict(alpha=0.0, controller="kinematic", KI=1.0)
    _zero_linear_operator(models / trained.shipped_name("cmaes", "kinematic", 0.0, 1.0), **kin)
    monkeypatch.setattr(trained, "MODELS_DIR", models)
    run = dict(episodes=2, seed=3, target="random", duration=1.0, **kin)
    res = ev.evaluate("trained", **run)
    pd = ev.evaluate("pd", **run)
    assert res["per_episode"] == pd["per_episode"]
    paired = ev.paired_difference(res, pd, metrics=tuple(ev.BETTER))
    for m, d in paired["metrics"].items():
        assert d["differences"] == [0.0, 0.0] and d["mean"] == 0.0 and d["ci95"] == [0.0, 0.0], m
    # another KI of the same controller has no model: the lookup used KI
    with pytest.raises(FileNotFoundError, match="KI=0"):
        ev.evaluate("trained", **{**run, "KI": 0.0})
    with pytest.raises(FileNotFoundError, match="KI=10"):
        ev.evaluate("trained", **{**run, "KI": None})  # the scenario's default KI = 10
    # the file itself, named by model=, in a dynamic cell
    path = _zero_linear_operator(tmp_path / "mine.json", alpha=0.05)
    a = ev.evaluate("trained", model=str(path), episodes=1, seed=0, alpha=0.05, duration=0.5)
    b = ev.evaluate("pd", episodes=1, seed=0, alpha=0.05, duration=0.5)
    assert a["per_episode"] == b["per_episode"] and a["model"] == str(path)


# --- the paired comparison ------------------------------------------------------------------------
def _fake_result(operator, seeds, **metrics):
    per = [{"seed": s, "target": [2.6, 0.9], **{m: v[i] for m, v in metrics.items()}} for i, s in enumerate(seeds)]
    return {"operator": operator, "seeds": list(seeds), "per_episode": per}


def test_paired_difference_of_an_operator_with_itself_is_exactly_zero():
    res = ev.evaluate("pd", episodes=3, seed=5, alpha=0.05, target="random", duration=0.5)
    assert res["std_return"] > 0  # the seeds differ, so zero differences are not a coincidence
    p = ev.paired_difference(res, res)
    assert p["operator"] == p["reference"] == "pd" and p["n"] == 3 and p["seeds"] == [5, 6, 7]
    assert list(p["metrics"]) == list(ev.PAIRED_METRICS) == ["return", "effort_l2", "final_distance"]
    for m, d in p["metrics"].items():
        assert d["differences"] == [0.0] * 3 and d["mean"] == 0.0 and d["std"] == 0.0, m
        assert d["ci95"] == [0.0, 0.0] and d["n"] == 3
        assert (d["better"], d["worse"], d["ties"]) == (0, 0, 3)
    json.dumps(p, allow_nan=False)


def test_paired_difference_matches_the_closed_form_t_interval():
    """Differences 1, 2, 4, 5 (and their negatives): mean 3, s = sqrt(10/3), t_{0.975, 3} =
    3.18244630528..., CI = 3 -/+ t s / 2; higher return is better, lower effort and distance."""
    seeds = [0, 1, 2, 3]
    ref = _fake_result("pd", seeds, **{"return": [0.0] * 4, "effort_l2": [10.0] * 4, "final_distance": [1.0] * 4})
    res = _fake_result(
        "trained",
        seeds,
        **{"return": [1.0, 2.0, 4.0, 5.0], "effort_l2": [9.0, 8.0, 6.0, 15.0], "final_distance": [1.0, 1.5, 0.5, 1.0]},
    )
    p = ev.paired_difference(res, ref)
    d = p["metrics"]["return"]
    s = math.sqrt(10 / 3)
    assert statistics.stdev([1.0, 2.0, 4.0, 5.0]) == pytest.approx(s)
    half = 3.182446305284263 * s / 2
    assert d["mean"] == 3.0 and d["n"] == 4
    assert d["std"] == pytest.approx(statistics.pstdev([1.0, 2.0, 4.0, 5.0]), rel=1e-12)
    assert d["ci95"] == pytest.approx([3.0 - half, 3.0 + half], rel=1e-10)
    assert (d["better"], d["worse"], d["ties"], d["direction"]) == (4, 0, 0, 1)
    e = p["metrics"]["effort_l2"]
    assert e["differences"] == [-1.0, -2.0, -4.0, 5.0] and e["mean"] == -0.5
    assert (e["better"], e["worse"], e["ties"], e["direction"]) == (3, 1, 0, -1)
    f = p["metrics"]["final_distance"]
    assert (f["better"], f["worse"], f["ties"]) == (1, 1, 2)
    text = ev.format_paired(p)
    lo, hi = d["ci95"]
    assert f"trained - pd: return +3 [{lo:.4g}, {hi:.4g}] (t 95 %, 4 paired seeds), better on 4/4" in text
    # one seed: the mean difference, no interval
    one = ev.paired_difference(
        _fake_result("a", [7], **{"return": [2.0]}), _fake_result("b", [7], **{"return": [0.5]}), metrics=("return",)
    )
    assert one["metrics"]["return"]["mean"] == 1.5 and one["metrics"]["return"]["ci95"] is None
    assert "return +1.5 [n/a] (t 95 %, 1 paired seed), better on 1/1" in ev.format_paired(one)


def test_paired_difference_refuses_unpaired_results():
    a = _fake_result("a", [0, 1], **{"return": [1.0, 2.0]})
    with pytest.raises(ValueError, match=r"same seeds.*\[0, 1\].*\[1, 0\]"):
        ev.paired_difference(a, _fake_result("b", [1, 0], **{"return": [1.0, 2.0]}), metrics=("return",))
    with pytest.raises(ValueError, match="same seeds"):
        ev.paired_difference(a, _fake_result("b", [0], **{"return": [1.0]}), metrics=("return",))
    moved = _fake_result("b", [0, 1], **{"return": [1.0, 2.0]})
    moved["per_episode"][1]["target"] = [1.0, 1.0]
    with pytest.raises(ValueError, match="seed 1 has target"):
        ev.paired_difference(a, moved, metrics=("return",))
    for bad in (("gain",), ("return", "return"), (), "return"):
        with pytest.raises(ValueError, match="metrics"):
            ev.paired_difference(a, a, metrics=bad)
    with pytest.raises(ValueError, match="reference must be a result of evaluate"):
        ev.paired_difference(a, {"return": 1.0})


def test_cli_against_evaluates_both_on_the_same_seeds_and_reports_the_paired_difference(tmp_path, capsys):
    argv = ["evaluate", "--operator", "proportional", "--against", "pd", "--alpha", "0.05", "--episodes", "2"]
    argv += ["--seed", "4", "--target", "random", "--duration", "0.5", "--no-progress"]
    out = tmp_path / "eval.json"
    assert main(argv + ["--json", "--out", str(out)]) == 0
    res = _no_nan(capsys.readouterr().out)
    assert res == json.loads(out.read_text())
    assert res["operator"] == "proportional" and res["against"]["operator"] == "pd"
    assert res["seeds"] == res["against"]["seeds"] == [4, 5]
    pd = ev.evaluate("pd", episodes=2, seed=4, alpha=0.05, target="random", duration=0.5)
    assert res["against"]["per_episode"] == pd["per_episode"]
    own = {k: v for k, v in res.items() if k not in ("against", "paired")}
    assert res["paired"] == ev.paired_difference(own, pd)
    assert main(argv) == 0
    text = capsys.readouterr().out
    assert "operator proportional" in text and "operator pd" in text
    d = res["paired"]["metrics"]["return"]
    assert f"proportional - pd: return {d['mean']:+.4g} [{d['ci95'][0]:.4g}, {d['ci95'][1]:.4g}]" in text
    assert "(t 95 %, 2 paired seeds), better on" in text
    with pytest.raises(SystemExit):
        main(argv[:4] + ["human"] + argv[5:])
    assert "--against" in capsys.readouterr().err


# --- failures, confidence intervals, plant, output file ---------------------------------------------
FAILING = dict(engage_time=0.5, duration=0.5, max_force=1e5)  # a full push makes the loop diverge at once


def _push(obs):
    return np.ones((len(obs), 2), dtype=np.float32)


def test_failed_episodes_end_terminated_and_are_counted_with_their_price():
    """A push that breaks the loop ends the episode (terminated, not at the time limit); the
    evaluation counts it as a failure, keeps the env's price in the return and agrees with a
    single-env loop that stops at terminated or truncated."""
    res = ev.evaluate(_push, episodes=2, seed=5, alpha=0.05, **FAILING)
    assert res["failures"] == 2 and res["all_ok"] is False
    env = gymnasium.make(GYM_ID, alpha=0.05, **FAILING)
    for e in res["per_episode"]:
        obs, _ = env.reset(seed=e["seed"])
        ret, steps, terminated, truncated = 0.0, 0, False, False
        while not (terminated or truncated):
            obs, r, terminated, truncated, info = env.step(np.ones(2, dtype=np.float32))
            ret += r
            steps += 1
        assert terminated and info["failed"] is True
        assert e["failed"] is True and e["status"] == info["status"] != "ok"
        assert e["failure_price"] == info["failure_price"] > 0
        assert e["return"] == ret == info["return"]
        assert e["time"] == pytest.approx(steps * 0.05) and steps < 10  # ended before the time limit
    calm = ev.evaluate("zero", episodes=2, seed=5, alpha=0.05, **FAILING)
    assert calm["failures"] == 0 and all(
        e["failed"] is False and e["failure_price"] == 0.0 for e in calm["per_episode"]
    )


def test_failures_in_the_cli_json(capsys):
    rc = main(
        [
            "evaluate",
            "--operator",
            "zero",
            "--alpha",
            "0.05",
            "--episodes",
            "1",
            "--duration",
            "0.5",
            "--json",
            "--no-progress",
        ]
    )
    res = _no_nan(capsys.readouterr().out)
    assert rc == 0 and res["failures"] == 0 and res["per_episode"][0]["failed"] is False


def _t_closed_form(p, df):
    """Closed forms of Student's t quantile for 1, 2 and 4 degrees of freedom."""
    if df == 1:
        return math.tan(math.pi * (p - 0.5))
    if df == 2:
        return (2 * p - 1) / math.sqrt(2 * p * (1 - p))
    a = 4 * p * (1 - p)
    q = math.cos(math.acos(math.sqrt(a)) / 3) / math.sqrt(a)
    return 2 * math.sqrt(q - 1)


@pytest.mark.parametrize("df", [1, 2, 4])
@pytest.mark.parametrize("p", [0.975, 0.9, 0.995])
def test_t_quantile_matches_closed_forms(p, df):
    assert ev.t_quantile(p, df) == pytest.approx(_t_closed_form(p, df), rel=1e-10)


def test_t_quantile_falls_toward_the_normal_quantile():
    import statistics

    qs = [ev.t_quantile(0.975, df) for df in (1, 2, 3, 5, 10, 30, 100, 1000, 20_000)]
    assert all(b < a for a, b in zip(qs, qs[1:]))
    z = statistics.NormalDist().inv_cdf(0.975)
    assert qs[-1] == pytest.approx(z, rel=1e-12) and qs[-2] == pytest.approx(z, rel=2e-3)
    for bad in (dict(p=0.4, df=3), dict(p=1.0, df=3), dict(p=0.975, df=0)):
        with pytest.raises(ValueError, match="p|df"):
            ev.t_quantile(**bad)


def test_ci95_is_the_t_interval_of_every_reported_mean():
    """Random targets make the episodes differ; each ci95 is mean -/+ t s / sqrt(n) with the
    closed-form t quantile of n - 1 = 2 degrees of freedom; one episode gives None."""
    res = ev.evaluate("pd", episodes=3, seed=21, alpha=0.05, target="random", duration=1.0)
    t = _t_closed_form(0.975, 2)
    per = res["per_episode"]
    for m in ev.METRICS:
        vals = np.array([e[m] for e in per])
        half = t * vals.std(ddof=1) / math.sqrt(3)
        assert half > 0, m
        np.testing.assert_allclose(res[f"ci95_{m}"], [vals.mean() - half, vals.mean() + half], rtol=1e-9, atol=1e-15)
        assert res[f"ci95_{m}"][0] < res[f"mean_{m}"] < res[f"ci95_{m}"][1]
    gains = np.array([e["gain"] for e in per])
    half = t * gains.std(ddof=1) / math.sqrt(3)
    np.testing.assert_allclose(res["ci95_gain"], [gains.mean() - half, gains.mean() + half], rtol=1e-9)
    one = ev.evaluate("pd", episodes=1, seed=21, alpha=0.05, target="random", duration=1.0)
    assert all(one[f"ci95_{m}"] is None for m in ev.METRICS) and one["ci95_gain"] is None
    json.dumps(res, allow_nan=False)
    assert "95% t confidence interval" in ev.format_summary(res)


def test_seeds_name_the_episodes():
    a = ev.evaluate("pd", seeds=[7, 3], alpha=0.05, target="random", duration=0.5)
    b = ev.evaluate("pd", episodes=1, seed=3, alpha=0.05, target="random", duration=0.5)
    assert a["seeds"] == [7, 3] and a["seed"] == 7 and a["episodes"] == 2
    assert a["per_episode"][1] == b["per_episode"][0]
    for kwargs in (dict(seeds=[1], episodes=1), dict(seeds=[]), dict(seeds=[-1]), dict(seeds="12"), dict()):
        with pytest.raises(ValueError, match="seed|episodes"):
            ev.evaluate("pd", alpha=0.05, duration=0.05, **kwargs)


def test_several_operators_run_the_parallel_env():
    """operators= runs the PettingZoo env, every agent through the policy; the episode's numbers
    are the agents' means (checked against a direct loop)."""
    ops = {"operator_0": 0, "operator_3": 3}
    res = ev.evaluate("pd", seeds=[4], operators=ops, alpha=0.05, duration=0.5)
    env = consensus_env.parallel_env(operators=ops, alpha=0.05, duration=0.5, target=ev.PAPER_TARGET)
    pd = PDPolicy.for_env(env)
    obs, _ = env.reset(seed=4)
    ret = np.zeros(2)
    while env.agents:
        obs, rew, term, trunc, info = env.step({a: pd(obs[a]) for a in ops})
        ret += [rew[a] for a in ops]
    e = res["per_episode"][0]
    assert e["return"] == pytest.approx(ret.mean(), rel=1e-12)
    assert e["effort_l2"] == pytest.approx(np.mean([info[a]["effort_l2"] for a in ops]), rel=1e-12)
    assert set(e["target"]) == set(ops) and res["operators"] == ops


def test_plant_goes_to_the_scenario():
    kw = dict(episodes=1, seed=0, alpha=0.05, duration=0.5)
    default = ev.evaluate("pd", **kw)
    pymunk = ev.evaluate("pd", plant="pymunk", **kw)
    assert default["plant"] == pymunk["plant"] == "pymunk" and default["per_episode"] == pymunk["per_episode"]
    with pytest.raises(ValueError, match="plant"):
        ev.evaluate("pd", plant="clay", **kw)


def test_analytic_plant_through_the_cli(capsys):
    pytest.importorskip("consensus_env.plants.analytic")
    rc = main(
        [
            "evaluate",
            "--operator",
            "pd",
            "--alpha",
            "0.05",
            "--episodes",
            "1",
            "--duration",
            "0.5",
            "--plant",
            "analytic",
            "--json",
            "--no-progress",
        ]
    )
    res = _no_nan(capsys.readouterr().out)
    assert rc == 0 and res["plant"] == "analytic" and res["all_ok"]


def test_cli_plant_choices_come_from_the_registry(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["evaluate", "--operator", "pd", "--alpha", "1", "--plant", "clay"])
    assert exc.value.code == 2 and "--plant" in capsys.readouterr().err


def test_cli_out_writes_the_json_and_rejects_a_directory(tmp_path, capsys):
    out = tmp_path / "res" / "eval.json"
    out.parent.mkdir()
    stale = out.parent / f".{out.name}.abc123.tmp"  # left by a killed writer of this file
    other = out.parent / ".someone-else.tmp"
    stale.write_text("half")
    other.write_text("keep")
    argv = ["evaluate", "--operator", "zero", "--alpha", "1", "--episodes", "1", "--duration", "0.05", "--no-progress"]
    assert main(argv + ["--out", str(out)]) == 0
    assert json.loads(out.read_text())["operator"] == "zero"
    assert not stale.exists() and other.exists()
    capsys.readouterr()
    assert main(argv + ["--out", str(tmp_path)]) == 2  # an existing directory
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--out" in err and "directory" in err


def test_cli_model_that_is_not_an_sb3_zip_is_one_line(tmp_path, capsys):
    import zipfile

    bad = tmp_path / "not_a_model.zip"
    with zipfile.ZipFile(bad, "w") as zf:
        zf.writestr("hello.txt", "hi")
    rc = main(
        [
            "evaluate",
            "--operator",
            "trained",
            "--alpha",
            "0.05",
            "--model",
            str(bad),
            "--episodes",
            "1",
            "--duration",
            "0.05",
            "--no-progress",
        ]
    )
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and str(bad) in err and "not an SB3 model" in err


def test_cli_weights_are_the_envs_weights_option(capsys):
    """``--weights effort=4e-3`` is ``weights={"effort": 4e-3}``: each episode's return is
    -(tracking cost + 4e-3 effort), recomputed here from the default-weight run of the same seeds."""
    import json

    from consensus_env.rewards import default_weights

    w_effort = default_weights()["effort"]
    argv = ["evaluate", "--operator", "pd", "--alpha", "0.05", "--episodes", "2", "--duration", "2"]
    argv += ["--plant", "analytic", "--json", "--no-progress"]
    runs = {}
    for label, extra in (("default", []), ("heavy", ["--weights", "effort=4e-3"])):
        assert main([*argv, *extra]) == 0
        runs[label] = json.loads(capsys.readouterr().out)["per_episode"]
    for d, h in zip(runs["default"], runs["heavy"]):
        assert h["effort_l2"] == d["effort_l2"]  # the operator is the same; only the price of effort moves
        track = d["return"] + w_effort * d["effort_l2"]
        assert h["return"] == pytest.approx(track - 4e-3 * d["effort_l2"], rel=1e-12, abs=1e-12)
