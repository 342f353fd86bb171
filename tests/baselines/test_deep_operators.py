"""The deep operators as operator names: ``cmaes``, ``ppo`` and ``sac`` (and ``trained`` with
``algo``) each load their own algorithm's shipped model of the evaluated cell, in the registry,
in ``consensus-env evaluate`` (``--algo``, ``--against``, the paired labels) and in the
benchmark (cells only where the model ships, the model file in the cell's cache key).

The models are tiny real SB3 runs (64 steps) and zero-weight CMA-ES operators, "shipped" into a
temporary ``MODELS_DIR``."""

import hashlib
import json
import shutil

import gymnasium
import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from stable_baselines3 import PPO, SAC  # noqa: E402

from baselines.experiments import benchmark as bm  # noqa: E402
from baselines.experiments import evaluate as ev  # noqa: E402
from baselines.experiments import figures  # noqa: E402
from baselines.policies import registry, trained  # noqa: E402
from baselines.policies.linear import LinearOperator, save_operator  # noqa: E402
from baselines.policies.scripted import PDPolicy  # noqa: E402
from consensus_env.envs import GYM_ID  # noqa: E402

pytestmark = pytest.mark.train

SHORT = dict(duration=2.0, engage_time=1.0, plant="analytic", substeps=1)
DYN = dict(alpha=0.05, controller="dynamic", KI=None)
#: The evaluations of these tests: two random-target episodes of 0.5 s on the analytic plant.
RUN = ["--alpha", "0.05", "--episodes", "2", "--seed", "3", "--target", "random", "--duration", "0.5"]
RUN += ["--plant", "analytic", "--no-progress"]


def _tiny(algo, out, seed):
    """A 64-step SB3 run of ``algo`` at alpha = 0.05 on short analytic episodes; its model.zip."""
    from baselines.training.run import train

    tiny = dict(n_envs=2, eval_episodes=1, n_evals=1, progress=False, batch_size=32, **SHORT)
    if algo == "ppo":
        tiny.update(n_steps=32, normalize_obs=False)
    train(algo, alpha=0.05, timesteps=64, seed=seed, out=out, **tiny)
    return out / "model.zip"


def _zero_cmaes(path, **cell):
    """A zero-weight JSON linear operator over the PD human of the cell: it acts as PD."""
    env = gymnasium.make(GYM_ID, **cell)
    base = PDPolicy.for_env(env)
    env.close()
    return save_operator(path, LinearOperator(np.zeros((2, 9)), np.zeros(2), base=base))


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """Trained once per module: a PPO run and two SAC runs (seeds 0 and 1)."""
    root = tmp_path_factory.mktemp("deep_runs")
    return {
        "ppo": _tiny("ppo", root / "ppo", 0),
        "sac": _tiny("sac", root / "sac", 0),
        "sac_other": _tiny("sac", root / "sac1", 1),
    }


@pytest.fixture
def models(runs, tmp_path, monkeypatch):
    """A models directory: CMA-ES at dynamic alpha 0.05 and 0; PPO at dynamic alpha 0.05 and
    kinematic KI 0; SAC at dynamic alpha 0.05 only."""
    d = tmp_path / "models"
    d.mkdir()
    _zero_cmaes(d / trained.shipped_name("cmaes", "dynamic", 0.05), alpha=0.05)
    _zero_cmaes(d / trained.shipped_name("cmaes", "dynamic", 0.0), alpha=0.0)
    shutil.copy(runs["ppo"], d / trained.shipped_name("ppo", "dynamic", 0.05))
    shutil.copy(runs["ppo"], d / trained.shipped_name("ppo", "kinematic", 0.0, 0.0))
    shutil.copy(runs["sac"], d / trained.shipped_name("sac", "dynamic", 0.05))
    monkeypatch.setattr(trained, "MODELS_DIR", d)
    return d


def _env():
    return gymnasium.make(GYM_ID, alpha=0.05)


def _sac_files(directory):
    """The SAC files of a models directory."""
    return sorted(directory.glob("sac_*"))


# --- the registry -----------------------------------------------------------------------------------
def test_the_registry_names_every_training_algorithm():
    assert registry.TRAINED_ALGOS == trained.ALGOS
    assert registry.operator_names("trained") == ("trained", *trained.ALGOS)
    assert registry.operator_entry("trained").options == ("model", "algo")
    assert all(registry.operator_entry(a).options == ("model",) for a in trained.ALGOS)
    assert registry.operator_names("trained") == tuple(n for n in ev.OPERATORS if n in ("trained", *trained.ALGOS))
    assert bm.DEFAULT_OPERATORS == ("zero", "pd", "proportional", "trained")  # README command 1 unchanged
    names = registry.operator_names("trained")
    assert set(names) <= set(figures._LABELS) and set(names) <= set(figures._COLOURS)


def test_each_name_loads_the_shipped_model_of_its_algorithm(models):
    env = _env()
    try:
        got = {name: registry.make_operator(name, env, cell=DYN) for name in trained.ALGOS}
        with_algo = {a: registry.make_operator("trained", env, cell=DYN, algo=a) for a in trained.ALGOS}
        first = registry.make_operator("trained", env, cell=DYN)
    finally:
        env.close()
    for algo in trained.ALGOS:
        assert got[algo].path == models / trained.shipped_name(algo, "dynamic", 0.05), algo
        assert with_algo[algo].path == got[algo].path, algo
    assert isinstance(got["cmaes"], LinearOperator)
    assert type(got["ppo"].model) is PPO and type(got["sac"].model) is SAC
    assert first.path == got["cmaes"].path  # trained: the first shipped of cmaes, ppo, sac
    # the PPO operator is the file's model: its deterministic action plus the PD base
    obs = np.random.default_rng(0).uniform(-0.5, 0.5, (3, 9)).astype(np.float32)
    direct = PPO.load(models / trained.shipped_name("ppo", "dynamic", 0.05), device="cpu")
    raw = np.stack([direct.predict(o, deterministic=True)[0] for o in obs])
    np.testing.assert_allclose(got["ppo"](obs), np.clip(raw + got["ppo"].base(obs), -1, 1), rtol=0, atol=1e-6)
    # where CMA-ES ships nothing, trained falls through to PPO
    (models / trained.shipped_name("cmaes", "dynamic", 0.05)).unlink()
    env = _env()
    try:
        assert registry.make_operator("trained", env, cell=DYN).path == got["ppo"].path
    finally:
        env.close()


def test_a_missing_model_names_the_algorithm_the_cell_and_the_train_command(models):
    env = _env()
    try:
        with pytest.raises(FileNotFoundError) as e:
            registry.make_operator("sac", env, cell=dict(alpha=0.0, controller="dynamic", KI=None))
        msg = str(e.value)
        assert msg.startswith("operator 'sac': no shipped sac operator for alpha=0 (controller='dynamic')")
        assert "`consensus-env train --algo sac --alpha 0 --timesteps T --seed S --ship`" in msg
        # the cells that do ship for that algorithm, from the directory's file names, and no others
        assert "; sac ships for dynamic alpha = 0.05. Train one" in msg
        assert "ppo" not in msg.split(". Train")[0] and "cmaes" not in msg
        with pytest.raises(FileNotFoundError) as e:
            registry.make_operator("trained", env, cell=dict(alpha=1.0, controller="dynamic", KI=None))
        listed = str(e.value).split(" not in ")[1].split(". Train")[0]
        assert listed.endswith(
            "cmaes ships for dynamic alpha = 0.05, 0; ppo ships for dynamic alpha = 0.05; kinematic KI = 0; "
            "sac ships for dynamic alpha = 0.05"
        )
        for stale in _sac_files(models):
            stale.unlink()
        with pytest.raises(FileNotFoundError, match="; no sac operator ships. Train"):
            registry.make_operator("sac", env, cell=dict(alpha=0.0, controller="dynamic", KI=None))
        with pytest.raises(FileNotFoundError, match="train --algo ppo --alpha 0 --controller kinematic --KI 1 "):
            registry.make_operator("ppo", env, cell=dict(alpha=0.0, controller="kinematic", KI=1.0))
        with pytest.raises(FileNotFoundError, match="train --algo sac --alpha 0 --controller kinematic --KI 0 "):
            registry.make_operator("trained", env, cell=dict(alpha=0.0, controller="kinematic", KI=0.0), algo="sac")
        assert registry.make_operator("ppo", env, cell=dict(alpha=0.0, controller="kinematic", KI=0.0)).path == (
            models / "ppo_kinematic_alpha0_KI0.zip"
        )
    finally:
        env.close()


def test_model_files_of_another_algorithm_and_bad_options_are_refused(models, runs):
    env = _env()
    try:
        mine = registry.make_operator("ppo", env, cell=DYN, model=str(runs["ppo"]))
        assert mine.path == runs["ppo"] and type(mine.model) is PPO
        with pytest.raises(ValueError, match="operator 'ppo' loads ppo models; .* is a sac model"):
            registry.make_operator("ppo", env, cell=DYN, model=str(runs["sac"]))
        with pytest.raises(ValueError, match="is a cmaes model"):
            registry.make_operator("sac", env, cell=DYN, model=str(models / "cmaes_dynamic_alpha0.05.json"))
        with pytest.raises(ValueError, match="not both"):
            registry.make_operator("trained", env, cell=DYN, model=str(runs["ppo"]), algo="ppo")
        with pytest.raises(ValueError, match="algo must be one of"):
            registry.make_operator("trained", env, cell=DYN, algo="dqn")
        with pytest.raises(ValueError, match="takes no option"):
            registry.make_operator("ppo", env, cell=DYN, algo="ppo")
    finally:
        env.close()


# --- consensus-env evaluate ---------------------------------------------------------------------------
def _cli(argv, capsys):
    from consensus_env.cli import main

    rc = main(["evaluate", *argv])
    out = capsys.readouterr()
    return rc, out.out, out.err


def test_evaluate_algo_picks_the_algorithms_model_and_against_pairs_by_name(models, capsys):
    rc, out, _ = _cli(["--operator", "trained", "--algo", "sac", *RUN, "--json"], capsys)
    by_algo = json.loads(out)
    rc2, out, _ = _cli(["--operator", "sac", *RUN, "--json"], capsys)
    by_name = json.loads(out)
    assert rc == rc2 == 0 and by_algo["algo"] == "sac"
    assert by_algo["per_episode"] == by_name["per_episode"]
    assert by_algo["label"] == "trained (sac_dynamic_alpha0.05)" and by_name["label"] == "sac"
    pd = ev.evaluate("pd", seeds=[3, 4], alpha=0.05, target="random", duration=0.5, plant="analytic")
    assert by_name["per_episode"] != pd["per_episode"]  # the SAC model acts, not its PD base alone

    rc, out, _ = _cli(["--operator", "ppo", "--against", "sac", *RUN], capsys)
    assert rc == 0 and "paired difference over the same seeds (ppo - sac, per seed):" in out
    rc, out, _ = _cli(["--operator", "ppo", "--against", "cmaes", *RUN, "--json"], capsys)
    res = json.loads(out)
    assert rc == 0 and (res["paired"]["operator_label"], res["paired"]["reference_label"]) == ("ppo", "cmaes")
    assert res["against"]["per_episode"] == pd["per_episode"]  # the zero-weight CMA-ES operator is PD


def test_evaluate_model_against_trained_labels_the_file_and_the_shipped_model(models, runs, tmp_path, capsys):
    mine = tmp_path / "my_ppo.zip"
    shutil.copy(runs["ppo"], mine)
    rc, out, _ = _cli(["--operator", "trained", "--model", str(mine), "--against", "trained", *RUN], capsys)
    assert rc == 0
    assert "operator my_ppo on the dynamic controller" in out
    assert "operator trained (cmaes_dynamic_alpha0.05) on the dynamic controller" in out
    assert "paired difference over the same seeds (my_ppo - trained (cmaes_dynamic_alpha0.05), per seed):" in out
    assert "trained - trained" not in out
    # the file is the shipped PPO model's bytes: the same episodes as --operator ppo
    rc, out, _ = _cli(["--operator", "ppo", "--model", str(mine), "--against", "ppo", *RUN, "--json"], capsys)
    res = json.loads(out)
    assert rc == 0 and res["per_episode"] == res["against"]["per_episode"]
    assert (res["paired"]["operator_label"], res["paired"]["reference_label"]) == ("my_ppo", "ppo")


@pytest.mark.parametrize(
    "extra, match",
    [
        (["--operator", "pd", "--algo", "ppo"], "algo applies only to operator='trained', got operator='pd'"),
        (["--operator", "sac", "--algo", "ppo"], "algo applies only to operator='trained'"),
        (["--operator", "trained", "--algo", "ppo", "--model", "m.zip"], "give one"),
        (["--operator", "pd", "--model", "m.zip"], "model applies only to the trained operators"),
        (["--operator", "sac", "--alpha", "0"], "operator 'sac': no shipped sac operator for alpha=0"),
    ],
)
def test_evaluate_usage_errors_exit_2_with_one_line(models, capsys, extra, match):
    argv = [*extra, *(["--alpha", "0.05"] if "--alpha" not in extra else []), "--episodes", "1", "--duration", "0.2"]
    rc, out, err = _cli([*argv, "--no-progress"], capsys)
    assert rc == 2 and out == "" and match in err and err.count("\n") == 1


def test_evaluate_refuses_an_unknown_algo(capsys):
    with pytest.raises(SystemExit) as e:
        _cli(["--operator", "trained", "--algo", "dqn", "--alpha", "0.05"], capsys)
    assert e.value.code == 2 and "--algo" in capsys.readouterr().err


# --- the benchmark --------------------------------------------------------------------------------------
def _sha(path):
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_benchmark_grid_has_deep_cells_only_where_their_models_ship(models):
    cells, notes = bm.grid(alphas=(0.05, 0.0), KIs=(0.0,), operators=("pd", "cmaes", "ppo", "sac"))
    have = {(c["controller"], c["alpha"], c["KI"], c["operator"]): c for c in cells}
    assert sorted(k for k in have if k[3] != "pd") == sorted(
        [
            ("dynamic", 0.05, None, "cmaes"),
            ("dynamic", 0.0, None, "cmaes"),
            ("dynamic", 0.05, None, "ppo"),
            ("kinematic", 0.0, 0.0, "ppo"),
            ("dynamic", 0.05, None, "sac"),
        ]
    )
    for (controller, alpha, KI, op), c in have.items():
        if op == "pd":
            assert "model" not in c
            continue
        path = models / trained.shipped_name(op, controller, alpha, KI)
        assert c["model"] == {"file": path.name, "sha256": _sha(path)}
    assert [n.split(":")[0] for n in notes] == ["cmaes operator", "ppo operator", "sac operator"]
    assert notes[2].endswith("none for dynamic alpha = 0, kinematic alpha = 0 KI = 0")
    assert "none for dynamic alpha = 0" in notes[1] and "kinematic" not in notes[1].split("none for")[1]
    # the default operators are unchanged: trained, not the algorithms' names
    default, _ = bm.grid(alphas=(0.05,), KIs=())
    assert [c["operator"] for c in default] == ["zero", "pd", "proportional", "trained"]


def test_benchmark_runs_ppo_and_sac_cells_pairs_them_with_pd_and_recomputes_a_changed_model(
    models, runs, tmp_path, monkeypatch
):
    kw = dict(
        alphas=(0.05, 0.0),
        KIs=(),
        operators=("pd", "ppo", "sac"),
        episodes=2,
        duration=0.5,
        target="random",
        plant="analytic",
        configs=("paper",),
        workers=1,
        progress=False,
        figures=False,
    )
    payload = bm.benchmark(tmp_path / "b", **kw)
    rows = {(r["alpha"], r["operator"]): r for r in payload["rows"]}
    assert sorted(rows) == [(0.0, "pd"), (0.05, "pd"), (0.05, "ppo"), (0.05, "sac")]
    assert rows[(0.05, "ppo")]["model"] == "ppo_dynamic_alpha0.05.zip"
    # each cell is the evaluation of its operator on the cell's settings
    for op in ("ppo", "sac"):
        ref = ev.evaluate(op, episodes=2, seed=0, alpha=0.05, target="random", duration=0.5, plant="analytic")
        assert rows[(0.05, op)]["mean_return"] == ref["mean_return"], op
    paired = payload["summary"]["paired"]
    assert [(p["operator"], p["reference"], p["model"]) for p in paired] == [
        ("ppo", "pd", "ppo_dynamic_alpha0.05.zip"),
        ("sac", "pd", "sac_dynamic_alpha0.05.zip"),
    ]
    checks = payload["summary"]["checks"]
    for p in paired:
        assert checks[f"{p['operator']}_beats_pd_at_alpha_0.05"] == (p["metrics"]["return"]["mean"] > 0)
    assert "At alpha = 0.05 the sac operator earns" in payload["summary"]["text"]
    md = (tmp_path / "b" / "results.md").read_text()
    assert "Trained operators - PD, paired over the same seeds" in md
    assert "| dynamic | 0.05 | - | sac | sac_dynamic_alpha0.05.zip |" in md

    # another SAC model file: only the SAC cell is recomputed, with the new file's hash
    calls = []
    real = bm.run_cell
    monkeypatch.setattr(bm, "run_cell", lambda s: calls.append(bm.cell_name(s)) or real(s))
    shutil.copy(runs["sac_other"], models / "sac_dynamic_alpha0.05.zip")
    again = bm.benchmark(tmp_path / "b", **kw)
    assert calls == ["dynamic_alpha-0.05_sac"]
    stored = json.loads((tmp_path / "b" / "cells" / "dynamic_alpha-0.05_sac.json").read_text())
    assert stored["settings"]["model"]["sha256"] == _sha(runs["sac_other"]) != _sha(runs["sac"])
    assert [r["mean_return"] for r in again["rows"] if r["operator"] == "ppo"] == [rows[(0.05, "ppo")]["mean_return"]]
