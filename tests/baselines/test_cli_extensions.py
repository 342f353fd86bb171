"""A controller, operator (a hostile one too), human operator model, plant, network preset,
reward term or scenario preset registered after the package is imported, and after the
command's parser is built, is a choice of every command that takes one: the parser accepts the
new name and its ``--help`` shows it.  The worked examples of docs/extending.md register the
names (examples/extending/)."""

from __future__ import annotations

import sys
import types
from importlib.machinery import ModuleSpec

import pytest
from extension_examples import restoring_registries

from consensus_env.cli import build_parser

#: The option of each registry, the commands that take it (with the options they require) and
#: the registration that adds the name ``NEW[registry]``.
NEW = {
    "controller": "lagged",
    "operator": "saturated",
    "plant": "euler",
    "network": "every_4th",
    "reward": "force_rate",
    "noise": "double",
    "scenario": "short_run",
    "human": "tremor",
    "hostile": "shove",
}
CASES = [
    # (registry, command, the option and its value, the command's other required options)
    ("controller", "evaluate", ["--controller", "lagged"], ["--operator", "pd", "--alpha", "1"]),
    ("controller", "train", ["--controller", "lagged"], ["--alpha", "1", "--timesteps", "10", "--seed", "0"]),
    ("controller", "optimal", ["--controller", "lagged"], ["--alpha", "1"]),
    ("controller", "failures", ["--controller", "lagged"], []),
    ("controller", "play", ["--controller", "lagged"], []),
    ("operator", "evaluate", ["--operator", "saturated"], ["--alpha", "1"]),
    ("operator", "evaluate", ["--against", "saturated"], ["--operator", "pd", "--alpha", "1"]),
    ("operator", "benchmark", ["--operators", "zero,saturated"], []),
    ("plant", "evaluate", ["--plant", "euler"], ["--operator", "pd", "--alpha", "1"]),
    ("plant", "benchmark", ["--plant", "euler"], []),
    ("plant", "train", ["--plant", "euler"], ["--alpha", "1", "--timesteps", "10", "--seed", "0"]),
    ("plant", "failures", ["--plant", "euler"], []),
    ("plant", "reproduce", ["--plant", "euler"], []),
    ("plant", "networks", ["--plant", "euler"], []),
    ("plant", "sluggish", ["--plant", "euler"], []),
    ("plant", "delay-margin", ["--plant", "euler"], []),
    ("network", "benchmark", ["--network", "every_4th"], []),
    ("reward", "evaluate", ["--weights", "force_rate=0.002"], ["--operator", "pd", "--alpha", "1"]),
    ("reward", "benchmark", ["--weights", "force_rate=0.002"], []),
    ("reward", "train", ["--weights", "force_rate=0.002"], ["--alpha", "1", "--timesteps", "10", "--seed", "0"]),
    ("noise", "train", ["--noise", "double"], ["--alpha", "1", "--timesteps", "10", "--seed", "0"]),
    ("scenario", "reproduce", ["--preset", "short_run"], []),
    ("human", "evaluate", ["--operator", "tremor"], ["--alpha", "1"]),
    ("human", "evaluate", ["--against", "tremor"], ["--operator", "pd", "--alpha", "1"]),
    ("human", "benchmark", ["--operators", "zero,tremor"], []),
    ("hostile", "failures", ["--trace", "shove"], []),
    ("controller", "attack", ["--controller", "lagged"], ["--out", "atk"]),
    ("network", "attack", ["--network", "every_4th"], ["--out", "atk"]),
]


@pytest.fixture
def example(monkeypatch):
    """Import an example file; what it registers is unregistered afterwards."""
    yield from restoring_registries(monkeypatch)


@pytest.fixture
def stub_sb3(monkeypatch):
    """``consensus-env train``'s parser checks that stable-baselines3 is installed but does not
    import it: a stand-in module lets the parser be built where it is not."""
    if "stable_baselines3" not in sys.modules:
        stub = types.ModuleType("stable_baselines3")
        stub.__spec__ = ModuleSpec("stable_baselines3", None)
        monkeypatch.setitem(sys.modules, "stable_baselines3", stub)


def _register(registry: str, load, monkeypatch) -> None:
    if registry == "noise":  # a named noise is an entry of the table (it has no registration function)
        from baselines.training.config import NOISE_PRESETS
        from consensus_env.scenarios import PAPER_NOISE

        monkeypatch.setitem(NOISE_PRESETS, "double", tuple(2 * v for v in PAPER_NOISE))
    elif registry == "scenario":
        from consensus_env.scenarios import register_scenario_preset

        register_scenario_preset("short_run", dict(alpha=2.0), duration=0.05)
    elif registry == "human":
        load("tremor_hand")
    elif registry == "hostile":  # the failure study runs every registered hostile operator
        from baselines.policies.hostile import ConstantPolicy
        from baselines.policies.registry import register_operator

        register_operator("shove", lambda context, seed: ConstantPolicy(0.0), description="pushes +X", kind="hostile")
    elif registry == "controller":
        load("lagged_servo")
    elif registry == "operator":
        load("saturated_operator")
    elif registry == "plant":
        load("euler_plant")
    elif registry == "reward":
        load("force_rate_reward")
    else:
        from consensus_env.network import Network, register_preset

        loss = load("every_kth_loss")
        register_preset("every_4th", lambda: Network.paper(loss=loss.EveryKth(4)), "every 4th packet lost")


def _subparser(parser, command: str):
    action = next(a for a in parser._actions if a.dest == "command")
    return action.choices[command]


@pytest.mark.parametrize(
    "registry, command, option, required", CASES, ids=lambda v: "-".join(v) if isinstance(v, list) else v
)
def test_a_name_registered_later_is_a_choice_of_the_command(
    registry, command, option, required, example, stub_sb3, monkeypatch
):
    parser = build_parser()
    sub = _subparser(parser, command)
    before = sub.format_help()  # the command's module is imported and its options built now
    assert NEW[registry] not in before
    _register(registry, example, monkeypatch)
    args = parser.parse_args([command, *option, *required])
    dest = option[0].lstrip("-").replace("-", "_")
    value = getattr(args, dest)
    name = NEW[registry]
    if registry == "reward":
        assert value == {name: 0.002}
    else:
        assert value == name or name in value
    assert name in sub.format_help()


@pytest.mark.parametrize("registry, command, option, required", CASES[:1] + CASES[5:6] + CASES[8:9])
def test_an_unregistered_name_is_still_refused(registry, command, option, required, capsys, stub_sb3):
    with pytest.raises(SystemExit) as exc:
        build_parser().parse_args([command, *option, *required])
    assert exc.value.code == 2 and NEW[registry] in capsys.readouterr().err
