"""What ``import consensus_env`` and ``consensus-env --help`` import: the package registers its
environments and imports nothing else; the top-level help imports no subcommand; the names of the
package are its submodules' very objects, imported on first use."""

from __future__ import annotations

import argparse
import importlib
import subprocess
import sys
from pathlib import Path

import pytest

import consensus_env as ce
from consensus_env import cli

REPO = Path(__file__).resolve().parents[2]
#: Packages that ``consensus-env --help`` must not import (each costs start-up time).
HEAVY = ("numba", "pymunk", "torch", "stable_baselines3", "pettingzoo", "gymnasium", "numpy", "matplotlib", "pygame")
#: Standard-library modules that the package's start-up need not import (together about half of
#: what ``import consensus_env`` cost): importlib.abc brings importlib.resources, tempfile, weakref
#: and random; typing is several ms by itself.
SLOW_STDLIB = ("typing", "importlib.abc", "importlib.resources", "tempfile", "weakref", "random")


def _imported(code: str) -> set[str]:
    """``sys.modules`` of a fresh interpreter once it has run ``code`` (even if it exits)."""
    dump = "import atexit, sys; atexit.register(lambda: print('MODULES', *sorted(sys.modules), file=sys.stderr))\n"
    out = subprocess.run([sys.executable, "-c", dump + code], capture_output=True, text=True, cwd=REPO, check=False)
    assert out.returncode == 0, out.stderr[-2000:]
    (line,) = [line for line in out.stderr.splitlines() if line.startswith("MODULES ")]
    return set(line.split()[1:])


def _slow_stdlib(code: str) -> list[str]:
    """The modules of SLOW_STDLIB that ``code`` imports and a bare interpreter (its ``site``) does not."""
    return sorted(m for m in (_imported(code) - _imported("pass")) if m in SLOW_STDLIB)


TOP_LEVEL_HELP = "import sys; from consensus_env.cli import main; sys.argv = ['consensus-env', '--help']; main()"


def test_the_top_level_help_imports_no_subcommand_and_no_heavy_package():
    mods = _imported(TOP_LEVEL_HELP)
    assert "consensus_env.cli" in mods  # the reading is of the real command
    ours = sorted(m for m in mods if m.split(".")[0] in ("consensus_env", "baselines"))
    assert ours == [
        "consensus_env",
        "consensus_env.cli",
        "consensus_env.envs",
        "consensus_env.envs.registration",
        "consensus_env.lazy",
    ]
    assert not [m for m in mods if m.split(".")[0] in HEAVY]


@pytest.mark.parametrize("code", [TOP_LEVEL_HELP, "import consensus_env"])
def test_the_package_start_up_imports_no_slow_standard_module(code):
    assert _slow_stdlib(code) == []


def test_the_reading_sees_a_slow_standard_module():
    """The check above can fail: what the package imports is read, what ``site`` imports is not."""
    assert {"typing", "importlib.abc"} <= set(_slow_stdlib("import consensus_env, typing, importlib.abc"))


def test_the_reading_sees_a_subcommand_import():
    """The check above can fail: asking for one subcommand's help imports that subcommand."""
    mods = _imported(
        "import sys; from consensus_env.cli import main; sys.argv = ['consensus-env', 'replay', '--help']; main()"
    )
    assert "consensus_env.apps.replay" in mods and "numpy" in mods
    assert not [m for m in mods if m.startswith(("baselines", "consensus_env.apps.reproduce"))]


@pytest.mark.parametrize("name", list(cli.SUBCOMMANDS))
def test_a_subcommand_help_shows_its_own_options(name, capsys):
    module = importlib.import_module(cli.SUBCOMMANDS[name][0])
    own = argparse.ArgumentParser()
    module.add_arguments(own)
    flags = [s for a in own._actions for s in a.option_strings if s not in ("-h", "--help")]
    assert flags
    with pytest.raises(SystemExit) as exit_:
        cli.main([name, "--help"])
    assert exit_.value.code == 0
    text = capsys.readouterr().out
    assert [f for f in flags if f not in text] == []


def test_a_subcommand_still_rejects_unknown_options(capsys):
    with pytest.raises(SystemExit) as exit_:
        cli.main(["failures", "--no-such-option"])
    assert exit_.value.code == 2 and "--no-such-option" in capsys.readouterr().err


@pytest.mark.parametrize(
    "code",
    [
        "import consensus_env, gymnasium, pettingzoo",  # the registries imported after the package
        "import consensus_env, pettingzoo, gymnasium",  # pettingzoo imports gymnasium half-way through itself
        "import gymnasium, pettingzoo, consensus_env",  # ... and before it
        "import gymnasium, consensus_env, pettingzoo",
    ],
)
def test_import_consensus_env_registers_the_envs_in_any_import_order(code):
    check = (
        "; from consensus_env.envs.registration import GYM_ID, GYM_ID_V0; "
        "assert GYM_ID in gymnasium.registry and GYM_ID_V0 in gymnasium.registry; "
        "assert GYM_ID in pettingzoo.parallel_registry and GYM_ID in pettingzoo.aec_registry; "
        "assert gymnasium.make(GYM_ID).unwrapped.__class__.__name__ == 'OperatorEnv'"
    )
    out = subprocess.run([sys.executable, "-c", code + check], capture_output=True, text=True, cwd=REPO)
    assert out.returncode == 0, out.stderr[-2000:]


def test_without_consensus_env_nothing_is_registered():
    """The check above can fail: the ids are there only because ``import consensus_env`` put them."""
    code = "import gymnasium; assert 'consensus_env/Operator-v1' not in gymnasium.registry"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO)
    assert out.returncode == 0, out.stderr[-2000:]


def test_import_consensus_env_imports_only_the_registration():
    mods = _imported("import consensus_env")
    assert sorted(m for m in mods if m.startswith("consensus_env")) == [
        "consensus_env",
        "consensus_env.envs",
        "consensus_env.envs.registration",
        "consensus_env.lazy",
    ]
    assert not [m for m in mods if m.split(".")[0] in HEAVY]


@pytest.mark.parametrize("name", ce.__all__)
def test_every_public_name_is_its_home_modules_object(name):
    home = ce._HOME[name]
    assert getattr(ce, name) is getattr(importlib.import_module(f"consensus_env.{home}"), name)
    assert name in dir(ce)


def test_the_homes_list_exactly_the_public_names():
    assert sorted(ce._HOME) == sorted(ce.__all__)


def test_submodules_and_unknown_names():
    assert ce.network is importlib.import_module("consensus_env.network")
    with pytest.raises(AttributeError, match="no_such_name"):
        ce.no_such_name  # noqa: B018
    from consensus_env import envs

    assert envs.OperatorEnv is importlib.import_module("consensus_env.envs.gym_env").OperatorEnv
    assert envs.core is importlib.import_module("consensus_env.envs.core")
    with pytest.raises(AttributeError, match="no_such_name"):
        envs.no_such_name  # noqa: B018
