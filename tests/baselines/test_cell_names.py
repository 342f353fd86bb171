"""The studies name their controller settings with consensus_env.cell.Cell, and every name they
print or write is the one they wrote before: the shipped models', the frontier's runs, the
benchmark's and the failure study's cell files, the delay margins' rows."""

import pytest

from baselines.experiments import attack as atk
from baselines.experiments import benchmark as bm
from baselines.experiments import delay_margin as dm
from baselines.experiments import failures as fl
from baselines.policies import registry
from baselines.policies import trained as tr
from baselines.training import frontier as fr
from consensus_env.cell import ALPHAS, KIS, Cell, sweep_cells


def test_the_frontier_cell_is_the_one_cell():
    assert fr.Cell is Cell
    assert fr.cells() == sweep_cells() == sweep_cells(ALPHAS, KIS)
    assert (fr.ALPHAS, fr.KIS, bm.ALPHAS, bm.KIS) == (ALPHAS, KIS, ALPHAS, KIS)
    runs = fr.plan_runs((0.05,), (10.0,), (1e-3, 1e-2), (1, 2), 100)
    assert sorted(runs) == sorted(
        [
            "dynamic_alpha0.05__w0.001__seed1",
            "dynamic_alpha0.05__w0.001__seed2",
            "kinematic_alpha0_KI10__w0.001__seed1",
            "kinematic_alpha0_KI10__w0.001__seed2",
            "dynamic_alpha0.05__w0.01__seed1",
            "kinematic_alpha0_KI10__w0.01__seed1",
        ]
    )
    assert runs["kinematic_alpha0_KI10__w0.01__seed1"].KI == 10.0


def test_every_shipped_model_is_named_by_its_cell():
    shipped = tr.shipped_models()
    assert shipped, "no shipped model found"
    for stem, m in shipped.items():
        cell = Cell.from_name(stem.split("_", 1)[1])
        assert (cell.controller, cell.alpha, cell.KI) == (m["controller"], m["alpha"], m["KI"])
        name = tr.shipped_name(m["algo"], cell)
        assert name == stem + tr.SUFFIX[m["algo"]]
        assert tr.shipped_name(m["algo"], m["controller"], m["alpha"], m["KI"]) == name  # the old signature
    assert {Cell.from_name(s.split("_", 1)[1]) for s in shipped if s.startswith("cmaes_")} == set(sweep_cells())


@pytest.mark.parametrize("algo", ["cmaes", "ppo", "sac"])
def test_shipped_name_keeps_the_old_spellings(algo):
    suffix = tr.SUFFIX[algo]
    assert tr.shipped_name(algo, "dynamic", 0.05) == f"{algo}_dynamic_alpha0.05{suffix}"
    assert tr.shipped_name(algo, "dynamic", 10) == f"{algo}_dynamic_alpha10{suffix}"
    # a kinematic cell without KI is the scenario's default KI's, as before
    assert tr.shipped_name(algo, "kinematic", 0.0) == f"{algo}_kinematic_alpha0_KI10{suffix}"
    assert tr.shipped_name(algo, "kinematic", 0.0, 1) == tr.shipped_name(algo, Cell("kinematic", 0.0, 1.0))
    with pytest.raises(ValueError, match="alpha must be >= 0, got -1"):
        tr.shipped_name(algo, "dynamic", -1)


def test_trained_policy_takes_a_cell():
    for cell in (Cell("dynamic", 0.05), Cell("kinematic", 0.0, 1.0)):
        old = tr.trained_policy(cell.alpha, cell.controller, KI=cell.KI)
        new = tr.trained_policy(cell, algo="cmaes")
        assert new.path == old.path == tr.MODELS_DIR / tr.shipped_name("cmaes", cell)
    with pytest.raises(FileNotFoundError, match="KI=3"):
        tr.trained_policy(Cell("kinematic", 0.0, 3.0))


def test_the_operator_context_names_its_cell():
    import gymnasium

    from consensus_env.envs import GYM_ID

    context = registry.OperatorContext(env=None, config=None, alpha=0.0, controller="kinematic", KI=1.0)
    assert context.cell == Cell("kinematic", 0.0, 1.0)
    env = gymnasium.make(GYM_ID, controller="kinematic", alpha=0.0, KI=1.0).unwrapped
    try:  # the env's cell picks the shipped model, unless a cell is given
        assert registry.make_operator("cmaes", env).path.name == "cmaes_kinematic_alpha0_KI1.json"
        other = registry.make_operator("cmaes", env, cell=dict(controller="dynamic", alpha=0.05, KI=None))
        assert other.path.name == "cmaes_dynamic_alpha0.05.json"
    finally:
        env.close()


def test_the_benchmark_cell_files_keep_their_names():
    cells, _ = bm.grid(alphas=(10.0, 0.05), KIs=(10.0, 0.0), operators=("zero",), configs=("paper", "robust"))
    assert [bm.cell_name(s) for s in cells] == [
        "dynamic_alpha-10_zero",
        "dynamic_alpha-0.05_zero",
        "kinematic_alpha-0_KI-10_zero",
        "kinematic_alpha-0_KI-0_zero",
        "robust_dynamic_alpha-10_zero",
        "robust_dynamic_alpha-0.05_zero",
        "robust_kinematic_alpha-0_KI-10_zero",
        "robust_kinematic_alpha-0_KI-0_zero",
    ]
    s = cells[2]
    assert (s["controller"], s["alpha"], s["KI"]) == ("kinematic", 0.0, 10.0)
    assert (cells[0]["controller"], cells[0]["alpha"], cells[0]["KI"]) == ("dynamic", 10.0, None)
    found, note = bm.trained_cells([("dynamic", 0.05, None), Cell("kinematic", 0.0, 1.0)], "cmaes")
    assert set(found) == {("dynamic", 0.05, None), ("kinematic", 0.0, 1.0)}
    assert "dynamic alpha = 0.05 (cmaes_dynamic_alpha0.05.json)" in note
    assert "kinematic alpha = 0 KI = 1 (cmaes_kinematic_alpha0_KI1.json)" in note


def test_the_failure_tasks_keep_their_names_and_settings():
    tasks = fl._tasks(("paper", "robust"), 3, 7, "analytic", None, (0.05,), (10,))
    names = [fl._name(s) for s in tasks]
    assert names[: len(fl.OPERATORS)] == [f"paper_dynamic_alpha-0.05_{op}" for op in fl.OPERATORS]
    assert names[len(fl.OPERATORS)] == "paper_kinematic_alpha-0_KI-10_zero"
    assert names[-1] == f"robust_kinematic_alpha-0_KI-10_{fl.OPERATORS[-1]}"
    assert len(names) == len(set(names)) == 2 * 2 * len(fl.OPERATORS)
    s = tasks[len(fl.OPERATORS)]
    assert {k: s[k] for k in ("controller", "alpha", "KI", "episodes", "seed")} == dict(
        controller="kinematic", alpha=0.0, KI=10.0, episodes=3, seed=7
    )
    assert isinstance(s["KI"], float) and tasks[0]["KI"] is None


def test_the_delay_margin_rows_keep_their_labels_and_cells():
    grid = dm.cells((0.05,), (10,))
    assert grid == sweep_cells((0.05,), (10,))
    assert [dm.cell_label(c) for c in grid] == ["dynamic_alpha-0.05", "kinematic_alpha-0_KI-10"]
    assert [list(c) for c in grid] == [["dynamic", 0.05, None], ["kinematic", 0.0, 10.0]]  # the JSON rows' "cell"
    assert dm.cell_label(("kinematic", 0, 1)) == "kinematic_alpha-0_KI-1"


def test_the_attack_checks_its_setting_as_a_cell(tmp_path):
    with pytest.raises(ValueError, match="KI .* applies only .*controller='dynamic'"):
        atk.attack(alpha=1.0, controller="dynamic", KI=1.0, generations=0, out_dir=tmp_path)
    with pytest.raises(ValueError, match="alpha must be >= 0, got -1"):
        atk.attack(alpha=-1.0, generations=0, out_dir=tmp_path)
    assert not any(tmp_path.iterdir())
