"""baselines.experiments.failures: the study's task files, and a rerun that reuses them."""

import json

import pytest
from extension_examples import restoring_registries

from baselines.experiments import failures as fl

#: One cell, every operator, one short episode each on the analytic plant.
TINY = dict(episodes=1, seed=5, configs=("paper",), plant="analytic", duration=0.5, alphas=(0.05,), KIs=(), workers=1)


def test_a_rerun_reuses_every_task_file_and_recomputes_a_changed_one(tmp_path, monkeypatch):
    out = tmp_path / "f"
    first = fl.failures(out, progress=False, **TINY)
    files = {p.name: p.read_bytes() for p in sorted((out / "tasks").glob("*.json"))}
    assert sorted(files) == sorted(f"paper_dynamic_alpha-0.05_{op}.json" for op in fl.OPERATORS)
    pd = json.loads(files["paper_dynamic_alpha-0.05_pd.json"])
    assert pd["settings"]["operator"] == "pd" and pd["settings"]["seed"] == 5 and len(pd["statuses"]) == 1
    (row,) = first["rows"]
    assert set(row["failures"]) == set(fl.OPERATORS) and row["pays"] == 0

    calls = []
    real = fl.run_task
    monkeypatch.setattr(fl, "run_task", lambda s: calls.append(fl._name(s)) or real(s))
    again = fl.failures(out, progress=False, **TINY)
    assert calls == [] and again["rows"] == first["rows"]
    assert {p.name: p.read_bytes() for p in sorted((out / "tasks").glob("*.json"))} == files

    stale = out / "tasks" / "paper_dynamic_alpha-0.05_zero.json"
    data = json.loads(stale.read_text())
    data["settings"]["seed"] = 6  # made with other settings: recomputed
    stale.write_text(json.dumps(data) + "\n")
    (out / "tasks" / "paper_dynamic_alpha-0.05_pd.json").unlink()
    fl.failures(out, progress=False, **TINY)
    assert sorted(calls) == ["paper_dynamic_alpha-0.05_pd", "paper_dynamic_alpha-0.05_zero"]
    for name, before in files.items():  # recomputed as they were, but for the wall time
        after = json.loads((out / "tasks" / name).read_text())
        assert {**after, "wall_time": None} == {**json.loads(before), "wall_time": None}, name


# --- the study's operators are a live view of the registry ---------------------------------------
@pytest.fixture
def registries(monkeypatch):
    """What a test registers is unregistered afterwards."""
    yield from restoring_registries(monkeypatch)


def test_a_hostile_operator_registered_later_is_in_the_study_and_runs(registries):
    from baselines.experiments.evaluate import evaluate
    from baselines.policies import registry
    from baselines.policies.hostile import ConstantPolicy

    assert "shove" not in fl.OPERATORS
    made = []

    def factory(context, seed):
        made.append((seed, context.alpha, context.config.max_agent_steps))
        return ConstantPolicy(0.25 * 3.141592653589793)

    registry.register_operator("shove", factory, description="pushes along +X+Y, always", kind="hostile")
    assert fl.OPERATORS[-1] == "shove" and fl.OPERATORS[:2] == ("zero", "pd") and "shove" in fl.TRACED
    assert "proportional" not in fl.OPERATORS and "proportional" in fl.TRACED
    tasks = fl._tasks(("paper",), 2, 5, "analytic", 0.5, (0.05,), ())
    assert [s["operator"] for s in tasks] == list(fl.OPERATORS)
    (s,) = [s for s in tasks if s["operator"] == "shove"]
    result = fl.run_task(s)
    assert made == [(5, 0.05, 10)]  # the registry's factory, with the task's seed, cell and 0.5 s / 0.05 s steps
    kw = dict(alpha=0.05, controller="dynamic", target="random", plant="analytic", duration=0.5, noise=fl.NOISE)
    direct = evaluate(ConstantPolicy(0.25 * 3.141592653589793), seeds=[5, 6], **kw)["per_episode"]
    assert result["returns"] == [e["return"] for e in direct]
    assert result["statuses"] == [e["status"] for e in direct]


def test_a_shipped_hostile_operator_is_the_policy_it_was():
    """The registry builds the hostile policies as the study did: the task's seed and episode length."""
    from baselines.experiments.evaluate import evaluate
    from baselines.policies.hostile import hostile_policies

    tasks = fl._tasks(("paper",), 2, 5, "analytic", 0.5, (0.05,), ())
    (s,) = [s for s in tasks if s["operator"] == "random"]
    kw = dict(alpha=0.05, controller="dynamic", target="random", plant="analytic", duration=0.5, noise=fl.NOISE)
    direct = evaluate(hostile_policies(10, seed=5)["random"], seeds=[5, 6], **kw)["per_episode"]
    assert fl.run_task(s)["returns"] == [e["return"] for e in direct]


def test_registered_operators_includes_names_of_any_kind_in_registration_order():
    from baselines.policies import registry

    view = registry.registered_operators("hostile", include=("pd", "zero"))
    assert tuple(view) == ("zero", "pd", *registry.operator_names("hostile"))
    assert registry.registered_operators(include=("pd",)) == registry.operator_names()
    for bad in ("pd", [1]):
        with pytest.raises(ValueError, match="include must be a sequence of operator names"):
            registry.registered_operators("hostile", include=bad)
