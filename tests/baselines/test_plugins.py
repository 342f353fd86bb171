"""Plugins (consensus_env.plugins): ``consensus-env --plugin MODULE|FILE.py`` and the installed
entry points of ``consensus_env.plugins`` register their extensions before the subcommand reads
its choices, once per process, in the benchmark's worker processes too; a broken plugin is a
one-line usage error naming it.  The plugin is the worked example of docs/extending.md
(examples/extending/saturated_operator.py, which registers the operator ``saturated``)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
from extension_examples import EXAMPLES, restoring_registries

from consensus_env import backends, cli
from consensus_env import plugins as plug

REPO = Path(__file__).resolve().parents[2]
SATURATED = EXAMPLES / "saturated_operator.py"
#: The modules the tests import as plugins (removed from sys.modules afterwards).
PLUGIN_MODULES = ("saturated_operator", "demo_plugin_ops", "demo_broken_plugin")
EVALUATE = ["evaluate", "--operator", "saturated", "--alpha", "1"]


@pytest.fixture
def fresh(monkeypatch):
    """A process that has loaded no plugin; afterwards the registries, sys.path, sys.modules and
    the plugin record are as they were."""
    monkeypatch.setattr(plug, "_installed_done", False)
    for name in ("_entry_points", "_given", "_path"):
        monkeypatch.setattr(plug, name, {})
    monkeypatch.setattr(sys, "path", list(sys.path))
    restore = restoring_registries(monkeypatch)
    next(restore)
    yield plug
    for name in PLUGIN_MODULES:
        sys.modules.pop(name, None)
    next(restore, None)


def _usage_error(capsys, argv) -> str:
    with pytest.raises(SystemExit) as exit_:
        cli.main(argv)
    assert exit_.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    # the usage (its first line and its indented continuations), then one line of error
    assert err[0].startswith("usage:") and all(line.startswith(" ") for line in err[1:-1])
    assert err[-1].startswith("consensus-env") and ": error: " in err[-1]
    return err[-1]


def _evaluate_help(capsys, argv) -> str:
    with pytest.raises(SystemExit) as exit_:
        cli.main([*argv, "evaluate", "--help"])
    assert exit_.value.code == 0
    return capsys.readouterr().out


def test_without_the_plugin_the_operator_is_refused(fresh, capsys):
    """The checks below can fail: ``saturated`` is not an operator until its plugin loads."""
    assert "saturated" in _usage_error(capsys, EVALUATE)
    assert "saturated" not in _evaluate_help(capsys, [])


@pytest.mark.parametrize("form", ["file", "module", "relative file"])
def test_a_plugin_given_by_plugin_is_an_operator_of_evaluate(form, fresh, capsys, monkeypatch):
    if form == "file":
        spec = str(SATURATED)
    else:  # from the current directory, which the console script does not put on sys.path
        monkeypatch.chdir(EXAMPLES)
        sys.path[:] = [p for p in sys.path if p not in ("", str(EXAMPLES))]
        spec = "saturated_operator" if form == "module" else "./saturated_operator.py"
    args = cli.build_parser().parse_args(["--plugin", spec, *EVALUATE])
    assert args.operator == "saturated" and args.plugin == [spec]
    assert "saturated" in _evaluate_help(capsys, ["--plugin", spec])  # listed in --help (a second load)
    state = plug.loaded_plugins()
    assert state.given == (("saturated_operator",) if form == "module" else (str(SATURATED),))
    assert state.path == ((str(EXAMPLES),) if form == "module" else ())


@pytest.mark.parametrize("where", ["after the command", "after its options", "as --plugin=SPEC"])
def test_a_plugin_given_after_the_command_loads_before_its_choices_are_read(where, fresh, capsys):
    """``--plugin`` after the subcommand (even after the option that names the plugin's operator)
    loads before the subcommand parses, as one given before it does; after ``--`` it is not taken."""
    spec = str(SATURATED)
    argv = {
        "after the command": ["evaluate", "--plugin", spec, "--operator", "saturated", "--alpha", "1"],
        "after its options": [*EVALUATE, "--plugin", spec],
        "as --plugin=SPEC": [*EVALUATE, f"--plugin={spec}"],
    }[where]
    args = cli.build_parser().parse_args(argv)
    assert args.operator == "saturated" and args.plugin == [spec]
    assert "saturated" in _evaluate_help(capsys, [])  # loaded in this process (the fixture undoes it)
    assert cli._plugins_first(["evaluate", "--", "--plugin", spec]) == ["evaluate", "--", "--plugin", spec]


def test_two_loads_register_once(fresh):
    from baselines.policies.registry import operator_names

    assert plug.load_plugin(SATURATED) == plug.load_plugin(str(SATURATED)) == str(SATURATED)
    assert plug.load_plugin("saturated_operator") == "saturated_operator"  # the module the file was loaded as
    assert list(operator_names()).count("saturated") == 1
    # the check can fail: importing the file again registers again, which the registry refuses
    sys.modules.pop("saturated_operator")
    with pytest.raises(plug.PluginError, match="'saturated' is already a registered operator"):
        plug.load_plugin(SATURATED)


def test_the_top_level_help_lists_the_option(capsys):
    with pytest.raises(SystemExit):
        cli.main(["--help"])
    assert "--plugin MODULE|FILE.py" in capsys.readouterr().out


@pytest.mark.parametrize(
    "spec, message",
    [
        ("no_such_plugin_module", "plugin 'no_such_plugin_module' failed to load: ModuleNotFoundError"),
        ("missing/file.py", "plugin='missing/file.py' is not a Python file"),
        ("not a module", "plugin='not a module' is neither a module name nor a FILE.py path"),
    ],
)
def test_a_plugin_that_cannot_be_found_is_a_usage_error(spec, message, fresh, capsys):
    assert message in _usage_error(capsys, ["--plugin", spec, *EVALUATE])


def test_a_plugin_that_raises_is_a_one_line_usage_error(fresh, capsys, tmp_path):
    bad = tmp_path / "demo_broken_plugin.py"
    bad.write_text('raise RuntimeError("the plugin is broken\\non two lines")\n')
    line = _usage_error(capsys, ["--plugin", str(bad), *EVALUATE])
    assert line == (
        f"consensus-env: error: plugin {str(bad)!r} failed to load: RuntimeError: the plugin is broken on two lines"
    )
    assert "demo_broken_plugin" not in sys.modules and plug.loaded_plugins().given == ()


# --- installed plugins: a distribution's metadata on sys.path, as pip writes it -----------------------

PLUGIN_CODE = """
    from baselines.policies.registry import register_operator

    CALLS = []


    def _factory(context, seed):
        return lambda obs: 0.0 * obs[..., :2]


    register_operator("demo_still", _factory, description="applies no force (a plugin's operator)")


    def register():
        CALLS.append(1)
        register_operator("demo_still_too", _factory, description="applies no force (registered by a callable)")
"""


def _install(tmp_path, monkeypatch, entry_points: str, module: str = PLUGIN_CODE) -> None:
    """A distribution ``demo-plugin`` on sys.path with ``entry_points`` in the plugin group."""
    info = tmp_path / "demo_plugin-1.0.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: demo-plugin\nVersion: 1.0\n")
    (info / "entry_points.txt").write_text(f"[{plug.GROUP}]\n{textwrap.dedent(entry_points)}")
    (tmp_path / "demo_plugin_ops.py").write_text(textwrap.dedent(module))
    monkeypatch.syspath_prepend(str(tmp_path))


def test_an_installed_entry_point_is_loaded_once(fresh, tmp_path, monkeypatch, capsys):
    _install(tmp_path, monkeypatch, "still = demo_plugin_ops\nstill_too = demo_plugin_ops:register\n")
    parser = cli.build_parser()
    assert parser.parse_args(["evaluate", "--operator", "demo_still_too", "--alpha", "1"]).operator == "demo_still_too"
    help_ = _evaluate_help(capsys, [])  # a second parser in the same process: nothing is loaded again
    assert "demo_still," in help_ and "demo_still_too" in help_
    assert sys.modules["demo_plugin_ops"].CALLS == [1]
    assert plug.load_plugins() == () and plug.loaded_plugins().installed
    # a fresh process record loads them again (the callable runs, and refuses a second registration)
    plug._installed_done, plug._entry_points = False, {}
    with pytest.raises(plug.PluginError, match="already a registered operator"):
        plug.load_plugins()


def test_the_entry_points_load_in_name_order(fresh, tmp_path, monkeypatch):
    _install(tmp_path, monkeypatch, "b_second = demo_plugin_ops:register\na_first = demo_plugin_ops\n")
    assert plug.load_plugins() == ("a_first = demo_plugin_ops", "b_second = demo_plugin_ops:register")


@pytest.mark.parametrize(
    "entry, expected",
    [
        ("broken = demo_plugin_ops", "failed to load: RuntimeError: the plugin is broken"),
        ("broken = demo_plugin_ops:fail", "failed: ZeroDivisionError: division by zero"),
        ("broken = demo_plugin_ops:NUMBER", "is neither a module nor a callable: 3"),
        ("broken = demo_plugin_ops:no_such_name", "failed to load: AttributeError"),
    ],
)
def test_a_broken_entry_point_is_a_one_line_usage_error_naming_it(
    entry, expected, fresh, tmp_path, monkeypatch, capsys
):
    raises = "raise RuntimeError('the plugin is broken')" if entry.endswith("demo_plugin_ops") else ""
    code = f"NUMBER = 3\n\n\ndef fail():\n    return 1 / 0\n\n\n{raises}\n"
    _install(tmp_path, monkeypatch, entry + "\n", module=code)
    line = _usage_error(capsys, EVALUATE)
    name = f"'{entry}' (group 'consensus_env.plugins', distribution 'demo-plugin')"
    assert line.startswith(f"consensus-env evaluate: error: plugin entry point {name} ") and expected in line


# --- worker processes ---------------------------------------------------------------------------------


def test_without_the_plugin_record_a_worker_does_not_know_the_operator(fresh, monkeypatch, tmp_path):
    """The benchmark test below can fail: a spawned worker is a fresh interpreter, which knows the
    operator only because it loads the calling process's plugins first."""
    from baselines.experiments import cells

    plug.load_plugin(SATURATED)
    settings = [cells._settings("dynamic", a, None, "saturated", 1, 0, 1.0, "paper", "analytic") for a in (10.0, 0.05)]
    monkeypatch.setattr(backends, "loaded_plugins", plug.PluginState)  # the record withheld from the workers
    with pytest.raises(ValueError, match="saturated"):
        backends.run_tasks(cells.run_cell, settings, lambda task, result: None, workers=2)


def test_a_plugin_that_fails_only_in_a_worker_is_a_plugin_error_naming_it(fresh, tmp_path):
    """A plugin that loads here but raises in a spawned worker is a PluginError that names the
    plugin and its exception (not a BrokenProcessPool with the cause lost in the worker's
    stderr); the same run with a plugin that loads everywhere gives every task's result."""
    plugin = tmp_path / "demo_broken_plugin.py"
    plugin.write_text(
        textwrap.dedent(
            """
            import multiprocessing
            if multiprocessing.parent_process() is not None:
                raise RuntimeError("no licence server in a worker")
            """
        )
    )
    plug.load_plugin(plugin)
    got = []
    with pytest.raises(plug.PluginError) as err:
        backends.run_tasks(abs, [-1, -2, -3], lambda task, result: got.append(result), workers=2)
    message = str(err.value)
    assert "could not load the plugins" in message and "demo_broken_plugin.py" in message
    assert "RuntimeError: no licence server in a worker" in message and "\n" not in message
    assert got == []
    plugin.write_text("LOADED = True\n")  # the same file, now loadable in the workers too
    backends.run_tasks(abs, [-1, -2, -3], lambda task, result: got.append(result), workers=2)
    assert sorted(got) == [1, 2, 3]


def test_the_benchmark_on_two_workers_runs_a_plugin_operator(fresh, tmp_path):
    """The installed program, run from the plugin's directory with the plugin named as a module:
    every cell is computed in a worker process, and equals the same cell computed here."""
    from baselines.experiments import cells

    out = tmp_path / "bench"
    program = Path(sys.executable).with_name("consensus-env")
    if not program.exists():
        pytest.skip("the consensus-env console script is not installed beside this python")
    argv = [str(program), "--plugin", "saturated_operator", "benchmark", "--quick", "--operators", "saturated"]
    argv += ["--duration", "1", "--plant", "analytic", "--workers", "2", "--no-figures", "--no-progress"]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")])}
    run = subprocess.run([*argv, "--out", str(out)], cwd=EXAMPLES, env=env, capture_output=True, text=True)
    assert run.returncode == 0, run.stderr[-3000:]
    assert "5 cell(s) computed, 0 reused" in run.stdout
    files = sorted((out / "cells").glob("*.json"))
    assert len(files) == 5
    done = [json.loads(f.read_text()) for f in files]
    assert {d["settings"]["operator"] for d in done} == {"saturated"}
    plug.load_plugin(SATURATED)
    for d in done[:2]:  # an independent computation of two of the cells, in this process
        here = json.loads(json.dumps(cells.run_cell(d["settings"]), allow_nan=False))
        assert here["result"]["per_episode"] == d["result"]["per_episode"]
        assert here["trajectory"] == d["trajectory"]


def test_ray_tasks_run_a_plugin_operator(fresh):
    """Ray's workers load the calling process's plugins too: a cell of the plugin's operator run
    as a Ray task (a local instance) equals the same cell computed here."""
    ray = pytest.importorskip("ray")
    assert not ray.is_initialized()
    from baselines.experiments import cells

    plug.load_plugin(SATURATED)
    settings = cells._settings("dynamic", 0.05, None, "saturated", 1, 0, 1.0, "paper", "analytic")
    got = []
    backends.run_tasks(cells.run_cell, [settings], lambda task, result: got.append(result), backend="ray")
    assert not ray.is_initialized()
    assert [r["result"]["per_episode"] for r in got] == [cells.run_cell(settings)["result"]["per_episode"]]
