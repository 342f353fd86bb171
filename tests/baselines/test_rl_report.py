"""consensus-env rl-report: training runs aggregated with rliable.  On runs with known scores the
point estimates are their closed forms (the interquartile mean, the probability of improvement,
the run-score distribution), the intervals contain them and are seeded; on real tiny training
runs the command writes its report from a relative path, twice into the same directory."""

from __future__ import annotations

import csv
import json
import os

import numpy as np
import pytest

pytest.importorskip("rliable")

from baselines.training import report as rep  # noqa: E402
from consensus_env.cli import main  # noqa: E402

STEPS = (0, 100, 200)


def _write_run(path, algo, alpha, seed, final, pd, curve=None):
    """A run directory in the layout consensus-env train writes (the fields the report reads)."""
    path.mkdir(parents=True)
    curve = [pd, (pd + final) / 2, final] if curve is None else curve
    settings = {
        "config": {"algo": algo, "controller": "dynamic", "alpha": alpha, "KI": None, "seed": seed},
        "final_eval": {"mean_return": final},
        "pd_reference": {"mean_return": pd},
        "train_seconds": 10.0,
        "timesteps_done": STEPS[-1],
    }
    (path / "settings.json").write_text(json.dumps(settings))
    with open(path / "learning_curve.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["timesteps", "mean_return"])
        w.writerows(zip(STEPS, curve))


def _iqm(x):
    x = np.sort(np.ravel(x))
    q = x.size // 4
    return x[q : x.size - q].mean()


def _poi(x, y):  # rliable's definition: per task P(X > Y) + P(X = Y) / 2 over run pairs, averaged
    return np.mean([np.mean((a[:, None] > b[None, :]) + 0.5 * (a[:, None] == b[None, :])) for a, b in zip(x.T, y.T)])


@pytest.fixture
def runs(tmp_path):
    rng = np.random.default_rng(7)
    known = {"ppo": rng.normal(0.3, 0.5, (4, 2)), "sac": rng.normal(-0.1, 0.5, (4, 2))}
    pd = -3.0
    for algo, s in known.items():
        for t, alpha in enumerate((0.05, 1.0)):
            for i in range(4):
                _write_run(tmp_path / f"{algo}_{alpha}_{i}", algo, alpha, i, pd + s[i, t], pd)
    return tmp_path, known


def test_point_estimates_are_their_closed_forms_and_intervals_are_seeded(runs):
    root, known = runs
    r = rep.report(rep.load_runs([root]), reps=500, seed=3)
    assert r["tasks"] == ["dynamic alpha=0.05", "dynamic alpha=1"] and r["runs_per_task"] == 4
    zero = np.zeros((4, 2))
    for algo, s in {**known, "pd": zero}.items():
        agg = r["aggregates"][algo]
        assert agg["iqm"]["value"] == pytest.approx(_iqm(s), abs=1e-12)
        assert agg["mean"]["value"] == pytest.approx(s.mean(), abs=1e-12)
        for k in ("iqm", "mean", "median"):
            lo, hi = agg[k]["ci95"]
            assert lo <= agg[k]["value"] + 1e-12 and agg[k]["value"] <= hi + 1e-12
    for x, y in (("ppo", "sac"), ("sac", "ppo"), ("ppo", "pd"), ("pd", "sac")):
        sx, sy = ({**known, "pd": zero}[k] for k in (x, y))
        assert r["probability_of_improvement"][f"{x} > {y}"]["value"] == pytest.approx(_poi(sx, sy), abs=1e-12)
    prof = r["performance_profile"]
    for algo, s in known.items():
        assert prof[algo]["fraction"] == pytest.approx([np.mean(s > t) for t in prof["tau"]], abs=1e-12)
    curves = r["learning_curves"]
    assert curves["ppo"]["steps"] == list(STEPS)
    assert curves["ppo"]["iqm"][-1] == pytest.approx(_iqm(known["ppo"]), abs=1e-12)  # the last eval is final
    assert curves["ppo"]["wall_seconds"] == pytest.approx([0.0, 5.0, 10.0])
    again = rep.report(rep.load_runs([root]), reps=500, seed=3)
    assert again["aggregates"] == r["aggregates"] and again["performance_profile"] == r["performance_profile"]
    assert "P(ppo > pd)" in rep.format_markdown(r)


def test_one_run_per_cell_says_its_intervals_are_points(tmp_path):
    """With one run per cell the stratified bootstrap has nothing to resample: the intervals are
    the point estimates, and the report says so (a run per cell more and it does not)."""
    for algo, final in (("ppo", -2.5), ("sac", -2.9)):
        for alpha in (0.05, 1.0):
            _write_run(tmp_path / f"{algo}_{alpha}", algo, alpha, 1, final + alpha, -3.0 + alpha)
    r = rep.report(rep.load_runs([tmp_path]), reps=200, seed=0)
    assert r["runs_per_task"] == 1 and r["note"] == rep.SINGLE_RUN_NOTE
    for agg in r["aggregates"].values():
        assert agg["mean"]["ci95"] == pytest.approx([agg["mean"]["value"]] * 2, abs=1e-12)
    assert rep.SINGLE_RUN_NOTE in rep.format_markdown(r)
    for algo, final in (("ppo", -2.4), ("sac", -2.8)):
        for alpha in (0.05, 1.0):
            _write_run(tmp_path / f"{algo}_{alpha}_2", algo, alpha, 2, final + alpha, -3.0 + alpha)
    two = rep.report(rep.load_runs([tmp_path]), reps=200, seed=0)
    assert two["runs_per_task"] == 2 and two["note"] is None and rep.SINGLE_RUN_NOTE not in rep.format_markdown(two)


def test_bad_inputs_name_what_is_wrong(runs, tmp_path_factory):
    root, _ = runs
    lonely = tmp_path_factory.mktemp("lonely")
    _write_run(lonely / "a2c", "a2c", 0.05, 0, -2.0, -3.0)
    with pytest.raises(ValueError, match="a2c on dynamic alpha=1"):
        rep.score_matrices(rep.load_runs([root, lonely]))
    empty = tmp_path_factory.mktemp("empty")
    with pytest.raises(ValueError, match=str(empty)):
        rep.load_runs([empty])
    (lonely / "a2c" / "settings.json").write_text("{}")
    with pytest.raises(ValueError, match="a2c"):
        rep.load_run(lonely / "a2c")
    with pytest.raises(ValueError, match="reps"):
        rep.report(rep.load_runs([root]), reps=10)
    other = tmp_path_factory.mktemp("other")  # CMA-ES and PPO evaluate at their own steps: allowed
    for t, alpha in enumerate((0.05, 1.0)):
        _write_run(other / f"es_{t}", "cmaes", alpha, 0, -2.5, -3.0)
    for name in ("es_0", "es_1"):
        path = other / name / "learning_curve.csv"
        path.write_text(path.read_text().replace("\n100,", "\n150,"))
    r = rep.report(rep.load_runs([root, other]), reps=200)
    assert r["learning_curves"]["cmaes"]["steps"] == [0, 150, 200] and r["learning_curves"]["ppo"]["steps"] == list(
        STEPS
    )
    bad = other / "es_1" / "learning_curve.csv"  # one of an algorithm's runs at other steps: refused
    bad.write_text(bad.read_text().replace("\n150,", "\n160,"))
    with pytest.raises(ValueError, match="other steps"):
        rep.score_matrices(rep.load_runs([root, other]))


@pytest.mark.train
def test_cli_on_real_training_runs_from_another_directory(tmp_path, monkeypatch, capsys):
    pytest.importorskip("stable_baselines3")
    monkeypatch.chdir(tmp_path)
    tiny = ["--timesteps", "256", "--n-envs", "2", "--n-steps", "64", "--batch-size", "64"]
    tiny += ["--eval-episodes", "2", "--n-evals", "1", "--no-progress"]
    for seed in (1, 2):
        assert (
            main(["train", "--algo", "ppo", "--alpha", "0.05", "--seed", str(seed), *tiny, "--out", f"runs/s{seed}"])
            == 0
        )
    os.mkdir("elsewhere")
    monkeypatch.chdir("elsewhere")
    for _ in range(2):  # a second run into the same directory
        assert main(["rl-report", "../runs", "--out", "../report", "--reps", "200"]) == 0
    out = capsys.readouterr().out
    assert "IQM" in out and "P(ppo > pd)" in out
    data = json.loads((tmp_path / "report" / "report.json").read_text())
    scores = np.array(data["scores"]["ppo"])
    for i, seed in enumerate(data["kept_seeds"]["ppo"]["dynamic alpha=0.05"]):
        s = json.loads((tmp_path / "runs" / f"s{seed}" / "settings.json").read_text())
        assert scores[i, 0] == s["final_eval"]["mean_return"] - s["pd_reference"]["mean_return"]
    for f in ("report.md", "performance_profile.png", "learning_curves.png"):
        assert (tmp_path / "report" / f).stat().st_size > 0
    assert main(["rl-report", "../nowhere", "--out", "../r2"]) == 2
