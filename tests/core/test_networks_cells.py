"""``consensus-env networks`` on the shared sweep runner: every study is a set of cells (one
simulation each) cached under ``OUT/cells``; the cached results are the study functions' own,
a second run computes nothing and prints the same tables, a changed setting recomputes, and
the number of workers changes nothing."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import consensus_env as ce
from consensus_env.apps import networks as nw

REPO = Path(__file__).resolve().parents[2]
STUDY_FUNCTIONS = {
    "alpha0": nw.alpha0_study,
    "alpha10": nw.alpha10_study,
    "switching": nw.switching_study,
    "effort": nw.effort_study,
}


def _differences(a, b, path="") -> list[str]:
    """Where ``a`` and ``b`` differ: keys and their order, types, array dtypes, shapes and values."""
    if isinstance(a, dict):
        if not isinstance(b, dict) or list(a) != list(b):
            return [f"{path}: keys {list(a)} != {list(b) if isinstance(b, dict) else b!r}"]
        return [d for k in a for d in _differences(a[k], b[k], f"{path}/{k}")]
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        ok = isinstance(a, np.ndarray) and isinstance(b, np.ndarray) and a.dtype == b.dtype
        return [] if ok and a.shape == b.shape and np.array_equal(a, b) else [f"{path}: arrays differ"]
    if isinstance(a, (list, tuple)):
        if type(a) is not type(b) or len(a) != len(b):
            return [f"{path}: {a!r} != {b!r}"]
        return [d for i, (x, y) in enumerate(zip(a, b)) for d in _differences(x, y, f"{path}[{i}]")]
    return [] if type(a) is type(b) and a == b else [f"{path}: {a!r} != {b!r}"]


def test_the_comparison_sees_a_difference():
    """The check the tests below rest on can fail."""
    assert _differences({"t": np.zeros(2)}, {"t": np.zeros(2)}) == []
    assert _differences({"t": np.zeros(2)}, {"t": np.array([0.0, 1e-300])}) == ["/t: arrays differ"]
    assert _differences({"a": 1, "b": 2}, {"b": 2, "a": 1})
    assert _differences([1.0], [1])  # an int is not a float


def test_each_cached_result_is_the_study_function_called_directly(tmp_path):
    """Through the runner (cells computed, written as JSON, read back) every study's result is
    the study function's with the same settings: arrays as arrays, key for key, bit for bit; and
    each cell file holds the task it was made from."""
    first = nw.run_studies(tmp_path, plant="analytic", quick=True, figures=False, workers=1)
    names = [n for s in nw.STUDIES for n in nw.study_tasks(s, "analytic", **nw.quick_settings(s, True))]
    assert first["computed"] == names and first["reused"] == []
    again = nw.run_studies(tmp_path, plant="analytic", quick=True, figures=False, workers=1)
    assert again["computed"] == [] and again["reused"] == names
    for study, fn in STUDY_FUNCTIONS.items():
        settings = nw.quick_settings(study, True)
        direct = fn("analytic", **settings)
        assert _differences(again["results"][study], direct) == [], study
        assert again["text"][study] == first["text"][study]
        for name, task in nw.study_tasks(study, "analytic", **settings).items():
            saved = json.loads((tmp_path / "cells" / f"{name}.json").read_text())
            assert saved["task"] == task and saved["task"]["plant"] == "analytic"
    # an independent computation of one cell: the free run at constant delays, from its trajectory
    tr = ce.simulate(ce.paper_scenario(alpha=0.0, plant="analytic"), 6.0, record_every=20)
    spread = np.linalg.norm(tr.x - tr.x.mean(axis=1, keepdims=True), axis=-1).max(axis=-1)
    alone = dict(
        t=tr.t,
        spread=spread,
        mean=tr.x.mean(axis=1),
        status=tr.status,
        final=tr.x[-1].mean(axis=0),
        final_spread=float(spread[-1]),
    )
    assert _differences(again["results"]["alpha0"]["runs"][("constant 0.5 s", "free")], alone) == []
    rows = again["results"]["effort"]["rows"]
    assert [r["ratio"] for r in rows if r["network"] == "paper"] == [1.0, 1.0, 1.0]


def test_a_changed_setting_is_a_changed_task():
    """Another plant or --quick changes every cell's task (so the runner recomputes it); the
    quick grid of alpha10 is a part of the full one."""
    for study in nw.STUDIES:
        quick = nw.study_tasks(study, "analytic", **nw.quick_settings(study, True))
        full = nw.study_tasks(study, "analytic")
        pymunk = nw.study_tasks(study, "pymunk", **nw.quick_settings(study, True))
        assert list(pymunk) == list(quick) and all(pymunk[k] != quick[k] for k in quick)
        assert set(quick) <= set(full) and all(full[k] != quick[k] for k in quick)
    assert len(nw.study_tasks("alpha10", "analytic")) == 24 and len(nw.study_tasks("effort", "analytic")) == 12


def test_bad_input_is_a_value_error_naming_it(tmp_path, capsys):
    with pytest.raises(ValueError, match="study"):
        nw.study_tasks("alpha5")
    with pytest.raises(ValueError, match="plant"):
        nw.study_tasks("alpha0", "euler")
    with pytest.raises(ValueError, match="periods"):
        nw.study_tasks("alpha0", periods=10)
    with pytest.raises(ValueError, match="backend"):
        nw.run_studies(tmp_path, ["alpha0"], backend="cluster")
    assert not (tmp_path / "cells").exists()  # refused before anything is written
    from consensus_env.cli import main

    assert main(["networks", "--backend", "ray", "--workers", "2", "--out", str(tmp_path)]) == 2
    assert "workers" in capsys.readouterr().err


def _program() -> Path:
    program = Path(sys.executable).with_name("consensus-env")
    if not program.exists():
        pytest.skip("the consensus-env console script is not installed beside this python")
    return program


def _run(cwd: Path, *argv: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")])}
    quick = ["networks", "--quick", "--plant", "analytic", "--no-progress"]
    proc = subprocess.run([str(_program()), *quick, *argv], cwd=cwd, env=env, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return proc


def _stamps(directory: Path) -> dict[str, int]:
    return {p.name: p.stat().st_mtime_ns for p in sorted(directory.glob("*.json"))}


def test_the_command_as_typed_reuses_every_cell_and_prints_the_same_tables(tmp_path):
    """The installed program from another directory with a relative --out: a second run
    computes nothing (no cell file is rewritten) and prints the same tables; another plant
    recomputes the cells it changes; two workers print what one worker printed."""
    pytest.importorskip("matplotlib")
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    one = _run(elsewhere, "--out", "rel/a", "--workers", "1")
    cells = elsewhere / "rel" / "a" / "cells"
    stamps = _stamps(cells)
    assert len(stamps) == 23 and "23 run(s) computed, 0 reused" in one.stderr
    assert "figure: rel/a/networks_alpha0.png" in one.stdout
    assert (elsewhere / "rel" / "a" / "networks_switching.png").stat().st_size > 1000
    for study in nw.STUDIES:
        assert f"## {study} (analytic plant)" in one.stdout
    again = _run(elsewhere, "--out", "rel/a", "--workers", "1")
    assert "0 run(s) computed, 23 reused" in again.stderr
    assert again.stdout == one.stdout and _stamps(cells) == stamps
    other = _run(elsewhere, "--out", "rel/a", "--study", "alpha0", "--plant", "pymunk", "--no-figures")
    assert "4 run(s) computed, 0 reused" in other.stderr and "(pymunk plant)" in other.stdout
    changed = {k for k, v in _stamps(cells).items() if v != stamps[k]}
    assert changed == {f"{k}.json" for k in nw.study_tasks("alpha0")}
    back = _run(elsewhere, "--out", "rel/a", "--workers", "1")
    assert "4 run(s) computed, 19 reused" in back.stderr and back.stdout == one.stdout
    two = _run(elsewhere, "--out", "rel/b", "--workers", "2")
    assert "23 run(s) computed, 0 reused" in two.stderr
    assert two.stdout == one.stdout.replace("rel/a/", "rel/b/")
