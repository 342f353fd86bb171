"""The benchmark's gain-certificate column and its joint_pd cells (Remark 5's teleoperator)."""

import json

import pytest

from baselines.experiments import benchmark as bm
from consensus_env.cli import main

#: A tiny grid on the analytic plant (the plant the dynamic-loop and Remark 5 bounds need): one
#: dynamic setting and one joint_pd damping, the PD operator, two 3 s episodes.
TINY = dict(
    alphas=(1.0,),
    KIs=(),
    operators=("pd",),
    episodes=2,
    duration=3.0,
    configs=("paper",),
    plant="analytic",
    joint_pd_KDs=(40.0,),
)


def test_every_certificate_of_a_run_that_meets_the_assumptions_holds(tmp_path):
    """Theorem 1's and Remark 5's bounds: on every episode of the tiny grid (which meets their
    assumptions) the worst ratio measured / bound is defined and at most 1, the cell file keeps
    each episode's ratio and the row the worst of them."""
    out = tmp_path / "b"
    payload = bm.benchmark(out, workers=1, progress=False, figures=False, certificates=True, **TINY)
    rows = {r["controller"]: r for r in payload["rows"]}
    assert set(rows) == {"dynamic", "joint_pd"} and rows["joint_pd"]["KD"] == 40.0
    for controller, r in rows.items():
        name = "joint_pd_KD-40_pd" if controller == "joint_pd" else "dynamic_alpha-1_pd"
        cell = json.loads((out / "cells" / f"{name}.json").read_text())
        ratios = [e["certificate_ratio"] for e in cell["result"]["per_episode"]]
        # a fixed target without noise: deterministic, one episode (with its certificates) for both seeds
        assert cell["result"]["deterministic"] and cell["result"]["seeds_represented"] == [0, 1]
        assert len(ratios) == 1 and all(v is not None for v in ratios), (controller, ratios)
        assert all(0.0 < v <= 1.0 for v in ratios), (controller, ratios)
        assert r["certificate_ratio"] == max(ratios) and r["certificate_episodes"] == 1
    assert payload["summary"]["checks"]["certificates_hold"] is True
    table = (out / "results.md").read_text()
    assert "certificate measured/bound" in table and "joint_pd K_D = 40" in table
    # a sweep without certificates does not reuse these cells (its settings differ)
    again = bm.benchmark(out, workers=1, progress=False, figures=False, **{**TINY, "joint_pd_KDs": ()})
    assert again["cells"]["reused"] == [] and again["rows"][0]["certificate_episodes"] is None


def test_a_ratio_above_one_is_reported_and_fails_the_command(tmp_path, monkeypatch, capsys):
    """The check can fail: a cell whose episode broke a bound makes the summary say so and the
    command exit 1."""
    real = bm.run_cell

    def broken(settings):
        data = real(settings)
        data["result"]["per_episode"][0]["certificate_ratio"] = 1.25
        return data

    monkeypatch.setattr(bm, "run_cell", broken)
    argv = ["benchmark", "--out", str(tmp_path / "b"), "--no-progress", "--no-figures", "--configs", "paper"]
    argv += ["--operators", "pd", "--episodes", "1", "--duration", "0.5", "--plant", "analytic", "--workers", "1"]
    rc = main(argv + ["--certificates", "--joint-pd", "20"])
    captured = capsys.readouterr()
    assert rc == 1
    assert "A GAIN CERTIFICATE FAILS" in captured.err and "joint_pd K_D=20 pd (ratio 1.25)" in captured.err
    assert "**1.25 (1/1)**" in captured.out


def test_the_default_grid_is_unchanged_and_joint_pd_cells_are_opt_in():
    cells, _ = bm.grid(operators=("zero", "pd"), configs=bm.CONFIGS)
    assert len(cells) == (len(bm.ALPHAS) + len(bm.KIS)) * 2 * 2
    assert all(not c["certificates"] and c["controller"] != "joint_pd" for c in cells)
    cells, notes = bm.grid(operators=("pd", "trained"), configs=bm.CONFIGS, joint_pd_KDs=(20.0, 40.0))
    jpd = [c for c in cells if c["controller"] == "joint_pd"]
    # the paper configuration only, no trained operator (none ships), the note says so
    assert [(c["KD"], c["operator"], c["config"]) for c in jpd] == [(20.0, "pd", "paper"), (40.0, "pd", "paper")]
    assert all(c["alpha"] is None and c["KI"] is None for c in jpd)
    assert any("joint_pd" in n and "trained" in n for n in notes)
    assert [bm.cell_name(c) for c in jpd] == ["joint_pd_KD-20_pd", "joint_pd_KD-40_pd"]


def test_the_default_table_has_no_certificate_column(tmp_path):
    payload = bm.benchmark(
        tmp_path / "b", alphas=(1.0,), KIs=(), operators=("zero",), episodes=1, duration=0.25, configs=("paper",),
        workers=1, progress=False, figures=False,
    )  # fmt: skip
    assert "certificate" not in bm.format_markdown(payload["rows"], payload["summary"])
    assert "certificates_hold" not in payload["summary"]["checks"]


@pytest.mark.parametrize(
    "kwargs, name",
    [
        (dict(joint_pd_KDs=(5.0,)), "joint_pd_KDs"),  # outside the preset's delay condition K_D > 10
        (dict(joint_pd_KDs=(-1.0,)), "joint_pd_KDs"),
        (dict(joint_pd_KDs=(20.0, 20.0)), "joint_pd_KDs"),
        (dict(joint_pd_KDs="20"), "joint_pd_KDs"),
        (dict(joint_pd_KDs=(20.0,), network="jitter"), "network"),
        (dict(certificates="yes"), "certificates"),
        (dict(alphas=(), KIs=(), joint_pd_KDs=()), "empty"),
    ],
)
def test_bad_joint_pd_and_certificate_arguments_are_value_errors(kwargs, name):
    with pytest.raises(ValueError, match=name):
        bm.grid(operators=("pd",), **kwargs)


def test_a_joint_pd_grid_alone_is_a_grid():
    cells, _ = bm.grid(alphas=(), KIs=(), operators=("pd",), joint_pd_KDs=(20.0,))
    assert [c["controller"] for c in cells] == ["joint_pd"]


def test_cli_rejects_a_damping_outside_the_delay_condition(capsys):
    with pytest.raises(SystemExit):
        main(["benchmark", "--joint-pd", "5"])
    assert "--joint-pd" in capsys.readouterr().err
