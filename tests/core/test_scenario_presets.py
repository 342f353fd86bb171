"""consensus_env.scenarios.register_scenario_preset: a named run is checked when it is registered,
registered once (again only as the same entry), and run by ``consensus-env reproduce`` like the
paper's presets."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from consensus_env import cli
from consensus_env.apps import reproduce as rep
from consensus_env.scenarios import PAPER_Q0, PRESETS, paper_scenario, preset, register_scenario_preset
from consensus_env.simulation import PDOperator, simulate

#: A run of 12 control periods (5 ms) at alpha = 2: short enough to run in a test.
TINY = dict(changes=dict(alpha=2.0), duration=0.06, paper_x=2.0, figures=("Fig. 99", None))


@pytest.fixture(autouse=True)
def restore_presets():
    saved = dict(PRESETS)
    yield
    PRESETS.clear()
    PRESETS.update(saved)


def test_a_registered_preset_is_an_entry_and_builds_its_scenario():
    register_scenario_preset("tiny", **TINY)
    assert list(PRESETS)[-1] == "tiny"
    entry = PRESETS["tiny"]
    assert entry == dict(
        changes={"alpha": 2.0}, operator=False, duration=0.06, paper_x=2.0, paper_y=None, figures=("Fig. 99", None)
    )
    assert preset("tiny") == paper_scenario(alpha=2.0)
    assert preset("tiny") != paper_scenario()


def test_the_shipped_presets_are_the_papers_runs():
    """Sec. V's runs, as the paper states them (the values are its text's)."""
    assert list(PRESETS) == [
        "V-A",
        "V-B alpha=10",
        "V-B alpha=0.05",
        "V-B alpha=0",
        "V-C KI=10",
        "V-C KI=0",
        "V-D noise",
    ]
    assert [PRESETS[n]["figures"][0] for n in PRESETS] == ["Fig. 2", *(f"Fig. {k}" for k in range(4, 10))]
    assert PRESETS["V-A"]["figures"] == ("Fig. 2", "Fig. 3")
    assert [p["changes"].get("alpha") for p in list(PRESETS.values())[1:4]] == [10.0, 0.05, 0.0]
    assert [p["changes"]["KI"] for p in list(PRESETS.values())[4:]] == [10.0, 0.0, 0.0]


@pytest.mark.parametrize(
    "change, word",
    [
        (dict(name=""), "name"),
        (dict(name=" tiny"), "name"),
        (dict(name=3), "name"),
        (dict(changes=[("alpha", 2.0)]), "changes"),
        (dict(changes={"alpha": -1.0}), "alpha"),
        (dict(changes={"alfa": 1.0}), "alfa"),
        (dict(changes={"q0": np.zeros((5, 2))}), "q0"),
        (dict(duration=0.0), "duration"),
        (dict(duration=-1.0), "duration"),
        (dict(duration=math.inf), "duration"),
        (dict(duration="1"), "duration"),
        (dict(duration=True), "duration"),
        (dict(operator=1), "operator"),
        (dict(paper_x=math.nan), "paper_x"),
        (dict(paper_y="2.0"), "paper_y"),
        (dict(figures="Fig. 2"), "figures"),
        (dict(figures=("Fig. 2",)), "figures"),
        (dict(figures=("Fig. 2", 3)), "figures"),
        (dict(figures=("", None)), "figures"),
    ],
)
def test_a_bad_entry_is_refused_naming_what_is_wrong(change, word):
    kwargs = {"name": "tiny", **TINY, **change}
    before = dict(PRESETS)
    with pytest.raises(ValueError, match=word):
        register_scenario_preset(**kwargs)
    assert PRESETS == before


def test_a_name_is_registered_once_unless_it_is_the_same_entry():
    register_scenario_preset("tiny", **dict(TINY, changes=dict(alpha=2.0, q0=PAPER_Q0)))
    register_scenario_preset("tiny", **dict(TINY, changes=dict(alpha=2.0, q0=PAPER_Q0.copy())))  # the same: nothing
    assert list(PRESETS).count("tiny") == 1
    for other in (
        dict(duration=0.08),
        dict(changes=dict(alpha=3.0, q0=PAPER_Q0)),
        dict(changes=dict(alpha=2.0)),
        dict(changes=dict(alpha=2.0, q0=PAPER_Q0 + 0.01)),
        dict(operator=True),
        dict(figures=(None, None)),
    ):
        with pytest.raises(ValueError, match="'tiny' is already registered"):
            register_scenario_preset("tiny", **{**TINY, "changes": dict(alpha=2.0, q0=PAPER_Q0), **other})
    with pytest.raises(ValueError, match="'V-A' is already registered"):
        register_scenario_preset("V-A", {}, duration=60.0)
    register_scenario_preset("V-A", {}, duration=40.0, paper_x=2.0837, paper_y=0.5645, figures=("Fig. 2", "Fig. 3"))


def test_a_registered_preset_runs_through_reproduce(tmp_path):
    """The command runs it (in this process: ``--workers 1``; a worker process knows only what
    the plugins it loads register); its row is the direct simulation's."""
    register_scenario_preset("tiny", **dict(TINY, operator=True))
    out = tmp_path / "out"
    argv = ["reproduce", "--preset", "tiny", "--workers", "1", "--no-figures", "--no-progress", "--out", str(out)]
    assert cli.main(argv) == 0
    (row,) = json.loads((out / "reproduce.json").read_text())["rows"]
    traj = simulate(paper_scenario(alpha=2.0), 0.06, PDOperator(), seed=rep.SEED, record_every=rep.RECORD_EVERY)
    assert_allclose([row["final_x"], row["final_y"]], traj.final_mean, rtol=0, atol=1e-12)
    assert row["name"] == "tiny" and row["alpha"] == 2.0 and row["operator"] and row["duration"] == 0.06
    assert row["t_end"] == pytest.approx(0.06)
    assert row["diff_x"] == pytest.approx(row["final_x"] - 2.0) and row["paper_y"] is None
    assert "(cf. paper Fig. 99)" in rep._title("tiny", "X") and "cf. paper" not in rep._title("tiny", "Y")


def test_presets_whose_figure_files_would_clash_are_refused(tmp_path):
    register_scenario_preset("tiny run", **TINY)
    register_scenario_preset("Tiny run", **TINY)
    assert rep.slug("tiny run") == rep.slug("Tiny run")
    with pytest.raises(ValueError, match="same figure files"):
        rep.reproduce(tmp_path / "never", presets=["tiny run", "Tiny run"], progress=False, workers=1)
    assert not (tmp_path / "never").exists()
