"""The attack over the sweep with a tiny budget: each cell's search is the single attack's bit
for bit, its summary line is read from that cell's own report, finished cells are reused and
unfinished ones resumed (counted by the batched generations run), the ray backend gives the
local numbers, bad inputs are refused before anything is written, and the command runs twice
from another working directory into a relative --out."""

import json

import pytest

from baselines.experiments import attack as atk
from baselines.experiments import attack_search as search
from consensus_env.cell import Cell
from consensus_env.cli import main
from consensus_env.recording import replay
from consensus_env.scenarios import configuration

pytest.importorskip("cma")
pytest.importorskip("minari")

TINY = dict(engage_time=1.0, duration=1.5, episodes=1, popsize=4, signal="both", segments=3)
CELLS = dict(alphas=(1.0,), KIs=(10.0,))


def _strip(history):
    return [{k: v for k, v in g.items() if k != "wall"} for g in history]


def _count_generations(monkeypatch):
    """Count the batched generations run (one ``_Batch.run`` per generation), per cell's alpha and arms."""
    calls = []
    run = search._Batch.run

    def counted(self, policies):
        calls.append((self.s["controller"], self.s["alpha"], tuple(self.s["arms"])))
        return run(self, policies)

    monkeypatch.setattr(search._Batch, "run", counted)
    return calls


def test_each_cell_is_the_single_attack_bit_for_bit(tmp_path):
    arms_sets = ((0,), (0, 3))
    summary = atk.attack_sweep(
        tmp_path / "sweep", **CELLS, arms_sets=arms_sets, generations=2, confirm=False, workers=1, seed=4, **TINY
    )
    cells = [Cell("dynamic", 1.0), Cell("kinematic", 0.0, 10.0)]
    expected = [(c, arms) for arms in arms_sets for c in cells]
    assert [r["dir"] for r in summary["cells"]] == [atk.cell_directory(c, a) for c, a in expected]
    assert summary["computed"] == [r["dir"] for r in summary["cells"]]
    for (cell, arms), row in zip(expected, summary["cells"]):
        single = atk.attack(
            **cell.options(),
            arms=arms,
            generations=2,
            confirm=False,
            seed=4,
            out_dir=tmp_path / "single" / row["dir"],
            **TINY,
        )
        got = json.loads((tmp_path / "sweep" / row["dir"] / "report.json").read_text())
        assert _strip(got["history"]) == _strip(single["history"])  # candidates and scores, bit for bit
        assert got["worst"] == single["worst"] and got["settings"] == single["settings"]
        assert sorted(p.name for p in (tmp_path / "sweep" / row["dir"]).iterdir()) == sorted(
            p.name for p in (tmp_path / "single" / row["dir"]).iterdir()
        )
        # the summary line, from the single report
        hist, worst = single["history"], single["worst"]
        assert (row["cell"], row["arms"]) == (cell.name, list(arms))
        assert row["episodes"] == 2 * TINY["popsize"] * TINY["episodes"]
        assert row["failures"] == sum(g["failures"] for g in hist)
        assert row["worst_score"] == min(g["best"] for g in hist) == worst["score"]
        assert row["least_margin"] == min(ep["min_margin"] for ep in worst["episodes"])
        failing = [ep for ep in worst["episodes"] if ep["failed"]]
        assert row["first_check"] == (min(failing, key=lambda ep: ep["time"])["failure"] if failing else None)
        assert row["pymunk"] is None and row["replay"] is None
    saved = json.loads((tmp_path / "sweep" / "summary.json").read_text())
    assert saved["cells"] == json.loads(json.dumps(summary["cells"]))
    md = (tmp_path / "sweep" / "summary.md").read_text()
    assert md.count("\n| dynamic_alpha1 |") == 2 and "| kinematic_alpha0_KI10 | 0,3 |" in md


def test_a_second_run_reuses_finished_cells_and_resumes_unfinished_ones(tmp_path, monkeypatch):
    calls = _count_generations(monkeypatch)
    kw = dict(**CELLS, generations=2, confirm=False, workers=1, **TINY)
    out = tmp_path / "sweep"
    first = atk.attack_sweep(out, **kw)
    assert len(calls) == 4  # 2 cells x 2 generations
    calls.clear()
    again = atk.attack_sweep(out, **kw)
    assert calls == [] and again["computed"] == []
    assert again["cells"] == first["cells"]

    # an interrupted cell (what a run killed after its first generation leaves: its state.json
    # with 1 of the 2 generations, no task file) resumes: one generation more, the same result
    name = atk.cell_directory(Cell("dynamic", 1.0), (0,))
    other = tmp_path / "interrupted"
    atk.attack(alpha=1.0, arms=(0,), generations=1, confirm=False, out_dir=other / name, **TINY)
    calls.clear()
    resumed = atk.attack_sweep(other, **kw)
    assert sorted(calls) == [("dynamic", 1.0, (0,)), ("kinematic", 0.0, (0,)), ("kinematic", 0.0, (0,))]
    strip = lambda rows: [{k: v for k, v in r.items() if not k.startswith("wall")} for r in rows]  # noqa: E731
    assert strip(resumed["cells"]) == strip(first["cells"])
    calls.clear()

    # more generations continue every finished search: one more generation per cell
    atk.attack_sweep(out, **{**kw, "generations": 3})
    assert len(calls) == 2
    calls.clear()

    # the confirmation is in the key: it reruns every cell's worst signal (no new generation)
    confirmed = atk.attack_sweep(out, **{**kw, "generations": 3, "confirm": True})
    assert calls == [] and len(confirmed["computed"]) == 2
    assert all(len(r["pymunk"]) == 1 and (out / r["dir"] / "worst").is_dir() for r in confirmed["cells"])
    # the key holds the configuration's fields, not only its name
    task = json.loads((out / atk.TASKS / f"{name}.json").read_text())["task"]
    assert task["settings"]["config_fields"] == json.loads(json.dumps(configuration("robust")))
    assert (task["generations"], task["confirm"]) == (3, True)

    # a setting that changes the result is in the key: another configuration is another attack, refused
    with pytest.raises(ValueError, match="another attack"):
        atk.attack_sweep(out, **{**kw, "config": {"torque_limit": 300.0}})
    with pytest.raises(ValueError, match="another attack"):
        atk.attack_sweep(out, **{**kw, "popsize": 5})
    assert calls == []


def test_the_ray_backend_gives_the_local_numbers(tmp_path):
    ray = pytest.importorskip("ray")
    assert not ray.is_initialized()
    kw = dict(alphas=(0.05,), KIs=(), arms_sets=((0,), (1, 2)), generations=1, confirm=False, **TINY)
    local = atk.attack_sweep(tmp_path / "local", workers=1, **kw)
    remote = atk.attack_sweep(tmp_path / "ray", backend="ray", **kw)  # a local Ray instance, num_cpus=2
    assert not ray.is_initialized()  # the backend shut down the instance it started
    assert remote["settings"]["backend"] == "ray" and sorted(remote["computed"]) == sorted(local["computed"])
    strip = lambda rows: [{k: v for k, v in r.items() if not k.startswith("wall")} for r in rows]  # noqa: E731
    assert strip(remote["cells"]) == strip(local["cells"])
    for r in local["cells"]:
        a = json.loads((tmp_path / "local" / r["dir"] / "report.json").read_text())
        b = json.loads((tmp_path / "ray" / r["dir"] / "report.json").read_text())
        assert _strip(a["history"]) == _strip(b["history"])


@pytest.mark.parametrize(
    "kwargs, name",
    [
        (dict(alphas=(-1.0,)), "alphas"),
        (dict(alphas=(1.0, 1.0)), "alphas"),
        (dict(alphas="1"), "alphas"),
        (dict(KIs=(float("nan"),)), "KIs"),
        (dict(alphas=(), KIs=()), "alphas and KIs"),
        (dict(arms_sets=((0,), (0,))), "arms_sets"),
        (dict(arms_sets=((6,),)), "arms_sets"),
        (dict(arms_sets=()), "arms_sets"),
        (dict(backend="spark"), "backend"),
        (dict(address="auto"), "address"),
        (dict(backend="ray", workers=2), "workers"),
        (dict(workers=0), "workers"),
        (dict(popsize=1), "popsize"),
        (dict(generations=-1), "generations"),
        (dict(confirm="yes"), "confirm"),
        (dict(network="moon"), "network"),
        (dict(config="nowhere.json"), "nowhere"),
        (dict(duration=0.0), "duration"),
    ],
)
def test_bad_inputs_name_the_parameter_and_write_nothing(tmp_path, kwargs, name):
    args = dict(**CELLS, generations=1, confirm=False, **TINY)
    args.update(kwargs)
    with pytest.raises(ValueError, match=name):
        atk.attack_sweep(tmp_path / "sweep", **args)
    assert not (tmp_path / "sweep").exists()


@pytest.mark.parametrize("kwargs", [dict(alpha=1.0), dict(arms=(0,)), dict(out_dir="x"), dict(gens=2)])
def test_unknown_or_per_cell_keywords_are_errors(tmp_path, kwargs):
    with pytest.raises(TypeError, match=next(iter(kwargs))):
        atk.attack_sweep(tmp_path / "sweep", **CELLS, **kwargs)
    assert not (tmp_path / "sweep").exists()


TINY_ARGV = ["--generations", "1", "--popsize", "4", "--episodes", "1", "--engage-time", "1", "--duration", "1.5"]
TINY_ARGV += ["--segments", "3"]


@pytest.mark.parametrize(
    "argv, option",
    [
        (["--sweep", "--alpha", "1"], "--alpha"),
        (["--sweep", "--controller", "kinematic"], "--controller"),
        (["--sweep", "--arms", "0,3"], "--arms"),
        (["--alphas", "1"], "--alphas"),
        (["--arms-sets", "0"], "--arms-sets"),
        (["--backend", "ray"], "--backend"),
        (["--workers", "1"], "--workers"),
        (["--sweep", "--arms-sets", "0", "0"], "--arms-sets"),
        (["--sweep", "--alphas", "", "--KIs", ""], "--alphas"),
        (["--sweep", "--address", "auto"], "--address"),
        (["--sweep", "--workers", "0"], "--workers"),
        (["--sweep", "--alphas", "-1"], "--alphas"),
        (["--sweep", "--KIs", "x"], "--KIs"),
        (["--sweep", "--arms-sets", "7"], "--arms-sets"),
        (["--sweep", "--backend", "spark"], "--backend"),
    ],
)
def test_cli_bad_inputs_are_usage_errors_naming_the_option(tmp_path, monkeypatch, capsys, argv, option):
    monkeypatch.chdir(tmp_path)
    try:
        code = main(["attack", *argv, *TINY_ARGV, "--no-confirm", "--out", "atk"])
    except SystemExit as exc:  # argparse's own usage error
        code = exc.code
    assert code == 2
    assert option in capsys.readouterr().err
    assert not (tmp_path / "atk").exists()


def test_cli_from_another_directory_with_a_relative_out_twice(tmp_path, monkeypatch, capsys):
    """The confirmed sweep of one cell for two sets of arms, run twice: the second run reuses
    both cells, and every worst signal replays from its relative path."""
    work = tmp_path / "elsewhere"
    work.mkdir()
    monkeypatch.chdir(work)
    argv = ["attack", "--sweep", "--alphas", "10", "--KIs", "", "--arms-sets", "0", "0,1", *TINY_ARGV]
    argv += ["--workers", "1", "--no-progress", "--out", "atk"]
    assert main(argv) == 0
    first = capsys.readouterr().out
    summary = json.loads((work / "atk" / "summary.json").read_text())
    assert len(summary["computed"]) == 2
    for row in summary["cells"]:
        assert row["replay"] == f"consensus-env replay atk/{row['dir']}/worst --check" and row["replay"] in first
        assert len(row["pymunk"]) == 1
        assert replay(f"atk/{row['dir']}/worst", check=True).ok
    assert main(argv) == 0
    assert capsys.readouterr().out == first
    assert json.loads((work / "atk" / "summary.json").read_text())["computed"] == []
    assert main(["replay", f"atk/{summary['cells'][1]['dir']}/worst", "--check"]) == 0
