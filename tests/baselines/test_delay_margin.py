"""The delay-margin study: the bisection, its consistency with the closed loop, the command."""

import json
import math

import pytest

from baselines.experiments.delay_margin import bisect, cell_label, cells, delay_margin, probe
from consensus_env.cli import main

# A small budget: short episodes, a coarse bisection, two seeds.
SMALL = dict(plant="analytic", duration=6.0, window=2.0)


@pytest.mark.parametrize("threshold", [math.sqrt(2) / 3, 0.5, 0.0123, 0.987])
def test_bisect_brackets_a_closed_form_threshold(threshold):
    calls = []

    def holds(x):
        calls.append(x)
        return x <= threshold

    b = bisect(holds, 0.0, 1.0, 1e-3)
    assert b["held"] <= threshold < b["lost"]
    assert b["lost"] - b["held"] <= 1e-3
    # both ends, then one halving per bit of resolution
    assert len(calls) == 2 + math.ceil(math.log2(1.0 / 1e-3))
    assert [x for x, _ in b["probes"]] == calls


def test_bisect_reports_a_predicate_that_never_or_always_holds():
    assert bisect(lambda x: False, 0.0, 1.0, 0.1) == {"held": None, "lost": 0.0, "probes": [(0.0, False)]}
    b = bisect(lambda x: True, 0.0, 1.0, 0.1)
    assert b["held"] == 1.0 and b["lost"] is None


@pytest.mark.parametrize(
    "kwargs, name",
    [
        (dict(lo=0.0, hi=1.0, resolution=0.0), "resolution"),
        (dict(lo=0.0, hi=1.0, resolution=float("nan")), "resolution"),
        (dict(lo=1.0, hi=1.0, resolution=0.1), "hi"),
        (dict(lo="0", hi=1.0, resolution=0.1), "lo"),
    ],
)
def test_bisect_rejects_bad_input(kwargs, name):
    with pytest.raises(ValueError, match=name):
        bisect(lambda x: True, **kwargs)


def test_the_margin_is_consistent_with_the_closed_loop_on_the_same_seeds():
    cell, seeds, res = ("dynamic", 0.0, None), [0, 1], 0.05
    r = delay_margin(cell, seeds, max_delay=0.8, resolution=res, **SMALL)
    assert r["held"] is not None and r["lost"] is not None, r
    assert 0 < r["lost"] - r["held"] <= res + 1e-12
    # rerun, same seeds: the margin holds, just past it does not (seeded runs are reproducible)
    assert probe(cell, r["held"], seeds, **SMALL)["holds"]
    lost = probe(cell, r["lost"], seeds, **SMALL)
    assert not lost["holds"]
    assert lost["runs"] == r["lost_runs"]
    # and one resolution step further on either side agrees (holding is monotone there)
    if r["held"] >= res:
        assert probe(cell, r["held"] - res, seeds, **SMALL)["holds"]
    assert not probe(cell, r["lost"] + res, seeds, **SMALL)["holds"]
    # the mechanism names the seeds that lost and how
    bad = [x for x in lost["runs"] if not x["settled"]]
    assert bad and all(f"seed {x['seed']}" in r["mechanism"] for x in bad)


def test_a_delay_far_past_the_margin_does_not_settle_and_no_delay_does():
    # the paper's PD (delay 0) at alpha = 0 settles; half a second of reaction delay swings the force
    ok = probe(("dynamic", 0.0, None), 0.0, [0], **SMALL)
    bad = probe(("dynamic", 0.0, None), 0.5, [0], **SMALL)
    assert ok["holds"] and ok["runs"][0]["excursion"] < 2.0
    assert not bad["holds"] and bad["runs"][0]["excursion"] > 2.0


@pytest.mark.parametrize(
    "call, name",
    [
        (lambda: probe(("dynamic", 0.0, None), 0.1, [], **SMALL), "seeds"),
        (lambda: probe(("dynamic", 0.0, None), 0.1, [-1], **SMALL), "seeds"),
        (lambda: probe(("dynamic", -1.0, None), 0.1, [0], **SMALL), "cell"),
        (lambda: probe(("kinematic", 0.0, None), 0.1, [0], **SMALL), "cell"),
        (lambda: probe(("dynamic", 0.0, None), -0.1, [0], **SMALL), "delay"),
        (lambda: probe(("dynamic", 0.0, None), 0.1, [0], plant="analytic", duration=2.0, window=2.0), "window"),
        (lambda: probe(("dynamic", 0.0, None), 0.1, [0], plant="euler?"), "plant"),
        (lambda: probe(("dynamic", 0.0, None), 0.1, [0], tol=0), "tol"),
        (lambda: probe(("dynamic", 0.0, None), 0.1, [0], speed=1), "speed"),
        (lambda: delay_margin(("dynamic", 0.0, None), [0], max_delay=0, **SMALL), "max_delay"),
        (lambda: cells(alphas=[-1], KIs=[]), "alphas"),
        (lambda: cells(alphas=[], KIs=[]), "empty"),
    ],
)
def test_bad_input_is_a_value_error_naming_the_parameter(call, name):
    with pytest.raises(ValueError, match=name):
        call()


def test_cells_and_labels_follow_the_sweep():
    assert [cell_label(c) for c in cells(alphas=[0.05], KIs=[10])] == ["dynamic_alpha-0.05", "kinematic_alpha-0_KI-10"]


def test_the_command_writes_into_a_relative_out_from_another_cwd_twice(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    argv = [
        "delay-margin", "--alphas", "0", "--KIs", "", "--episodes", "1", "--duration", "3", "--window", "1",
        "--max-delay", "0.6", "--resolution", "0.2", "--out", "rel/out", "--no-progress",
    ]  # fmt: skip
    assert main(argv) == 0
    out = tmp_path / "rel" / "out"
    payload = json.loads((out / "delay_margin.json").read_text())
    assert [r["label"] for r in payload["rows"]] == ["dynamic_alpha-0"]
    assert payload["settings"]["seeds"] == [0] and payload["settings"]["duration"] == 3.0
    assert (out / "delay_margin.png").stat().st_size > 0
    assert "dynamic_alpha-0" in (out / "delay_margin.md").read_text()
    first = (out / "delay_margin.md").read_text()
    assert main(argv + ["--no-figures"]) == 0  # a second run into the same directory
    assert (out / "delay_margin.md").read_text() == first  # the same seeds, the same table
    capsys.readouterr()
    assert main(["delay-margin", "--tol", "-1", "--out", "rel/bad", "--no-progress"]) == 2
    assert "tol" in capsys.readouterr().err
    assert main(["delay-margin", "--confirm", "nope", "--out", "rel/bad", "--no-progress"]) == 2
    assert "confirm" in capsys.readouterr().err


def test_the_study_is_each_cells_delay_margin_cached_and_resumed(tmp_path, monkeypatch):
    """study() runs every cell as one task of the shared runner: each row is that cell's own
    delay_margin() on the same seeds; a second run into the same directory computes nothing and
    writes the same table; a changed setting recomputes every cell; a cell file made from other
    settings (an interrupted or older run) is recomputed, not read."""
    from baselines.experiments import delay_margin as dm

    kw = dict(alphas=[0.0], KIs=[0.0], episodes=1, max_delay=0.6, resolution=0.2, figures=False, progress=False)
    first = dm.study(tmp_path, workers=1, **kw, **SMALL)
    assert first["cells"]["computed"] == ["dynamic_alpha-0", "kinematic_alpha-0_KI-0"]
    for row, cell in zip(first["rows"], cells(alphas=[0.0], KIs=[0.0])):
        alone = delay_margin(cell, [0], max_delay=0.6, resolution=0.2, **SMALL)
        assert (row["held"], row["lost"], row["mechanism"]) == (alone["held"], alone["lost"], alone["mechanism"])
        assert [p["holds"] for p in row["probes"]] == [p["holds"] for p in alone["probes"]]
    table = (tmp_path / "delay_margin.md").read_text()
    calls = []
    monkeypatch.setattr(dm, "delay_margin", lambda *a, **k: calls.append(a) or alone)
    again = dm.study(tmp_path, workers=1, **kw, **SMALL)
    assert again["cells"] == {"computed": [], "reused": first["cells"]["computed"]} and calls == []
    assert (tmp_path / "delay_margin.md").read_text() == table
    monkeypatch.undo()
    cached = tmp_path / "cells" / "kinematic_alpha-0_KI-0.json"
    data = json.loads(cached.read_text())
    data["task"]["seeds"] = [7]  # as if made from other seeds
    cached.write_text(json.dumps(data))
    assert dm.study(tmp_path, workers=1, **kw, **SMALL)["cells"]["computed"] == ["kinematic_alpha-0_KI-0"]
    changed = dm.study(tmp_path, workers=1, **{**kw, "resolution": 0.3}, **SMALL)
    assert sorted(changed["cells"]["computed"]) == sorted(first["cells"]["computed"])


def test_the_study_refuses_a_bad_backend_by_name(tmp_path):
    from baselines.experiments.delay_margin import study

    with pytest.raises(ValueError, match="backend"):
        study(tmp_path, alphas=[0.0], KIs=[], episodes=1, backend="cluster", progress=False, **SMALL)
    with pytest.raises(ValueError, match="workers"):
        study(tmp_path, alphas=[0.0], KIs=[], episodes=1, workers=0, progress=False, **SMALL)
