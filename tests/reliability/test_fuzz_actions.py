"""Property-based tests over actions: NaN, inf, 1e300, negative zero, wrong shapes and
dtypes (int, float16/32/64, bool, complex, object, strings), Python lists and tuples, missing
and extra agents, for the PettingZoo ParallelEnv, the Gymnasium env and the vector env.

The documented contract (``ENV_DOC``, "Action Space"): a finite real numeric action of shape
(2,) is clipped to [-1, 1] (counted in ``info["clipped"]``) and applied as
``F = max_force * clip(a)``; NaN, inf, a wrong shape, a non-numeric dtype, or unknown/missing
agents raise ``ValueError`` naming the agent.  A rejected action must leave no trace: the world
does not advance, and the next valid step is bit-identical to one taken without the rejected
call.  Observations always lie inside their space.

The expected outcome of every drawn action is decided here, from how it was generated, not by
asking numpy what the package would do.
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, note, settings
from hypothesis import strategies as st

import consensus_env as ce

FUZZ = dict(
    deadline=None,
    derandomize=True,
    database=None,
    print_blob=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)

MAX_FORCE = 40.0
ENV_KW = dict(engage_time=0.2, duration=2.0, max_force=MAX_FORCE)
AGENTS = {"operator_0": 0, "operator_1": 3}

SPECIAL = [
    math.nan,
    math.inf,
    -math.inf,
    1e300,
    -1e300,
    -0.0,
    0.0,
    1.0,
    -1.0,
    1.0000001,
    5e-324,
    -5e-324,
    1.5,
    -2.0,
    3.4e38,
    65504.0,
    70000.0,
]


# --- action strategy: (action, expected) with expected = None (invalid) or the float64 value -------
def _float_arrays():
    def build(dtype, values):
        with np.errstate(all="ignore"):
            arr = np.array(values, dtype=np.float64).astype(dtype)
        as64 = arr.astype(np.float64)
        return arr, (as64 if np.all(np.isfinite(as64)) else None)

    values = st.lists(
        st.one_of(st.sampled_from(SPECIAL), st.floats(allow_nan=True, allow_infinity=True), st.floats(-3, 3)),
        min_size=2,
        max_size=2,
    )
    return st.builds(build, st.sampled_from([np.float16, np.float32, np.float64, np.longdouble]), values)


def _int_arrays():
    def build(dtype, a, b):
        info = np.iinfo(dtype)
        vals = [min(max(v, info.min), info.max) for v in (a, b)]
        arr = np.array(vals, dtype=dtype)
        return arr, arr.astype(np.float64)

    return st.builds(
        build,
        st.sampled_from([np.int8, np.int16, np.int32, np.int64, np.uint8, np.uint64]),
        st.integers(-300, 300),
        st.integers(-(2**70), 2**70),
    )


def _python_sequences():
    def build(kind, vals):
        seq = list(vals) if kind == "list" else tuple(vals)
        ok = (
            len(vals) == 2
            and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in vals)
            and all(math.isfinite(v) for v in vals)
        )
        return seq, (np.array(vals, dtype=np.float64) if ok else None)

    elem = st.one_of(st.sampled_from(SPECIAL), st.floats(-3, 3), st.integers(-5, 5))
    return st.builds(build, st.sampled_from(["list", "tuple"]), st.lists(elem, min_size=0, max_size=4))


def _invalid_things():
    """Things that must be rejected whatever their values."""
    two = st.lists(st.floats(-2, 2), min_size=2, max_size=2)
    bad = st.one_of(
        st.builds(lambda v: np.array(v, dtype=bool), st.lists(st.booleans(), min_size=2, max_size=2)),
        st.builds(lambda v: np.array(v, dtype=np.complex128), two),
        st.builds(lambda v: np.array(v, dtype=np.complex64) + 1j, two),
        st.builds(lambda v: np.array(v, dtype=object), two),
        st.builds(lambda v: np.array([str(x) for x in v]), two),
        st.builds(lambda v: [str(x) for x in v], two),
        st.builds(lambda v: np.array(v[:1]), two),  # shape (1,)
        st.builds(lambda v: np.array(v + [0.0]), two),  # shape (3,)
        st.builds(lambda v: np.array(v).reshape(2, 1), two),  # shape (2, 1)
        st.builds(lambda v: np.array(v).reshape(1, 2), two),  # shape (1, 2)
        st.builds(lambda v: np.array([v, v]), two),  # shape (2, 2)
        st.builds(lambda v: [v], two),  # nested list
        st.builds(lambda v: [v[0], [v[1]]], two),  # ragged
        st.builds(lambda v: np.float64(v[0]), two),  # numpy scalar
        st.builds(lambda v: float(v[0]), two),  # python scalar
        st.just(np.zeros(0)),
        st.just(None),
        st.just("0.5 0.5"),
        st.just({"x": 0.1, "y": 0.2}),
        st.just([True, False]),
        st.just([None, 0.0]),
        st.just(np.ma.masked_array([0.1, 0.2], mask=[True, False]).astype(object)),
    )
    return st.builds(lambda a: (a, None), bad)


ACTIONS = st.one_of(_float_arrays(), _float_arrays(), _int_arrays(), _python_sequences(), _invalid_things())


def _describe(action) -> str:
    if isinstance(action, np.ndarray):
        return f"ndarray(dtype={action.dtype}, shape={action.shape}, {action.tolist()!r})"
    return f"{type(action).__name__}({action!r})"


def _expected_force(value: np.ndarray) -> tuple[np.ndarray, bool]:
    clipped = np.clip(value, -1.0, 1.0)
    return clipped * MAX_FORCE, bool(np.any(clipped != value))


# --- environments (built once per module: the warm-up is cached per process) -------------------------------
_ENVS: dict = {}


def _env(kind: str):
    if kind not in _ENVS:
        if kind == "parallel":
            env = ce.parallel_env(operators=AGENTS, **ENV_KW)
        elif kind == "gym":
            env = gym.make("consensus_env/Operator-v1", **ENV_KW)
        else:
            env = gym.make_vec(
                "consensus_env/Operator-v1", num_envs=2, vectorization_mode="vector_entry_point", **ENV_KW
            )
        _ENVS[kind] = env
    return _ENVS[kind]


def _reference(kind: str):
    """Observation after reset(seed=0) and one all-zero step, from a fresh env."""
    key = ("ref", kind)
    if key not in _ENVS:
        if kind == "parallel":
            env = ce.parallel_env(operators=AGENTS, **ENV_KW)
            env.reset(seed=0)
            obs = env.step({a: np.zeros(2) for a in AGENTS})[0]
        elif kind == "gym":
            env = gym.make("consensus_env/Operator-v1", **ENV_KW)
            env.reset(seed=0)
            obs = env.step(np.zeros(2))[0]
        else:
            env = gym.make_vec(
                "consensus_env/Operator-v1", num_envs=2, vectorization_mode="vector_entry_point", **ENV_KW
            )
            env.reset(seed=0)
            obs = env.step(np.zeros((2, 2)))[0]
        env.close()
        _ENVS[key] = obs
    return _ENVS[key]


def _same(a, b) -> bool:
    """Bit-identical (so -0.0 differs from 0.0), per agent for dicts."""
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    a, b = np.asarray(a), np.asarray(b)
    return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()


def teardown_module(module):
    for k, env in list(_ENVS.items()):
        if not isinstance(k, tuple):
            env.close()
    _ENVS.clear()


# --- ParallelEnv -----------------------------------------------------------------------------------------
@settings(max_examples=300, **FUZZ)
@given(ACTIONS, st.sampled_from(list(AGENTS)), st.floats(-1, 1), st.booleans())
def test_parallel_env_action_is_clipped_or_rejected(case, agent, other_value, step_first):
    action, expected = case
    note(_describe(action))
    event("rejected" if expected is None else "accepted")
    env = _env("parallel")
    env.reset(seed=0)
    other = next(a for a in AGENTS if a != agent)
    if step_first:  # the check must not depend on the episode's age
        env.step({a: np.zeros(2) for a in AGENTS})
        env.reset(seed=0)
    actions = {agent: action, other: np.array([other_value, -other_value], dtype=np.float32)}
    if expected is None:
        with pytest.raises(ValueError) as info:
            env.step(actions)
        assert agent in str(info.value), f"message does not name {agent!r}: {info.value}"
        assert env.agents == list(AGENTS)
        obs = env.step({a: np.zeros(2) for a in AGENTS})[0]
        assert _same(obs, _reference("parallel")), "a rejected action changed the world"
        return
    before = {a: 0 for a in AGENTS}
    obs, rew, term, trunc, infos = env.step(actions)
    F, was_clipped = _expected_force(expected)
    i = infos[agent]
    assert np.array_equal(i["force"], F), (i["force"], F)
    assert i["clipped"] == before[agent] + int(was_clipped)
    assert np.array_equal(obs[agent][6:8], (F / MAX_FORCE).astype(np.float32))
    for a in AGENTS:
        space = env.observation_space(a)
        assert space.contains(obs[a]), obs[a]
        assert math.isfinite(rew[a])
        assert np.all(np.abs(infos[a]["force"]) <= MAX_FORCE)


@st.composite
def action_dicts(draw):
    """Dicts (or other containers) that do not name exactly the live agents: (actions, names the
    message must mention -- any one of them)."""
    good = {a: np.zeros(2) for a in AGENTS}
    kind = draw(st.sampled_from(["missing", "extra", "renamed", "empty", "list", "tuple", "array", "none"]))
    if kind == "missing":
        drop = draw(st.sampled_from(list(AGENTS)))
        return {a: v for a, v in good.items() if a != drop}, {drop}
    if kind == "extra":
        key = draw(st.sampled_from(["operator_2", "OPERATOR_0", "operator_0 ", 0, None, ("operator_0",)]))
        return dict(good, **{}) | {key: np.zeros(2)}, {repr(key), str(key)}
    if kind == "renamed":
        drop = draw(st.sampled_from(list(AGENTS)))
        acts = {a: v for a, v in good.items() if a != drop}
        acts[drop.upper()] = np.zeros(2)
        return acts, {drop, drop.upper()}
    if kind == "empty":
        return {}, set(AGENTS)
    if kind == "list":
        return [np.zeros(2), np.zeros(2)], {"dict"}
    if kind == "tuple":
        return (np.zeros(2), np.zeros(2)), {"dict"}
    if kind == "array":
        return np.zeros((2, 2)), {"dict"}
    return None, {"dict"}


@settings(max_examples=60, **FUZZ)
@given(action_dicts())
def test_parallel_env_rejects_missing_and_extra_agents(case):
    actions, names = case
    note(repr(actions))
    env = _env("parallel")
    env.reset(seed=0)
    with pytest.raises(ValueError) as info:
        env.step(actions)
    msg = str(info.value)
    assert any(n in msg for n in names), f"{msg!r} names none of {names}"
    assert env.agents == list(AGENTS)
    obs = env.step({a: np.zeros(2) for a in AGENTS})[0]
    assert _same(obs, _reference("parallel")), "a rejected action dict changed the world"


def test_parallel_env_counts_clips_over_the_episode():
    env = ce.parallel_env(operators=AGENTS, **ENV_KW)
    env.reset(seed=0)
    pattern = [np.array([2.0, 0.0]), np.array([0.5, -0.5]), np.array([-0.0, -1e300]), np.array([1, -1])]
    counts = 0
    for a in pattern:
        obs, rew, term, trunc, infos = env.step({"operator_0": a, "operator_1": np.zeros(2)})
        counts += int(np.any(np.abs(a) > 1))
        assert infos["operator_0"]["clipped"] == counts
        assert infos["operator_1"]["clipped"] == 0
    env.close()


# --- Gymnasium env ----------------------------------------------------------------------------------------
@settings(max_examples=300, **FUZZ)
@given(ACTIONS)
def test_gym_env_action_is_clipped_or_rejected(case):
    action, expected = case
    note(_describe(action))
    event("rejected" if expected is None else "accepted")
    env = _env("gym")
    env.reset(seed=0)
    if expected is None:
        with pytest.raises(ValueError) as info:
            env.step(action)
        assert "operator_0" in str(info.value), f"message does not name the agent: {info.value}"
        obs = env.step(np.zeros(2))[0]
        assert _same(obs, _reference("gym")), "a rejected action changed the world"
        return
    obs, r, term, trunc, info = env.step(action)
    F, was_clipped = _expected_force(expected)
    assert np.array_equal(info["force"], F)
    assert info["clipped"] == int(was_clipped)
    assert env.observation_space.contains(obs), obs
    assert np.array_equal(obs[6:8], (F / MAX_FORCE).astype(np.float32))
    assert math.isfinite(r) and term is False and trunc is False


# --- vector env -------------------------------------------------------------------------------------------
@settings(max_examples=150, **FUZZ)
@given(ACTIONS)
def test_vector_env_action_is_clipped_or_rejected(case):
    """Both worlds get the same action, batched the way a user would (np.stack of two arrays, or
    a list of two lists), so that numpy's type promotion cannot change what was asked for."""
    action, expected = case
    note(_describe(action))
    event("rejected" if expected is None else "accepted")
    env = _env("vector")
    env.reset(seed=0)
    acts = np.stack([action, action]) if isinstance(action, np.ndarray) else [action, action]
    if expected is None:
        with pytest.raises(ValueError) as info:
            env.step(acts)
        msg = str(info.value)
        note(msg)
        assert "operator_0" in msg or "actions must have shape" in msg, f"undocumented rejection: {msg}"
        obs = env.step(np.zeros((2, 2)))[0]
        assert _same(obs, _reference("vector")), "a rejected action changed the worlds"
        return
    obs, r, term, trunc, info = env.step(acts)
    F, was_clipped = _expected_force(expected)
    for world in range(2):
        assert np.array_equal(info["force"][world], F)
        assert info["clipped"][world] == int(was_clipped)
    assert env.observation_space.contains(obs), obs
    assert np.all(np.isfinite(r))


@pytest.mark.parametrize(
    "bad",
    [np.array([0.1, math.nan]), np.array([math.inf, 0.0]), np.array([0.1, 0.2, 0.3]), np.array(["a", "b"])],
    ids=["nan", "inf", "shape", "str"],
)
def test_vector_env_error_names_the_world(bad):
    env = gym.make_vec("consensus_env/Operator-v1", num_envs=2, vectorization_mode="vector_entry_point", **ENV_KW)
    env.reset(seed=0)
    rows = [np.zeros(bad.shape, dtype=bad.dtype) if bad.dtype.kind != "U" else np.array(["0", "0"]), bad]
    with pytest.raises(ValueError) as info:
        env.step(np.stack(rows))
    msg = str(info.value)
    if bad.dtype.kind == "U":
        assert "operator_0[" in msg, msg
    elif bad.shape == (2,):
        assert "operator_0[1]" in msg, msg
    else:
        assert "shape" in msg, msg
    env.close()


def test_vector_env_ragged_batch_gets_the_documented_error():
    env = gym.make_vec("consensus_env/Operator-v1", num_envs=2, vectorization_mode="vector_entry_point", **ENV_KW)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"actions must have shape \(2, 2\)"):
        env.step([[0.1, [0.2]], [0.1, [0.2]]])
    env.close()


# --- AEC view ------------------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "bad", [np.array([math.nan, 0.0]), np.zeros(3), "left", None], ids=["nan", "shape", "str", "none"]
)
def test_aec_env_rejects_a_bad_action_naming_the_agent(bad):
    env = ce.env(operators=AGENTS, **ENV_KW)
    env.reset(seed=0)
    raised = None
    for agent in list(env.agents):  # one full cycle: the parallel step happens at the last agent
        act = bad if agent == "operator_1" else np.zeros(2)
        try:
            env.step(act)
        except ValueError as exc:
            raised = exc
            break
    assert raised is not None, "a bad action went through the AEC view"
    assert "operator_1" in str(raised), str(raised)
    env.close()
