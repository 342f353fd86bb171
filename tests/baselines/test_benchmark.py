"""baselines.experiments.benchmark: the quick sweep, resume, local vs Ray, the summary, argument checks."""

import csv
import json
import sys
import types

import numpy as np
import pytest

from baselines.experiments import benchmark as bm
from baselines.policies.scripted import ZeroPolicy
from consensus_env import backends
from consensus_env.cli import main

PNG = b"\x89PNG\r\n\x1a\n"
FIGURES = ["effort_vs_alpha.png", "shift_vs_alpha.png", "gain_vs_alpha.png", "kinematic_KI.png", "trajectories.png"]
#: A tiny grid: 2 dynamic + 1 kinematic setting x 2 operators, 2 short episodes each.
TINY = dict(alphas=(10.0, 0.0), KIs=(10.0,), operators=("zero", "pd"), episodes=2, duration=0.5, configs=("paper",))


def _rows(out):
    return json.loads((out / "results.json").read_text())["rows"]


def test_quick_cli_writes_table_results_and_figures(tmp_path, capsys):
    out = tmp_path / "bench"
    rc = main(["benchmark", "--quick", "--out", str(out), "--no-progress"])
    printed = capsys.readouterr().out
    assert rc == 0
    q = bm.QUICK
    n_cells = (len(q["alphas"]) + len(q["KIs"])) * len(q["operators"])
    payload = json.loads((out / "results.json").read_text())
    assert len(payload["rows"]) == n_cells
    assert len(list((out / "cells").glob("*.json"))) == n_cells
    with open(out / "results.csv", newline="") as f:
        table = list(csv.DictReader(f))
    assert len(table) == n_cells and list(table[0]) == list(bm.ROW_COLUMNS)
    assert {r["operator"] for r in table} == set(q["operators"])
    for name in FIGURES:
        assert (out / "figures" / name).read_bytes()[:8] == PNG, name
    assert sorted(payload["figures"]) == sorted(f"figures/{n}" for n in FIGURES)
    assert payload["settings"]["duration"] == q["duration"] and payload["settings"]["episodes"] == q["episodes"]
    for r in payload["rows"]:
        assert r["all_ok"], r
        if r["operator"] == "zero":
            assert r["mean_effort_l2"] == 0.0 and r["gain"] is None
        else:
            assert r["mean_effort_l2"] > 0 and r["gain"] > 0
    # the table and the summary are printed; the summary checks the paper's statements on these numbers
    assert printed.count("\n| dynamic |") + printed.count("\n| kinematic |") == n_cells
    checks = payload["summary"]["checks"]
    assert checks["shift_grows_as_alpha_falls"] is True and checks["KI_lowers_shift"] is True
    assert "grows as alpha falls" in payload["summary"]["text"]
    assert (out / "results.md").read_text().startswith("| controller |")
    # one episode per cell, and the cells are deterministic (fixed target, no noise, scripted
    # operators): every interval is undefined, the values stand alone, the footnote says why once
    assert all(r[f"ci95_{m}"] is None for r in payload["rows"] for m in bm.METRICS)
    assert all(r["deterministic"] and r["episodes"] == 1 and r["seeds_represented"] == [0] for r in payload["rows"])
    line = next(ln for ln in printed.splitlines() if ln.startswith("| dynamic | 10 | - | 0.1 | pd |"))
    assert "[" not in line and f"| {payload['rows'][1]['mean_return']:.3f} |" in line
    assert printed.count("Deterministic: one episode stands for every seed") == 1


def test_resume_recomputes_only_missing_or_stale_cells(tmp_path, monkeypatch):
    calls = []
    real = bm.run_cell

    def counting(settings):
        calls.append(bm.cell_name(settings))
        return real(settings)

    monkeypatch.setattr(bm, "run_cell", counting)
    out = tmp_path / "bench"
    first = bm.benchmark(out, workers=1, progress=False, figures=False, **TINY)
    names = [bm.cell_name(s) for s in bm.grid(**TINY)[0]]
    assert sorted(calls) == sorted(names) and len(names) == 6
    assert sorted(first["cells"]["computed"]) == sorted(names) and first["cells"]["reused"] == []
    rows1 = _rows(out)
    mtimes = {p.name: p.stat().st_mtime_ns for p in (out / "cells").glob("*.json")}

    # an interrupted sweep: one cell missing, one half-written (unreadable)
    missing, broken = names[1], names[4]
    (out / "cells" / f"{missing}.json").unlink()
    (out / "cells" / f"{broken}.json").write_text('{"format": 1, "settings": {')
    calls.clear()
    again = bm.benchmark(out, workers=1, progress=False, figures=False, **TINY)
    assert sorted(calls) == sorted([missing, broken])
    assert sorted(again["cells"]["computed"]) == sorted([missing, broken])
    assert _rows(out) == rows1  # the same numbers as the uninterrupted sweep
    for name, t in mtimes.items():
        if name[:-5] not in (missing, broken):
            assert (out / "cells" / name).stat().st_mtime_ns == t, name

    # nothing left to do
    calls.clear()
    bm.benchmark(out, workers=1, progress=False, figures=False, **TINY)
    assert calls == []

    # a cell file of the previous layout (every seed run, no seeds_represented) is recomputed, not misread
    old = json.loads((out / "cells" / f"{names[0]}.json").read_text())
    old["format"] = bm.FORMAT - 1
    (out / "cells" / f"{names[0]}.json").write_text(json.dumps(old))
    bm.benchmark(out, workers=1, progress=False, figures=False, **TINY)
    assert calls == [names[0]] and _rows(out) == rows1
    calls.clear()

    # other settings (more episodes) make every cell stale
    assert all(r["seeds_represented"] == [0, 1] for r in rows1)
    bm.benchmark(out, workers=1, progress=False, figures=False, **{**TINY, "episodes": 1})
    assert sorted(calls) == sorted(names)
    assert all(r["episodes"] == 1 and r["seeds_represented"] == [0] for r in _rows(out))


def test_local_and_ray_backends_give_identical_numbers(tmp_path):
    ray = pytest.importorskip("ray")
    assert not ray.is_initialized()
    tiny = dict(
        alphas=(0.05,),
        KIs=(0.0,),
        operators=("pd",),
        episodes=2,
        duration=1.0,
        target="random",
        progress=False,
        figures=False,
    )
    local = bm.benchmark(tmp_path / "local", backend="local", workers=2, **tiny)
    remote = bm.benchmark(tmp_path / "ray", backend="ray", **tiny)  # a local Ray instance, num_cpus=2
    assert not ray.is_initialized()  # the backend shut down the instance it started
    assert local["rows"] == remote["rows"]
    assert remote["settings"]["backend"] == "ray"
    # the seeds matter here (random targets), so equality is not a coincidence of identical episodes
    cells = [json.loads(p.read_text()) for p in sorted((tmp_path / "ray" / "cells").glob("*.json"))]
    for c in cells:
        eps = c["result"]["per_episode"]
        assert eps[0]["target"] != eps[1]["target"]


def test_missing_ray_is_a_clear_error(monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)
    with pytest.raises(ImportError, match="distributed"):
        backends.run_tasks(abs, [1], lambda t, r: None, backend="ray")


def test_local_backend_runs_every_task_once_in_a_pool():
    seen = {}
    backends.run_tasks(abs, [-3, 2, -1], lambda t, r: seen.__setitem__(t, r), backend="local", workers=2)
    assert seen == {-3: 3, 2: 2, -1: 1}


def test_trained_cells_only_where_a_model_ships(monkeypatch):
    seen = []

    def trained_policy(alpha, controller="dynamic", path=None, *, KI=None, algo=None):
        seen.append((controller, alpha, KI))
        if (controller, alpha, KI) not in (("dynamic", 0.05, None), ("dynamic", 0.0, None), ("kinematic", 0.0, 10.0)):
            raise FileNotFoundError(alpha)
        return ZeroPolicy(reach=4.2, max_force=40.0)

    fake = types.ModuleType("baselines.policies.trained")
    fake.trained_policy = trained_policy
    monkeypatch.setitem(sys.modules, "baselines.policies.trained", fake)
    cells, notes = bm.grid(alphas=(10.0, 0.05, 0.0), KIs=(10.0, 0.0))
    trained = [(c["controller"], c["alpha"], c["KI"]) for c in cells if c["operator"] == "trained"]
    assert trained == [("dynamic", 0.05, None), ("dynamic", 0.0, None), ("kinematic", 0.0, 10.0)]
    assert sorted(seen, key=str) == sorted(
        [("dynamic", a, None) for a in (10.0, 0.05, 0.0)] + [("kinematic", 0.0, k) for k in (10.0, 0.0)], key=str
    )
    assert len(cells) == 5 * 3 + 3 and "0.05" in notes[0] and "kinematic alpha = 0 KI = 0" in notes[0]
    assert all(c["model"] is None for c in cells if c["operator"] == "trained")  # a policy without a file
    assert all("model" not in c for c in cells if c["operator"] != "trained")  # scripted cells unchanged

    # a cell whose model cannot load (an SB3 zip without stable-baselines3) is skipped, with a note
    def sb3_missing(alpha, controller="dynamic", path=None, *, KI=None, algo=None):
        if controller == "kinematic":
            raise ImportError("No module named 'stable_baselines3'")
        return ZeroPolicy(reach=4.2, max_force=40.0)

    fake.trained_policy = sb3_missing
    cells, notes = bm.grid(alphas=(0.05,), KIs=(10.0,), operators=("pd", "trained"))
    assert [(c["controller"], c["operator"]) for c in cells] == [
        ("dynamic", "pd"),
        ("dynamic", "trained"),
        ("kinematic", "pd"),
    ]
    assert "cannot load kinematic alpha = 0 KI = 10" in notes[0] and "stable_baselines3" in notes[0]

    monkeypatch.setitem(sys.modules, "baselines.policies.trained", None)  # not importable
    cells, notes = bm.grid(alphas=(10.0, 0.05), KIs=())
    assert {c["operator"] for c in cells} == set(bm.SCRIPTED_OPERATORS)
    assert "skipped" in notes[0]
    with pytest.raises(ImportError, match="trained"):
        bm.grid(alphas=(0.05,), KIs=(), operators=("pd", "trained"))


def _zero_linear_operator(path, **env_kwargs):
    """A JSON linear operator with zero weights over the env's PD human: it acts exactly as PD."""
    import gymnasium
    import numpy as np

    from baselines.policies.linear import LinearOperator, save_operator
    from baselines.policies.scripted import PDPolicy
    from consensus_env.envs import GYM_ID

    env = gymnasium.make(GYM_ID, **env_kwargs)
    base = PDPolicy.for_env(env)
    env.close()
    return save_operator(path, LinearOperator(np.zeros((2, 9)), np.zeros(2), base=base))


def test_trained_cells_of_both_controllers_run_their_shipped_model_and_pair_with_pd(tmp_path, monkeypatch):
    """Shipped JSON operators for a dynamic and a kinematic cell: both get a trained cell that
    runs its own file; a zero-weight residual over PD gives PD's numbers, so the paired trained - PD
    differences are exactly 0 with the interval [0, 0]; a changed model file recomputes its cell."""
    from baselines.policies import trained

    models = tmp_path / "models"
    models.mkdir()
    dyn = _zero_linear_operator(models / trained.shipped_name("cmaes", "dynamic", 0.05), alpha=0.05)
    kin = _zero_linear_operator(
        models / trained.shipped_name("cmaes", "kinematic", 0.0, 0.0), alpha=0.0, controller="kinematic", KI=0.0
    )
    monkeypatch.setattr(trained, "MODELS_DIR", models)
    kw = dict(
        alphas=(0.05, 0.0),
        KIs=(10.0, 0.0),
        operators=("pd", "trained"),
        episodes=2,
        duration=0.5,
        target="random",
        configs=("paper",),
        workers=1,
        progress=False,
        figures=False,
    )
    payload = bm.benchmark(tmp_path / "b", **kw)
    rows = {(r["controller"], r["alpha"], r["KI"], r["operator"]): r for r in payload["rows"]}
    assert [k for k in rows if k[3] == "trained"] == [
        ("dynamic", 0.05, None, "trained"),
        ("kinematic", 0.0, 0.0, "trained"),
    ]
    assert rows[("dynamic", 0.05, None, "trained")]["model"] == dyn.name
    assert rows[("kinematic", 0.0, 0.0, "trained")]["model"] == kin.name
    assert "none for dynamic alpha = 0, kinematic alpha = 0 KI = 10" in payload["notes"][0]
    for controller, alpha, KI in (("dynamic", 0.05, None), ("kinematic", 0.0, 0.0)):
        t, pd = rows[(controller, alpha, KI, "trained")], rows[(controller, alpha, KI, "pd")]
        assert pd["std_return"] > 0  # random targets: the seeds differ
        for k in t:
            if k.startswith(("mean_", "std_", "ci95_")) or k == "gain":
                assert t[k] == pd[k], k
    paired = payload["summary"]["paired"]
    assert [(p["controller"], p["alpha"], p["KI"], p["model"]) for p in paired] == [
        ("dynamic", 0.05, None, dyn.name),
        ("kinematic", 0.0, 0.0, kin.name),
    ]
    for p in paired:
        assert p["operator"] == "trained" and p["reference"] == "pd" and p["n"] == 2 and p["seeds"] == [0, 1]
        for m, d in p["metrics"].items():
            assert d["mean"] == 0.0 and d["ci95"] == [0.0, 0.0] and d["ties"] == 2, m
    checks = payload["summary"]["checks"]
    assert checks["trained_beats_pd_at_alpha_0.05"] is False and checks["trained_beats_pd_at_kinematic_KI_0"] is False
    md = (tmp_path / "b" / "results.md").read_text()
    assert "Trained - PD, paired over the same seeds" in md
    assert f"| kinematic | 0 | 0 | {kin.name} | +0.000 [0.000, 0.000] | +0 [0, 0] | +0.0000 [0.0000, 0.0000] |" in md
    assert "paired difference +0.000 [0.000, 0.000] (every seed gave the same difference)" in payload["summary"]["text"]

    # another model file for the kinematic cell: only that cell is recomputed, with the new file
    calls = []
    real = bm.run_cell
    monkeypatch.setattr(bm, "run_cell", lambda s: calls.append(bm.cell_name(s)) or real(s))
    from baselines.policies.linear import LinearOperator, load_operator, save_operator

    old = load_operator(kin)
    save_operator(kin, LinearOperator(old.weights, np.full(2, 0.05), base=old.base))
    again = bm.benchmark(tmp_path / "b", **kw)
    assert calls == ["kinematic_alpha-0_KI-0_trained"]
    (p_kin,) = [p for p in again["summary"]["paired"] if p["controller"] == "kinematic"]
    assert p_kin["metrics"]["effort_l2"]["mean"] != 0.0


def _row(controller, alpha, KI, operator, shift, effort, status="ok"):
    return dict(
        controller=controller,
        alpha=alpha,
        KI=KI,
        operator=operator,
        episodes=1,
        seed=0,
        duration=1.0,
        engage_time=10.0,
        target=[2.6, 0.9],
        mean_return=-1.0,
        std_return=0.0,
        mean_effort_l2=effort,
        std_effort_l2=0.0,
        mean_effort_l1=1.0,
        std_effort_l1=0.0,
        mean_final_distance=0.1,
        std_final_distance=0.0,
        mean_shift=shift,
        std_shift=0.0,
        gain=shift / effort**0.5,
        std_gain=0.0,
        gain_episodes=1,
        statuses=status,
        all_ok=status == "ok",
    )


def test_summary_says_when_the_numbers_contradict_the_theory():
    good = [
        _row("dynamic", 10.0, None, "pd", 0.1, 100.0),
        _row("dynamic", 0.0, None, "pd", 0.5, 50.0),
        _row("kinematic", 0.0, 10.0, "pd", 0.2, 80.0),
        _row("kinematic", 0.0, 0.0, "pd", 0.4, 60.0),
    ]
    s = bm.summarise(good)
    assert all(
        s["checks"][k]
        for k in (
            "shift_grows_as_alpha_falls",
            "gain_grows_as_alpha_falls",
            "gain_largest_at_alpha_0",
            "KI_lowers_shift",
            "KI_lowers_gain",
        )
    )
    assert "NOT" not in s["text"]
    bad = [
        _row("dynamic", 10.0, None, "pd", 0.5, 100.0),
        _row("dynamic", 0.0, None, "pd", 0.1, 50.0, "diverged"),
        _row("kinematic", 0.0, 10.0, "pd", 0.4, 80.0),
        _row("kinematic", 0.0, 0.0, "pd", 0.2, 60.0),
    ]
    s = bm.summarise(bad)
    assert s["checks"]["shift_grows_as_alpha_falls"] is False and s["checks"]["KI_lowers_shift"] is False
    assert s["text"].count("NOT") >= 2 and "diverged" in s["text"]
    table = bm.format_markdown(bad, s)
    assert sum(line.startswith("| ") for line in table.splitlines()) == 1 + len(bad) and "∞" in table


@pytest.mark.parametrize(
    "kwargs, name",
    [
        (dict(backend="spark"), "backend"),
        (dict(address="auto"), "address"),  # with the local backend
        (dict(backend="ray", workers=2), "workers"),
        (dict(workers=0), "workers"),
        (dict(alphas=(-1.0,)), "alphas"),
        (dict(alphas=(1.0, 1.0)), "alphas"),
        (dict(alphas="10"), "alphas"),
        (dict(KIs=(float("inf"),)), "KIs"),
        (dict(alphas=(), KIs=()), "grid"),
        (dict(operators=("pd", "human")), "operators"),
        (dict(operators=()), "operators"),
        (dict(episodes=0), "episodes"),
        (dict(seed=-1), "seed"),
        (dict(duration=0.0), "duration"),
        (dict(target="moon"), "target"),
    ],
)
def test_invalid_arguments_raise_value_error_naming_them(tmp_path, kwargs, name):
    args = dict(TINY, progress=False, figures=False)
    args.update(kwargs)
    with pytest.raises(ValueError, match=name):
        bm.benchmark(tmp_path / "bench", **args)
    assert not (tmp_path / "bench").exists()  # nothing is written before the arguments are checked


@pytest.mark.parametrize(
    "argv, name",
    [
        (["--backend", "spark"], "--backend"),
        (["--episodes", "0"], "--episodes"),
        (["--seed", "x"], "--seed"),
        (["--operators", "pd,human"], "--operators"),
        (["--duration", "-1"], "--duration"),
        (["--workers", "0"], "--workers"),
    ],
)
def test_cli_rejects_bad_arguments(argv, name, capsys, tmp_path):
    with pytest.raises(SystemExit) as exc:
        main(["benchmark", "--out", str(tmp_path / "b")] + argv)
    assert exc.value.code == 2
    assert name in capsys.readouterr().err


def test_cli_address_without_ray_backend_is_a_usage_error(capsys, tmp_path):
    rc = main(["benchmark", "--quick", "--out", str(tmp_path / "b"), "--address", "auto", "--no-progress"])
    assert rc == 2 and "address" in capsys.readouterr().err


# --- confidence intervals, plant, output directory ------------------------------------------------
def test_every_mean_has_its_confidence_interval_beside_it(tmp_path):
    """Every mean of the rows (JSON, CSV, Markdown) has its 95 % interval, the evaluation's own:
    random targets give mean ± std [low, high]; one episode [n/a] (None in the JSON, an empty CSV
    field); a deterministic cell (fixed target, no noise) runs one episode for its seeds and shows
    its value alone, the footnote saying so once."""
    from baselines.experiments.evaluate import evaluate

    tiny = dict(
        alphas=(0.05,),
        KIs=(),
        operators=("pd",),
        episodes=3,
        duration=0.5,
        workers=1,
        progress=False,
        configs=("paper",),
        figures=False,
    )
    rand = bm.benchmark(tmp_path / "rand", target="random", **tiny)
    (row,) = rand["rows"]
    direct = evaluate("pd", episodes=3, seed=0, alpha=0.05, target="random", duration=0.5)
    means = [f"mean_{m}" for m in bm.METRICS] + ["gain"]
    cis = [f"ci95_{m}" for m in bm.METRICS] + ["ci95_gain"]
    assert set(cis) <= set(bm.ROW_COLUMNS)
    with open(tmp_path / "rand" / "results.csv", newline="") as f:
        (csv_row,) = list(csv.DictReader(f))
    for mean, ci in zip(means, cis):
        assert row[ci] == direct[ci] and row[mean] == direct[mean], ci
        lo, hi = row[ci]
        assert lo < row[mean] < hi, ci
        assert [float(v) for v in csv_row[ci].split(";")] == pytest.approx([lo, hi], rel=1e-5), ci
    table = (tmp_path / "rand" / "results.md").read_text()
    lo, hi = row["ci95_return"]
    assert f"| {row['mean_return']:.3f} ± {row['std_return']:.3f} [{lo:.3f}, {hi:.3f}] |" in table
    lo, hi = row["ci95_shift"]
    assert f"| {row['mean_shift']:.4f} ± {row['std_shift']:.4f} [{lo:.4f}, {hi:.4f}] |" in table
    assert "95% t confidence interval" in table
    # the summary's means carry their intervals too (here: none; its PD cells are too few)
    assert "95% t confidence interval" in rand["summary"]["text"]

    fixed = bm.benchmark(tmp_path / "fixed", **tiny)
    (frow,) = fixed["rows"]
    assert frow["deterministic"] and frow["episodes"] == 1 and frow["seeds_represented"] == [0, 1, 2]
    assert all(frow[ci] is None for ci in cis)
    fixed_md = (tmp_path / "fixed" / "results.md").read_text()
    line = next(ln for ln in fixed_md.splitlines() if ln.startswith("| dynamic"))
    m, g = frow["mean_return"], frow["gain"]
    assert "±" not in line and "[" not in line and f"| {m:.3f} |" in line and f"| {g:.3g} |" in line
    assert fixed_md.count("Deterministic: one episode stands for every seed") == 1 and "degenerate" not in fixed_md
    assert "seeds 0..2" in fixed_md

    one = bm.benchmark(tmp_path / "one", **{**tiny, "episodes": 1, "target": "random"})
    (orow,) = one["rows"]
    assert all(orow[ci] is None for ci in cis)
    with open(tmp_path / "one" / "results.csv", newline="") as f:
        (csv_one,) = list(csv.DictReader(f))
    assert all(csv_one[ci] == "" for ci in cis)
    line = next(ln for ln in (tmp_path / "one" / "results.md").read_text().splitlines() if ln.startswith("| dynamic"))
    assert line.count("[n/a]") == len(means) and f"| {orow['mean_return']:.3f} [n/a] |" in line


def test_summary_compares_trained_and_pd_by_the_paired_difference():
    """The trained cell's sentence and check come from the paired differences (same seeds) with
    their interval; without them, from the means, each with its interval."""
    rows = [
        {**_row("dynamic", 0.05, None, "pd", 0.5, 100.0), "ci95_return": [-1.2, -0.8]},
        {**_row("dynamic", 0.05, None, "trained", 0.5, 90.0), "mean_return": -1.5},
    ]
    paired = [
        {
            "config": "paper",
            "controller": "dynamic",
            "alpha": 0.05,
            "KI": None,
            "n": 4,
            "metrics": {
                "return": {"mean": 0.25, "ci95": [0.1, 0.4], "better": 3},
                "effort_l2": {"mean": -10.0, "ci95": [-12.0, -8.0], "better": 4},
                "final_distance": {"mean": 0.01, "ci95": [-0.02, 0.04], "better": 1},
            },
        }
    ]
    s = bm.summarise(rows, paired)
    assert s["checks"]["trained_beats_pd_at_alpha_0.05"] is True  # the paired mean, not the means (-1.5 < -1)
    assert "paired difference +0.250 [0.100, 0.400] (the interval excludes 0), better on 3/4" in s["text"]
    assert "-10 [-12, -8] N² s" in s["text"] and s["paired"] == paired
    s = bm.summarise(rows)
    assert s["checks"]["trained_beats_pd_at_alpha_0.05"] is False and s["paired"] == []
    assert "(-1.500 [n/a] vs -1.000 [-1.200, -0.800])" in s["text"]
    table = bm.format_markdown(rows, bm.summarise(rows, paired))
    assert "| dynamic | 0.05 | - | - | +0.250 [0.100, 0.400] | -10 [-12, -8] | +0.0100 [-0.0200, 0.0400] |" in table


def test_plant_is_part_of_a_cell(tmp_path):
    tiny = dict(
        alphas=(10.0,), KIs=(), operators=("zero",), episodes=1, duration=0.25, workers=1, progress=False, figures=False
    )
    cells, _ = bm.grid(**{k: tiny[k] for k in ("alphas", "KIs", "operators", "episodes", "duration")}, plant="pymunk")
    assert cells[0]["plant"] == "pymunk"
    payload = bm.benchmark(tmp_path / "b", plant="pymunk", **tiny)
    assert payload["rows"][0]["plant"] == "pymunk" and payload["settings"]["plant"] == "pymunk"
    with pytest.raises(ValueError, match="plant"):
        bm.benchmark(tmp_path / "c", plant="clay", **tiny)
    assert not (tmp_path / "c").exists()


def test_cli_analytic_plant(tmp_path, capsys):
    pytest.importorskip("consensus_env.plants.analytic")
    rc = main(
        [
            "benchmark",
            "--out",
            str(tmp_path / "b"),
            "--plant",
            "analytic",
            "--operators",
            "pd",
            "--episodes",
            "1",
            "--duration",
            "0.25",
            "--no-figures",
            "--no-progress",
            "--workers",
            "1",
        ]
    )
    assert rc == 0
    rows = _rows(tmp_path / "b")
    assert {r["plant"] for r in rows} == {"analytic"}


def test_stale_temporaries_of_a_killed_sweep_are_removed(tmp_path):
    out = tmp_path / "bench"
    (out / "cells").mkdir(parents=True)
    stale = [out / ".results.json.x1.tmp", out / "cells" / ".dynamic_alpha-10_zero.json.x2.tmp"]
    for p in stale:
        p.write_text("half")
    bm.benchmark(
        out,
        alphas=(10.0,),
        KIs=(),
        operators=("zero",),
        episodes=1,
        duration=0.25,
        workers=1,
        progress=False,
        figures=False,
    )
    assert not any(p.exists() for p in stale)


def test_cli_out_that_is_a_file_is_one_line(tmp_path, capsys):
    f = tmp_path / "taken"
    f.write_text("x")
    rc = main(["benchmark", "--quick", "--out", str(f), "--no-progress", "--no-figures"])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and "existing file" in err
    assert f.read_text() == "x"


def test_cli_types_apply_the_owners_checks(capsys):
    """--episodes 0 and --duration -1 are rejected with the words of benchmark's own checks."""
    for argv, words in ((["--episodes", "0"], bm.check_episodes), (["--duration", "-1"], bm.check_duration)):
        with pytest.raises(SystemExit):
            main(["benchmark"] + argv)
        err = capsys.readouterr().err
        with pytest.raises(ValueError) as exc:
            words(int(argv[1]) if argv[0] == "--episodes" else float(argv[1]))
        assert str(exc.value) in err


def test_both_configurations_are_reported(tmp_path):
    """The default sweep reports the paper's configuration for every operator and the robust one
    (consensus_env.ROBUST) for the zero and PD operators, in a table of its own."""
    import consensus_env as ce

    payload = bm.benchmark(
        tmp_path / "b",
        alphas=(1.0,),
        KIs=(0.0,),
        operators=("zero", "pd", "proportional"),
        episodes=1,
        duration=0.5,
        workers=1,
        progress=False,
        figures=False,
    )
    configs = [(r["config"], r["operator"]) for r in payload["rows"]]
    assert configs.count(("paper", "proportional")) == 2 and ("robust", "proportional") not in configs
    assert configs.count(("robust", "pd")) == 2 and configs.count(("robust", "zero")) == 2
    md = (tmp_path / "b" / "results.md").read_text()
    assert "The robust configuration" in md and "theta_bounds" in md
    cell = json.loads((tmp_path / "b" / "cells" / "robust_dynamic_alpha-1_pd.json").read_text())
    assert cell["settings"]["config"] == "robust"
    assert set(ce.ROBUST) <= set(bm.CONFIGURATIONS["robust"])
    with pytest.raises(ValueError, match="configs"):
        bm.benchmark(tmp_path / "c", configs=("sturdy",), progress=False, figures=False)


def test_network_presets_run_one_network_per_sweep(tmp_path):
    """--network runs every cell on one network preset; the cells are named after it."""
    from consensus_env.network import Network

    payload = bm.benchmark(
        tmp_path / "b",
        alphas=(0.05,),
        KIs=(),
        operators=("pd",),
        episodes=1,
        duration=0.5,
        network="lossy",
        configs=("paper",),
        workers=1,
        progress=False,
        figures=False,
    )
    assert payload["settings"]["network"] == "lossy"
    cell = json.loads((tmp_path / "b" / "cells" / "lossy-network_dynamic_alpha-0.05_pd.json").read_text())
    assert cell["settings"]["network"] == "lossy"
    paper = bm.benchmark(
        tmp_path / "p",
        alphas=(0.05,),
        KIs=(),
        operators=("pd",),
        episodes=1,
        duration=0.5,
        configs=("paper",),
        workers=1,
        progress=False,
        figures=False,
    )
    assert paper["rows"][0]["mean_effort_l2"] != payload["rows"][0]["mean_effort_l2"], "the network must matter"
    assert Network.preset("lossy") != Network.preset("paper")
    with pytest.raises(ValueError, match="preset"):
        bm.benchmark(tmp_path / "c", network="wobbly", progress=False, figures=False)


def test_cells_of_close_settings_get_distinct_files():
    cells, _ = bm.grid(alphas=(10.0, 10.00001), KIs=(1.0, 1.000001), operators=("zero",))
    names = [bm.cell_name(s) for s in cells]
    assert len(set(names)) == len(names) == 4


def test_a_cell_knows_what_its_configuration_and_network_stand_for(tmp_path, monkeypatch):
    """A stored cell is reused only if the configuration's fields and the network preset are
    still the ones it ran with (not just their names)."""
    kw = dict(alphas=(1.0,), KIs=(), operators=("zero",), episodes=1, duration=0.25, configs=("robust",))
    calls = []
    real = bm.run_cell
    monkeypatch.setattr(bm, "run_cell", lambda s: calls.append(s) or real(s))
    bm.benchmark(tmp_path / "b", workers=1, progress=False, figures=False, **kw)
    bm.benchmark(tmp_path / "b", workers=1, progress=False, figures=False, **kw)
    assert len(calls) == 1, "an unchanged cell is reused"
    monkeypatch.setitem(bm.CONFIGURATIONS, "robust", {**bm.CONFIGURATIONS["robust"], "theta_bounds": (0.5, 5.0)})
    bm.benchmark(tmp_path / "b", workers=1, progress=False, figures=False, **kw)
    assert len(calls) == 2, "a changed configuration recomputes the cell"
