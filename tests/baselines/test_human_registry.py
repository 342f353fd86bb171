"""baselines.policies.registry.register_human_model: a human operator model is checked when it is
registered, registered once (again only as the same entry), and is at once a model of
baselines.policies.human.MODELS and an operator of kind "human" (the worked example of
docs/extending.md, examples/extending/tremor_hand.py)."""

from __future__ import annotations

import json
import os

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")

import gymnasium as gym
import numpy as np
import pytest
from extension_examples import restoring_registries

from baselines.experiments.evaluate import evaluate
from baselines.experiments.fit_human import fit
from baselines.policies import registry
from baselines.policies.human import MODELS, DelayedPD, HumanModel, check_model, fitted_record
from baselines.policies.registry import register_human_model
from consensus_env.envs import GYM_ID
from consensus_env.envs.core import OBS, VEL_SCALE

FAST = dict(engage_time=0.5, duration=2.0)
KW = dict(alpha=10.0, controller="dynamic", engage_time=0.5, duration=2.0, plant="analytic")


@pytest.fixture
def example(monkeypatch):
    """Import an example file; what it registers is unregistered afterwards (also what a test registers)."""
    yield from restoring_registries(monkeypatch)


class Spring(HumanModel):
    """``F = -k e``: a valid model to spoil in the checks below."""

    PARAMETERS = {"k": (10.0, False)}
    NOISE = ()

    def _force(self, k, obs, e, v):
        return -self.k * e


def _spoilt(**attrs):
    return type("Spoilt", (Spring,), attrs)


def test_the_example_is_a_model_and_an_operator_applying_its_formula(example):
    module = example("tremor_hand")
    assert MODELS["tremor"] is module.TremorHand
    assert registry.operator_names("human")[-1] == "tremor"
    entry = registry.operator_entry("tremor")
    assert entry.options == ("kp", "kd", "amplitude", "frequency") and entry.kind == "human"
    env = gym.make(GYM_ID, **FAST)
    cfg = env.unwrapped.config
    policy = registry.make_operator("tremor", env, amplitude=3.0, frequency=4.0, seed=0)
    assert registry.deterministic_operator(policy)
    obs, _ = env.reset(seed=0)
    for k in range(30):
        a = policy(obs)
        e = obs[OBS.OWN_POSITION].astype(np.float64) * cfg.reach
        v = obs[OBS.OWN_VELOCITY].astype(np.float64) * VEL_SCALE
        F = -15.0 * v - 30.0 * e + 3.0 * np.sin(2 * np.pi * 4.0 * k * cfg.action_period)
        np.testing.assert_allclose(a, F / cfg.max_force, rtol=1e-5, atol=1e-6)
        obs, *_ = env.step(a)
    with pytest.raises(ValueError, match="frequency must be a finite number > 0"):
        registry.make_operator("tremor", env, frequency=0.0)
    with pytest.raises(ValueError, match="takes no option"):
        registry.make_operator("tremor", env, lag=0.1)


def test_the_examples_operator_runs_in_evaluate_and_from_a_fitted_file(example, tmp_path):
    """Without its tremor the model is the paper's PD human: the same episodes as ``"pd"``; with
    it, the episodes differ, and ``evaluate("tremor")`` is the model object's own evaluation."""
    module = example("tremor_hand")
    still = tmp_path / "still.json"
    still.write_text(json.dumps(fitted_record("tremor", {"amplitude": 0.0})))
    pd = evaluate("pd", seeds=[0, 1], **KW)["per_episode"]
    calm = evaluate(f"human:{still}", seeds=[0, 1], **KW)["per_episode"]
    assert [e["return"] for e in calm] == [e["return"] for e in pd]
    named = evaluate("tremor", seeds=[0, 1], **KW)["per_episode"]
    env = gym.make(GYM_ID, **FAST)
    direct = evaluate(module.TremorHand.for_env(env), seeds=[0, 1], **KW)["per_episode"]
    assert [e["return"] for e in named] == [e["return"] for e in direct]
    assert [e["return"] for e in named] != [e["return"] for e in pd]


def test_the_shipped_models_pass_the_check_and_are_registered_once(example):
    for name, cls in MODELS.items():
        assert check_model(cls) is cls
        entry = registry.operator_entry(name)
        assert entry.kind == "human" and entry.options == tuple(cls.PARAMETERS)
    before = registry.operator_names()
    register_human_model("delayed_pd", DelayedPD, description=registry.operator_entry("delayed_pd").description)
    assert registry.operator_names() == before  # the same entry again: nothing


@pytest.mark.parametrize(
    "cls, word",
    [
        (Spring(reach=1.0, max_force=1.0, dt=1.0), "cls must be a subclass of HumanModel"),
        (dict, "cls must be a subclass of HumanModel"),
        (HumanModel, "cls must be a subclass of HumanModel"),
        (type("NoForce", (HumanModel,), {"PARAMETERS": {}}), "must define _force"),
        (_spoilt(PARAMETERS=[("k", (1.0, False))]), "PARAMETERS must be a dict"),
        (_spoilt(PARAMETERS={"reach": (1.0, False)}), "'reach' must be an identifier"),
        (_spoilt(PARAMETERS={"_B": (1.0, False)}), "'_B' must be an identifier"),
        (_spoilt(PARAMETERS={"reset": (1.0, False)}), "'reset' must be an identifier"),
        (_spoilt(PARAMETERS={"k gain": (1.0, False)}), "'k gain' must be an identifier"),
        (_spoilt(PARAMETERS={"k": 1.0}), r"PARAMETERS\['k'\] must be \(default, positive"),
        (_spoilt(PARAMETERS={"k": (1.0, 1)}), r"PARAMETERS\['k'\] must be \(default, positive"),
        (_spoilt(PARAMETERS={"k": (-1.0, False)}), "default: k must be a finite number >= 0"),
        (_spoilt(PARAMETERS={"k": (0.0, True)}), "default: k must be a finite number > 0"),
        (_spoilt(NOISE=["k"]), "NOISE must be a tuple"),
        (_spoilt(NOISE=("sigma",)), "NOISE must be a tuple of names of its PARAMETERS"),
    ],
)
def test_a_bad_model_is_refused_naming_what_is_wrong(cls, word, example):
    before = (dict(MODELS), registry.operator_names())
    with pytest.raises(ValueError, match=word):
        register_human_model("spring", cls, description="a spring")
    assert (dict(MODELS), registry.operator_names()) == before


@pytest.mark.parametrize(
    "name, description, word",
    [
        ("", "a spring", "name must be a non-empty string"),
        ("spring:1", "a spring", "without ':'"),
        (" spring", "a spring", "surrounding spaces"),
        ("spring", "", "description must be a non-empty string"),
        ("pd", "a spring", "'pd' is already a registered operator"),
        ("const0", "a spring", "'const0' is already a registered operator"),
        ("delayed_pd", "a spring", "'delayed_pd' is already a registered operator"),
    ],
)
def test_a_bad_name_or_description_is_refused_and_nothing_is_registered(name, description, word, example):
    before = (dict(MODELS), registry.operator_names())
    with pytest.raises(ValueError, match=word):
        register_human_model(name, Spring, description=description)
    assert (dict(MODELS), registry.operator_names()) == before


def test_a_name_is_registered_once_unless_it_is_the_same_entry(example):
    register_human_model("spring", Spring, description="a spring")
    register_human_model("spring", Spring, description="a spring")  # the same: nothing
    assert registry.operator_names("human").count("spring") == 1 and MODELS["spring"] is Spring
    with pytest.raises(ValueError, match="'spring' is already a registered operator"):
        register_human_model("spring", _spoilt(), description="a spring")
    with pytest.raises(ValueError, match="'spring' is already a registered operator"):
        register_human_model("spring", Spring, description="another spring")
    assert MODELS["spring"] is Spring


def test_fit_human_fits_only_the_models_it_has_a_regression_for(example, tmp_path):
    example("tremor_hand")
    with pytest.raises(ValueError, match="models fit-human fits"):
        fit(tmp_path / "no_recording", "tremor")
