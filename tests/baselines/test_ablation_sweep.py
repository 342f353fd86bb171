"""The training ablation's sweep on the shared runner (``consensus_env.backends.run_tasks``): a
tiny sweep (one run of a few agent steps, two scoring episodes) trains and scores once; a
second sweep into the same directory reuses the run's own records and prints the same line."""

import json

import pytest

pytest.importorskip("stable_baselines3")

from baselines.training import ablation  # noqa: E402

pytestmark = pytest.mark.train

TINY = dict(timesteps=100, score_episodes=2)
ARGV = [
    "run",
    "--settings",
    "working",
    "--seeds",
    "1",
    "--alphas",
    "0.05",
    "--timesteps",
    "100",
    "--score-episodes",
    "2",
]


def _files(root):
    return {p.relative_to(root).as_posix(): p.stat().st_mtime_ns for p in sorted(root.rglob("*")) if p.is_file()}


def _refuse(*args, **kwargs):
    raise AssertionError("a finished run was trained or evaluated again")


def test_a_tiny_sweep_resumes_without_recomputing(tmp_path, monkeypatch, capsys):
    first = ablation.run_sweep(tmp_path, ["working"], [1], [0.05], jobs=1, **TINY)
    assert capsys.readouterr().out == ablation.format_record(first[0]) + "\n"
    (record,) = first
    assert (record["setting"], record["algo"], record["alpha"], record["seed"], record["n"]) == (
        "working",
        "ppo",
        0.05,
        1,
        2,
    )
    assert record["diff"] == pytest.approx(record["return"] - record["pd_return"], abs=1e-12)  # a paired mean
    run_dir = tmp_path / "runs" / ablation.run_name("working", "ppo", 0.05, 1)
    (score,) = run_dir.glob("score*.json")
    assert json.loads(score.read_text()) == record
    files = _files(tmp_path)
    printed = ablation.format_record(record) + "\n"

    # a second sweep, in this process (one worker), may neither train nor evaluate
    from baselines.experiments import evaluate
    from baselines.training import run

    monkeypatch.setattr(run, "train_config", _refuse)
    monkeypatch.setattr(evaluate, "evaluate", _refuse)
    assert ablation.run_sweep(tmp_path, ["working"], [1], [0.05], jobs=1, **TINY) == first
    assert capsys.readouterr().out == printed
    assert ablation.main([*ARGV, "--out", str(tmp_path), "--workers", "1"]) == 0
    assert capsys.readouterr().out == printed
    assert ablation.main([*ARGV, "--out", str(tmp_path), "--jobs", "1"]) == 0
    assert capsys.readouterr().out == printed
    assert _files(tmp_path) == files  # nothing written, nothing rewritten


def test_bad_options_are_refused_by_name(tmp_path, capsys):
    with pytest.raises(ValueError, match="backend"):
        ablation.run_sweep(tmp_path, ["working"], [1], [0.05], backend="cluster", **TINY)
    with pytest.raises(ValueError, match="jobs"):
        ablation.run_sweep(tmp_path, ["working"], [1], [0.05], jobs=0, **TINY)
    with pytest.raises(ValueError, match="setting"):
        ablation.run_sweep(tmp_path, ["nope"], [1], [0.05], jobs=1, **TINY)
    for flag in ("--jobs", "--workers"):
        with pytest.raises(SystemExit) as exit_:
            ablation.main([*ARGV, "--out", str(tmp_path), flag, "0"])
        assert exit_.value.code == 2 and f"{flag}: workers must be" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []
