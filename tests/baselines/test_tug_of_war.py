"""The tug-of-war example (:mod:`baselines.training.tug_of_war`): the shipped shared policy on a
short held-out episode, its table, and the settle points against the closed-form rest point
(:func:`consensus_env.equilibrium.forced_equilibrium`) at the measured forces.

Tolerance.  The closed form is exact at rest with constant forces (tests/core/test_equilibrium.py,
1e-5 m); here the operators' forces still vary a little over the averaging window and the arms
are not exactly at rest when the episode ends, which the shipped example measures at < 1 mm.
``TOL`` = 5 mm is ~5x that, and ~20-100x below what a wrong closed form or ignoring the forces
would leave: the forces move the consensus by tens of cm from Theorem 1's value, and the
closed form with exact kinematics instead of the episode's estimates is cm off.
"""

import argparse
import json

import numpy as np
import pytest

pytest.importorskip("stable_baselines3", reason="the example loads an SB3 model")

from baselines.training import tug_of_war as tow  # noqa: E402

pytestmark = pytest.mark.train

TOL = 5e-3


@pytest.fixture(scope="module")
def result():
    return tow.tug_of_war(episodes=1, seed=tow.EVAL_SEED)


def test_the_model_is_shipped_small():
    assert tow.MODEL.is_file() and tow.MODEL.stat().st_size < 2_000_000
    settings = json.loads(tow.SETTINGS.read_text(encoding="utf-8"))
    assert settings  # the run's settings travel with the model


def test_settle_points_match_the_closed_form(result):
    (row,) = result["episodes"]
    assert not row["failed"], row["status"]
    x, pred = np.array(row["x"]), np.array(row["predicted"])
    assert x.shape == pred.shape == (6, 2)
    assert np.abs(x - pred).max() < TOL
    np.testing.assert_allclose(row["error"], np.hypot(*(x - pred).T), atol=1e-12)
    # the two pushed arms end together, as the closed form says (distance 0)
    assert row["predicted_distance"] == pytest.approx(0.0, abs=1e-12)
    assert row["distance"] < TOL
    # the test has power: the forces moved the consensus far from Theorem 1's value, and the
    # episode's kinematic estimates matter
    shift = np.hypot(*(np.array(row["consensus"]) - np.array(row["c0"])))
    assert shift > 20 * TOL
    assert max(np.hypot(*np.array(f)) for f in row["force"].values()) > 1.0


def test_table_structure(result):
    table = tow.format_table(result)
    lines = table.splitlines()
    assert lines[0].startswith("| episode | arm |") and lines[1].startswith("|---")
    body = [ln for ln in lines[2:] if ln.startswith("| ")]
    assert len(body) == 6 + 2  # six arms, the consensus, the pushed arms' distance
    assert sum("operator_" in ln for ln in body) == 2
    assert "distance between the pushed arms" in body[-1]


def test_command(tmp_path, capsys):
    parser = argparse.ArgumentParser()
    tow.add_arguments(parser)
    args = parser.parse_args(["--episodes", "1", "--out", str(tmp_path)])
    assert tow.run(args) == 0
    assert "| episode | arm |" in capsys.readouterr().out
    saved = json.loads((tmp_path / "result.json").read_text(encoding="utf-8"))
    assert len(saved["episodes"]) == 1 and (tmp_path / "table.md").is_file()
    assert tow.run(parser.parse_args(["--ship"])) == 2
    assert tow.run(parser.parse_args(["--retrain"])) == 2


def test_bad_arguments():
    with pytest.raises(ValueError, match="episodes"):
        tow.tug_of_war(episodes=0)
    with pytest.raises(ValueError, match="tail"):
        tow.tug_of_war(tail=0.0)
