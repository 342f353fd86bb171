"""The PPO and SAC operators of every cell: the frontier grid with ``algo="ppo"|"sac"`` (plain
``consensus-env train`` runs, accepted against PD, shipped only when accepted), and the shipped
deep operators (their recorded acceptance, their reproducible final evaluation)."""

from __future__ import annotations

import json
import shlex
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from baselines.experiments.benchmark import ALPHAS, KIS  # noqa: E402
from baselines.experiments.evaluate import evaluate  # noqa: E402
from baselines.policies import trained as trained_mod  # noqa: E402
from baselines.policies.trained import read_metadata, shipped_models, shipped_name, trained_policy  # noqa: E402
from baselines.training import frontier as fr  # noqa: E402
from baselines.training.config import TRAIN_SEED_LOW, TrainConfig  # noqa: E402

SWEEP = [("dynamic", float(a), None) for a in ALPHAS] + [("kinematic", 0.0, float(k)) for k in KIS]


def test_a_deep_grid_run_is_the_plain_train_command():
    """With the training plant's defaults a PPO or SAC run of the grid is exactly what
    ``consensus-env train --algo A --alpha X --timesteps T --seed S`` trains."""
    from baselines.training.cli import config_from_args
    from consensus_env.cli import build_parser

    for algo in ("ppo", "sac"):
        runs = fr.plan_runs((0.05,), (1.0,), (1e-3,), (1,), 5000, algo=algo)
        assert sorted(runs) == ["dynamic_alpha0.05__w0.001__seed1", "kinematic_alpha0_KI1__w0.001__seed1"]
        for cfg in runs.values():
            assert cfg.env_kwargs == {} and cfg.algo == algo
            args = build_parser().parse_args(shlex.split(cfg.command("x"))[1:])
            assert config_from_args(args) == cfg
            plain = f"train --algo {algo} --alpha {cfg.alpha:g} --timesteps 5000 --seed 1"
            if cfg.controller == "kinematic":
                plain += f" --controller kinematic --KI {cfg.KI:g}"
            assert config_from_args(build_parser().parse_args(plain.split())) == cfg
        # another plant is recorded, as CMA-ES's always is
        other = fr.plan_runs((0.05,), (), (1e-3,), (1,), 5000, plant="pymunk", substeps=None, algo=algo)
        assert next(iter(other.values())).env_kwargs == {"plant": "pymunk"}
    with pytest.raises(ValueError, match="algo"):
        fr.plan_runs((0.05,), (), (1e-3,), (1,), 5000, algo="dqn")
    with pytest.raises(ValueError, match="algo"):
        fr.frontier("unused", algo="dqn")


def _tiny(real):
    def plan(*args, **kwargs):
        runs = real(*args, **kwargs)
        tiny = dict(timesteps=128, n_envs=2, n_steps=32, batch_size=32, eval_episodes=1, n_evals=1)
        return {
            name: TrainConfig(
                **{
                    **cfg.to_json(),
                    "net_arch": tuple(cfg.net_arch),
                    **tiny,
                    "env_kwargs": {**cfg.env_kwargs, "duration": 1.0},
                }
            )
            for name, cfg in runs.items()
        }

    return plan


@pytest.mark.train
def test_a_ppo_grid_trains_accepts_ships_only_accepted_cells_and_resumes(tmp_path, monkeypatch):
    monkeypatch.setattr(fr, "plan_runs", _tiny(fr.plan_runs))
    models = tmp_path / "models"
    models.mkdir()
    monkeypatch.setattr(trained_mod, "MODELS_DIR", models)
    # the cell's "CMA-ES operator": a zero correction of PD, so it is PD exactly
    import consensus_env
    from baselines.policies.linear import LinearOperator, save_operator
    from baselines.policies.scripted import PDPolicy

    pd_base = PDPolicy.for_env(consensus_env.parallel_env())
    save_operator(
        models / shipped_name("cmaes", "dynamic", 0.05), LinearOperator(np.zeros((2, 9)), np.zeros(2), pd_base)
    )
    out = tmp_path / "grid"
    kwargs = dict(
        algo="ppo",
        alphas=(0.05,),
        KIs=(),
        accept_episodes=3,
        accept_plants=("analytic",),
        frontier_episodes=2,
        workers=1,
        progress=False,
    )
    first = fr.frontier(out, **kwargs)
    run = out / "runs" / "dynamic_alpha0.05__w0.001__seed1"
    assert (run / "model.zip").is_file() and first["settings"]["algo"] == "ppo"
    # the run's records name its directory in the grid, not the worker's temporary one
    settings = json.loads((run / "settings.json").read_text())
    assert settings["files"]["model"] == str(run / "model.zip")
    assert read_metadata(run / "model.zip")["config"] == settings["config"]
    for row in first["acceptance"]:
        trained = json.loads((out / "evals" / f"accept__{row['cell']}__{row['plant']}__trained.json").read_text())
        pd = json.loads((out / "evals" / f"accept__{row['cell']}__{row['plant']}__pd.json").read_text())
        diffs = np.array(trained["result"]["returns"]) - np.array(pd["result"]["returns"])
        assert row["difference"]["mean"] == pytest.approx(diffs.mean()) and row["difference"]["n"] == 3
        assert row["accepted"] == (row["difference"]["ci95"][0] > 0)
        # paired against the shipped CMA-ES operator too: here PD itself, so the same differences
        linear = row["against_cmaes"]
        assert linear["mean_return"] == row["pd_mean_return"] and linear["n"] == 3
        assert linear["mean"] == row["difference"]["mean"] and linear["ci95"] == row["difference"]["ci95"]
        # the saved task names the model by its SHA-256, not by its bytes
        assert trained["task"]["operator"] == {"algo": "ppo"} and len(trained["task"]["model_sha256"]) == 64
    # the evaluated operator is the run's model: its returns are the model's own on those seeds
    row = first["acceptance"][0]
    again = evaluate(
        trained_policy(path=run / "model.zip"),
        seeds=range(fr.ACCEPT_SEED, fr.ACCEPT_SEED + 3),
        target="random",
        alpha=0.05,
        plant=row["plant"],
    )
    saved = json.loads((out / "evals" / f"accept__{row['cell']}__{row['plant']}__trained.json").read_text())
    assert again["returns"] == saved["result"]["returns"]
    again_grid = fr.frontier(out, **kwargs)
    assert again_grid["computed"] == {"runs": [], "evals": []}
    assert again_grid["acceptance"] == first["acceptance"]
    assert "trained - CMA-ES (95 % CI)" in (out / "acceptance.md").read_text()

    # shipping: an accepted cell's zip goes in with its acceptance rows; a refused one is removed
    rows = [{**r, "accepted": True} for r in first["acceptance"]]
    shipped, refused = fr._ship(out, (0.05,), (), 1, rows, "ppo")
    assert refused == [] and shipped == [str(models / shipped_name("ppo", "dynamic", 0.05))]
    policy = trained_policy(alpha=0.05, algo="ppo")
    assert policy.metadata["acceptance"] == rows
    obs = np.random.default_rng(0).uniform(-1, 1, (4, 9)).astype(np.float32)
    assert np.array_equal(policy(obs), trained_policy(path=run / "model.zip")(obs))
    shipped, refused = fr._ship(out, (0.05,), (), 1, [{**r, "accepted": False} for r in rows], "ppo")
    assert shipped == [] and refused == ["dynamic_alpha0.05"]
    with pytest.raises(FileNotFoundError):
        trained_policy(alpha=0.05, algo="ppo")


def test_with_metadata_keeps_every_other_member_byte_for_byte(tmp_path):
    import io
    import zipfile

    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        zf.writestr("data", json.dumps({"policy_class": {"__module__": "stable_baselines3.ppo.policies"}}))
        zf.writestr("policy.pth", b"\x00\x01weights")
        zf.writestr(trained_mod.METADATA_MEMBER, json.dumps({"command": "old", "config": {"algo": "ppo"}}))
    data = fr.with_metadata(buf.getvalue(), {"acceptance": [{"cell": "c"}]})
    with zipfile.ZipFile(io.BytesIO(data)) as zf:
        assert zf.read("policy.pth") == b"\x00\x01weights"
        assert json.loads(zf.read(trained_mod.METADATA_MEMBER)) == {
            "command": "old",
            "config": {"algo": "ppo"},
            "acceptance": [{"cell": "c"}],
        }
    with pytest.raises(ValueError, match="not an SB3 model zip"):
        fr.with_metadata(b"not a zip", {})


# --- the shipped deep operators -------------------------------------------------------------------------
def _shipped(algo):
    return {(i["controller"], i["alpha"], i["KI"]): i for i in shipped_models().values() if i["algo"] == algo}


@pytest.mark.parametrize("algo", ["ppo", "sac"])
def test_every_shipped_deep_operator_was_accepted_on_both_plants(algo):
    """A shipped PPO/SAC model is a cell of the sweep, trained on random targets by the plain
    ``consensus-env train`` command, and carries its acceptance: on each plant, 100 held-out
    episodes paired against PD with the 95 % interval above zero."""
    found = _shipped(algo)
    assert found, f"no {algo} operator ships"
    assert set(found) <= set(SWEEP), sorted(set(found) - set(SWEEP))
    for (controller, alpha, KI), info in found.items():
        meta = read_metadata(info["path"])
        assert Path(info["path"]).name == shipped_name(algo, controller, alpha, KI)
        cfg = meta["config"]
        assert cfg["algo"] == algo and cfg["alpha"] == alpha and cfg["controller"] == controller
        assert cfg["env_kwargs"] == {} and meta["command"].startswith(f"consensus-env train --algo {algo} ")
        rows = info["acceptance"]
        assert {r["plant"] for r in rows} == {"pymunk", "analytic"}
        for r in rows:
            assert r["cell"] == fr.Cell(controller, alpha, KI).name
            lo, _ = r["difference"]["ci95"]
            assert r["accepted"] and lo > 0 and r["episodes"] >= 100
            assert r["difference"]["mean"] == pytest.approx(r["trained_mean_return"] - r["pd_mean_return"], abs=1e-9)
        assert max(meta["eval_seeds"]) < TRAIN_SEED_LOW


@pytest.mark.slow
@pytest.mark.parametrize("algo", ["ppo", "sac"])
def test_a_shipped_deep_operator_reproduces_its_final_evaluation(algo):
    """The shipped model is the trained one: on its run's held-out seeds it returns exactly the
    run's final evaluation (the training plant, analytic)."""
    found = _shipped(algo)
    if not found:
        pytest.skip(f"no {algo} operator ships")
    (controller, alpha, KI), info = sorted(found.items(), key=lambda kv: str(kv[0]))[0]
    op = trained_policy(alpha, controller, KI=KI, algo=algo)
    meta = op.metadata
    env = TrainConfig(**{**meta["config"], "net_arch": tuple(meta["config"]["net_arch"])}).env_options()
    again = evaluate(op, seeds=meta["eval_seeds"], **env)
    assert again["mean_return"] == pytest.approx(meta["final_eval"]["mean_return"], rel=1e-9)
