"""baselines.experiments.failures: the study's task files, and a rerun that reuses them."""

import json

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
