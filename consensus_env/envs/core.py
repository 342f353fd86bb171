"""The operator task shared by every environment API (ParallelEnv, Gymnasium env, vector env).

:class:`OperatorTask` owns a :class:`~consensus_env.simulation.ClosedLoop` of ``B`` copies
(worlds) and ``A`` operators per world.  It turns normalised actions into end-effector forces,
runs the control periods of one agent step, and computes observations, rewards and infos for all
worlds and agents at once.  The API classes only validate input and reshape.
"""

from __future__ import annotations

import hashlib
import pickle
from collections import OrderedDict
from collections.abc import Mapping
from dataclasses import dataclass, fields

import numpy as np

from ..margins import FAILURES
from ..margins import MARGINS as MARGIN_CHECKS
from ..rewards import (
    WEIGHT_LIMIT,
    RewardStep,
    aliases,
    check_weights,
    reward_residuals,
    reward_terms,
    total_reward,
    worst_step_cost,
)
from ..scenarios import Scenario, paper_scenario
from ..simulation import PAPER_TARGET, STATUSES, ClosedLoop

__all__ = [
    "TaskConfig",
    "OperatorTask",
    "make_config",
    "SCENARIO_FIELDS",
    "OBS",
    "ObsLayout",
    "reward_terms",
    "reward_residuals",
    "worst_step_cost",
    "WEIGHT_LIMIT",
    "FAILURE_MODES",
    "PAPER_TARGET",
    "DEFAULT_TARGET",
    "VEL_SCALE",
    "MAX_ENGAGE_TIME",
    "MAX_EPISODE_DURATION",
]

SCENARIO_FIELDS = tuple(f.name for f in fields(Scenario))
OBSERVE = ("local", "network")
DEFAULT_TARGET = PAPER_TARGET
#: What a closed-loop failure ("diverged", "singular", "saturated") does to the episode: "terminate"
#: (Operator-v1: terminated, priced) or "truncate" (Operator-v0: truncated, no price).
FAILURE_MODES = ("terminate", "truncate")

# observation scaling (documented in the env docstrings)
VEL_SCALE = 2.0  # m/s per unit
POS_BOUND = 3.0  # |position / reach| bound
VEL_BOUND = 5.0


class ObsLayout:
    """Where each quantity sits in one agent's observation (policies import these, never indices).

    Positions are divided by the largest reach ``L``, velocities by :data:`VEL_SCALE`, forces
    by ``max_force``."""

    OWN_POSITION = slice(0, 2)  #: own end-effector minus the agent's target, / L
    OWN_VELOCITY = slice(2, 4)  #: own end-effector velocity, / VEL_SCALE
    CONSENSUS = slice(4, 6)  #: consensus minus the target, / L
    FORCE = slice(6, 8)  #: the agent's last force, / max_force
    ELAPSED = 8  #: elapsed fraction of the episode
    LOCAL_SIZE = 9  #: entries of an observe="local" observation
    NETWORK = slice(9, None)  #: observe="network": every arm's position minus the target, / L

    @staticmethod
    def size(observe: str, n: int) -> int:
        return ObsLayout.LOCAL_SIZE + (2 * n if observe == "network" else 0)


OBS = ObsLayout

#: Upper bounds on the time inputs (s), checked before any work starts.
MAX_ENGAGE_TIME = 600.0
MAX_EPISODE_DURATION = 3600.0


@dataclass(frozen=True, eq=False)
class TaskConfig:
    """Validated settings of an operator task (see the env docstrings for meanings)."""

    scenario: Scenario
    operators: tuple  # ((agent name, arm index), ...)
    # (x, y) | "random" | {agent: (x, y) | "random"}
    target: str | tuple[float, ...] | dict[str, str | tuple[float, ...]]
    engage_time: float
    action_period: float
    duration: float
    max_force: float
    observe: str
    weights: dict  # reward term -> weight, every registered term (consensus_env.rewards)
    failure: str = "terminate"
    failure_price: object = "bound"  # "bound" or a number >= 0 (reward units, per agent)

    def __getattr__(self, name: str):
        """A reward weight by its alias (``cfg.w_track`` is ``cfg.weights["track"]``)."""
        if not name.startswith("_") and name != "weights":
            term = aliases().get(name)
            if term is not None and term in self.weights:
                return self.weights[term]
        raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")

    @property
    def agents(self) -> tuple:
        return tuple(a for a, _ in self.operators)

    @property
    def arms(self) -> np.ndarray:
        return np.array([i for _, i in self.operators], dtype=np.int64)

    @property
    def periods_per_action(self) -> int:
        return int(round(self.action_period / self.scenario.dt))

    @property
    def engage_steps(self) -> int:
        return int(round(self.engage_time / self.scenario.dt))

    @property
    def max_agent_steps(self) -> int:
        return int(round(self.duration / self.action_period))

    @property
    def reach(self) -> float:
        return float(max(a.l1 + a.l2 for a in self.scenario.arms))

    @property
    def obs_dim(self) -> int:
        return ObsLayout.size(self.observe, self.scenario.n)

    def obs_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Bounds of one agent's observation (the values are clipped to them)."""
        hi = np.zeros(self.obs_dim, dtype=np.float32)
        hi[OBS.OWN_POSITION] = hi[OBS.CONSENSUS] = hi[OBS.NETWORK] = POS_BOUND
        hi[OBS.OWN_VELOCITY] = VEL_BOUND
        hi[OBS.FORCE] = hi[OBS.ELAPSED] = 1.0
        lo = -hi
        lo[OBS.ELAPSED] = 0.0
        return lo, hi

    @property
    def state_dim(self) -> int:
        return 4 * self.scenario.n + 2 + 4 * len(self.operators) + 1


def _number(name: str, value, *, positive: bool = False, nonneg: bool = False, at_most: float | None = None) -> float:
    if (
        not isinstance(value, (int, float, np.integer, np.floating))
        or isinstance(value, bool)
        or not np.isfinite(value)
    ):
        raise ValueError(f"{name} must be a finite number, got {value!r}")
    if positive and value <= 0:
        raise ValueError(f"{name} must be > 0, got {value!r}")
    if nonneg and value < 0:
        raise ValueError(f"{name} must be >= 0, got {value!r}")
    if at_most is not None and value > at_most:
        raise ValueError(f"{name} must be <= {at_most:g}, got {value!r}")
    return float(value)


#: Upper bounds that keep every reward and info finite (and the task physical).
MAX_FORCE_LIMIT = 1e6  # N
TARGET_LIMIT = 100.0  # m, per coordinate


def _check_random_target(scenario: Scenario) -> None:
    """Raise if no point lies in the annulus random targets are drawn from (arms too short)."""
    lo, hi = _target_annulus(scenario)
    if not lo < hi:
        raise ValueError(
            f"target='random' needs arms long enough for the target annulus: radius from "
            f"max|l1 - l2| + 0.9 = {lo:.3g} m to min(l1 + l2) - 0.6 = {hi:.3g} m is empty for these arms; "
            f"give a fixed target"
        )


def _target_annulus(scenario: Scenario) -> tuple[float, float]:
    return (max(abs(a.l1 - a.l2) for a in scenario.arms) + 0.9, min(a.l1 + a.l2 for a in scenario.arms) - 0.6)


def _whole_periods(name: str, value: float, dt: float, minimum: int) -> None:
    k = value / dt
    if abs(k - round(k)) > 1e-9 or round(k) < minimum:
        raise ValueError(f"{name}={value!r} must be a whole number (>= {minimum}) of control periods dt={dt}")


def _check_target(name: str, t) -> str | tuple[float, ...]:
    if isinstance(t, (bytes, bytearray)):
        raise ValueError(f"{name} must be an (x, y) pair in metres or 'random', got {t!r}")
    if isinstance(t, str):
        if t != "random":
            raise ValueError(f"{name} must be an (x, y) pair or 'random', got {t!r}")
        return t
    try:
        arr = tuple(float(v) for v in t)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be an (x, y) pair in metres or 'random', got {t!r}") from None
    if len(arr) != 2 or not all(np.isfinite(arr)):
        raise ValueError(f"{name} must be a finite (x, y) pair in metres, got {t!r}")
    if max(abs(v) for v in arr) > TARGET_LIMIT:
        raise ValueError(f"{name} must lie within {TARGET_LIMIT:g} m of the bases in each coordinate, got {t!r}")
    return arr


def normalise_target(target, agents) -> str | tuple[float, ...] | dict[str, str | tuple[float, ...]]:
    if isinstance(target, Mapping):
        unknown = sorted(set(target) - set(agents))
        missing = sorted(set(agents) - set(target))
        if unknown or missing:
            raise ValueError(f"target mapping must name every agent exactly: unknown {unknown}, missing {missing}")
        return {a: _check_target(f"target[{a!r}]", target[a]) for a in agents}
    return _check_target("target", target)


def make_config(
    *,
    operators=None,
    target=DEFAULT_TARGET,
    engage_time=10.0,
    action_period=0.05,
    duration=30.0,
    max_force=40.0,
    observe="local",
    weights=None,
    failure="terminate",
    failure_price="bound",
    scenario=None,
    **scenario_fields,
) -> TaskConfig:
    """Validate the keyword arguments of an operator env.  Unknown names raise ValueError.

    ``weights``: reward term -> weight (:mod:`consensus_env.rewards`; terms not named keep their
    defaults); a term's alias (``w_track``, ``w_effort``) is an option of its own."""
    by_alias = {k: scenario_fields.pop(k) for k in list(scenario_fields) if k in aliases()}
    unknown = sorted(set(scenario_fields) - set(SCENARIO_FIELDS))
    if unknown:
        raise ValueError(
            f"unknown keyword argument(s) {unknown}; env options are operators, target, engage_time, "
            f"action_period, duration, max_force, observe, weights, {', '.join(aliases())}, failure, "
            f"failure_price, scenario, render_mode, and the Scenario fields {list(SCENARIO_FIELDS)}"
        )
    if scenario is None:
        scenario = paper_scenario(**scenario_fields)
    elif not isinstance(scenario, Scenario):
        raise ValueError(f"scenario must be a Scenario, got {type(scenario).__name__}")
    elif scenario_fields:
        scenario = scenario.replace(**scenario_fields)
    if operators is None:
        operators = {"operator_0": 0}
    if not isinstance(operators, Mapping) or not operators:
        raise ValueError(f"operators must be a non-empty mapping agent name -> arm index, got {operators!r}")
    ops = []
    for name, arm in operators.items():
        if not isinstance(name, str) or not name:
            raise ValueError(f"operator names must be non-empty strings, got {name!r}")
        if not isinstance(arm, (int, np.integer)) or isinstance(arm, bool) or not 0 <= arm < scenario.n:
            raise ValueError(f"operators[{name!r}] must be an arm index in [0, {scenario.n}), got {arm!r}")
        ops.append((name, int(arm)))
    arms = [a for _, a in ops]
    if len(set(arms)) != len(arms):
        raise ValueError(f"each arm takes at most one operator, got operators={dict(operators)!r}")
    dt = scenario.dt
    engage_time = _number("engage_time", engage_time, nonneg=True, at_most=MAX_ENGAGE_TIME)
    duration = _number("duration", duration, positive=True, at_most=MAX_EPISODE_DURATION)
    action_period = _number("action_period", action_period, positive=True, at_most=duration)
    _whole_periods("engage_time", engage_time, dt, 0)
    _whole_periods("action_period", action_period, dt, 1)
    k = duration / action_period
    if abs(k - round(k)) > 1e-9 or round(k) < 1:
        raise ValueError(f"duration={duration!r} must be a whole number (>= 1) of action periods {action_period}")
    if observe not in OBSERVE:
        raise ValueError(f"observe must be one of {OBSERVE}, got {observe!r}")
    if failure not in FAILURE_MODES:
        raise ValueError(f"failure must be one of {FAILURE_MODES}, got {failure!r}")
    if isinstance(failure_price, str):
        if failure_price != "bound":
            raise ValueError(f"failure_price must be 'bound' or a number >= 0, got {failure_price!r}")
    else:
        failure_price = _number("failure_price", failure_price, nonneg=True, at_most=1e12)
        if failure == "truncate":
            raise ValueError(
                f"failure_price={failure_price!r} applies only to failure='terminate' (a truncated "
                f"failure is not priced)"
            )
    target = normalise_target(target, [a for a, _ in ops])
    if target == "random" or (isinstance(target, dict) and "random" in target.values()):
        _check_random_target(scenario)
    cfg = TaskConfig(
        scenario=scenario,
        operators=tuple(ops),
        target=target,
        engage_time=engage_time,
        action_period=action_period,
        duration=duration,
        max_force=_number("max_force", max_force, positive=True, at_most=MAX_FORCE_LIMIT),
        observe=observe,
        weights=check_weights(weights, **by_alias),
        failure=failure,
        failure_price=failure_price,
    )
    far = np.full(2, TARGET_LIMIT)  # the farthest target any option accepts
    with np.errstate(over="ignore"):
        bound = cfg.max_agent_steps * worst_step_cost(cfg, far)
    if not np.isfinite(bound) or bound > MAX_PRICE:
        raise ValueError(
            f"the arms' reach ({cfg.reach:g} m) and gap_limit ({scenario.gap_limit:g} m) make the failure price "
            f"{bound:g}, beyond {MAX_PRICE:g}: rewards would not stay finite"
        )
    return cfg


#: Largest failure price (reward units) a configuration may imply: rewards stay finite.
MAX_PRICE = 1e200


# --- warm-up cache ---------------------------------------------------------------------------------
_WARMUP_CACHE: OrderedDict[bytes, dict] = OrderedDict()
_WARMUP_CACHE_SIZE = 16


def warmup_snapshot(scenario: Scenario, engage_steps: int) -> dict:
    """The closed-loop state after ``engage_steps`` control periods without operator force.

    Without measurement noise this is the same for every seed, so it is computed once per
    (scenario, engage_steps) in a process and reused; every episode starts by restoring it into a
    fresh pymunk space, which is bit-identical however often it is done."""
    key = hashlib.sha256(pickle.dumps((scenario, engage_steps))).digest()
    snap = _WARMUP_CACHE.get(key)
    if snap is None:
        loop = ClosedLoop(scenario, seed=0)
        for _ in range(engage_steps):
            if loop.step() != "ok":
                break
        snap = loop.snapshot(0)
        _WARMUP_CACHE[key] = snap
        while len(_WARMUP_CACHE) > _WARMUP_CACHE_SIZE:
            _WARMUP_CACHE.popitem(last=False)
    else:
        _WARMUP_CACHE.move_to_end(key)
    return snap


def draw_target(rng: np.random.Generator, scenario: Scenario) -> np.ndarray:
    """A target inside every arm's reachable workspace (each arm in its own base frame): radius
    between the largest |l1 - l2| + 0.9 m and the smallest l1 + l2 - 0.6 m, polar angle in
    [-0.3, 0.9] rad around the default consensus direction."""
    _check_random_target(scenario)
    r_lo, r_hi = _target_annulus(scenario)
    r = rng.uniform(r_lo, r_hi)
    phi = rng.uniform(-0.3, 0.9)
    return np.array([r * np.cos(phi), r * np.sin(phi)])


class OperatorTask:
    """``B`` worlds x ``A`` operators.  Arrays: actions (B, A, 2), observations (B, A, D)."""

    def __init__(self, config: TaskConfig, copies: int = 1):
        self.cfg = cfg = config
        self.B, self.A, self.n = copies, len(cfg.operators), cfg.scenario.n
        self.loop = ClosedLoop(cfg.scenario, seeds=[0] * copies)
        self.arm_rows = np.arange(copies)[:, None] * self.n + cfg.arms[None, :]  # (B, A)
        self.noisy = cfg.scenario.noise is not None
        self.rngs: list[np.random.Generator | None] = [None] * copies
        self.targets = np.zeros((copies, self.A, 2))
        self.F = np.zeros((copies, self.A, 2))
        # the force on the plant, averaged over the agent step: F itself unless the operator port
        # changes it (its energy tank or stop band, consensus_env.port)
        sc = cfg.scenario
        self.ported = sc.port_energy is not None or sc.port_stop_band is not None
        self.F_applied = np.zeros((copies, self.A, 2))
        self.steps = np.zeros(copies, dtype=np.int64)
        self.effort_l2 = np.zeros((copies, self.A))
        self.effort_l1 = np.zeros((copies, self.A))
        self.clipped = np.zeros((copies, self.A), dtype=np.int64)
        self.returns = np.zeros((copies, self.A))  # return so far, failure price included
        self.price = np.zeros((copies, self.A))  # failure price charged on the last step
        self.failed = np.zeros(copies, dtype=bool)
        # the failure margins of the last agent step (the least over its periods; consensus_env.margins)
        self.step_margins = {k: np.ones(copies) for k in (*MARGIN_CHECKS, "margin", "min_margin")}
        self.c0 = np.zeros((copies, 2))
        self._consensus: np.ndarray | None = None  # cache of consensus(), cleared when the loop moves
        self._forces = np.zeros((copies * self.n, 2))
        self._reach = cfg.reach

    # --- reset ----------------------------------------------------------------------------------
    def episode_target(self, options=None):
        """The target of an episode reset with ``options`` (validated; only "target" is read,
        other keys are left to wrappers), checked before any work."""
        if options is not None and not isinstance(options, Mapping):
            raise ValueError(f"options must be a mapping or None, got {options!r}")
        options = dict(options or {})
        target = normalise_target(options["target"], self.cfg.agents) if "target" in options else self.cfg.target
        if target == "random" or (isinstance(target, dict) and "random" in target.values()):
            _check_random_target(self.cfg.scenario)
        return target

    def reset_copy(self, b: int, rng: np.random.Generator, options=None) -> None:
        self.start_episode(b, self.prepare_episode(rng, options))

    def prepare_episode(self, rng: np.random.Generator, options=None) -> dict:
        """What a reset with ``rng`` and ``options`` starts from (the warm-up's end, its noise
        generator, the targets drawn, ``rng`` after the draws), without touching any world:
        :meth:`start_episode` applies it.  A search that replays the same seeds in many worlds
        prepares each once and starts every world from a deep copy."""
        cfg = self.cfg
        target = self.episode_target(options)
        noise_seed = int(rng.integers(2**63 - 1))
        gen: np.random.Generator | int  # the warm loop's noise generator, or a seed for a fresh one
        if self.noisy:  # the warm-up depends on the noise: run it in a loop of its own
            warm = ClosedLoop(cfg.scenario, seed=noise_seed)
            for _ in range(cfg.engage_steps):
                if warm.step() != "ok":
                    break
            snap, gen = warm.snapshot(0), warm.rngs[0]
        else:
            snap, gen = warmup_snapshot(cfg.scenario, cfg.engage_steps), noise_seed
        if snap["status"] != "ok":
            raise ValueError(
                f"the closed loop fails during the {cfg.engage_time:g} s warm-up, before any operator "
                f"acts (status {snap['status']!r} at t = {snap['steps'] * cfg.scenario.dt:g} s): this "
                f"scenario is unstable on its own; change its gains, network or start"
            )
        targets = np.zeros((self.A, 2))
        shared = draw_target(rng, cfg.scenario) if isinstance(target, str) else None
        for a, name in enumerate(cfg.agents):
            if shared is not None:  # target="random": one draw shared by every agent
                targets[a] = shared
                continue
            t = target[name] if isinstance(target, dict) else target
            # {agent: "random"}: each such agent gets a draw of its own, in agent order
            targets[a] = draw_target(rng, cfg.scenario) if isinstance(t, str) else t
        return {"snapshot": snap, "noise": gen, "targets": targets, "rng": rng}

    def start_episode(self, b: int, prepared: dict) -> None:
        """Start world ``b``'s episode from :meth:`prepare_episode` (its generators are used, not
        copied)."""
        self.loop.restore(b, prepared["snapshot"], prepared["noise"])
        self.loop.reset_margins(b)  # an episode's margins start at engagement
        for v in self.step_margins.values():
            v[b] = 1.0
        self._consensus = None
        self.targets[b] = prepared["targets"]
        self.rngs[b] = prepared["rng"]
        self.F[b] = self.F_applied[b] = 0.0
        self.steps[b] = 0
        self.effort_l2[b] = self.effort_l1[b] = 0.0
        self.clipped[b] = 0
        self.returns[b] = self.price[b] = 0.0
        self.failed[b] = False
        self.c0[b] = self.consensus()[b].copy()

    # --- quantities -----------------------------------------------------------------------------
    def consensus(self) -> np.ndarray:
        """Mean task-space position of each world's arms (B, 2); computed once per state."""
        if self._consensus is None:
            self._consensus = self.loop.x.reshape(self.B, self.n, 2).mean(axis=1)
        return self._consensus

    def observe(self) -> np.ndarray:
        cfg, L = self.cfg, self._reach
        x = self.loop.x.reshape(self.B, self.n, 2)
        dx = self.loop.dx.reshape(self.B, self.n, 2)
        arm = cfg.arms
        tgt = self.targets
        obs = np.empty((self.B, self.A, cfg.obs_dim), dtype=np.float32)
        obs[..., OBS.OWN_POSITION] = np.clip((x[:, arm] - tgt) / L, -POS_BOUND, POS_BOUND)
        obs[..., OBS.OWN_VELOCITY] = np.clip(dx[:, arm] / VEL_SCALE, -VEL_BOUND, VEL_BOUND)
        obs[..., OBS.CONSENSUS] = np.clip((self.consensus()[:, None, :] - tgt) / L, -POS_BOUND, POS_BOUND)
        obs[..., OBS.FORCE] = self.F / cfg.max_force
        obs[..., OBS.ELAPSED] = (self.steps / cfg.max_agent_steps)[:, None]
        if cfg.observe == "network":
            rel = (x[:, None, :, :] - tgt[:, :, None, :]) / L  # (B, A, n, 2)
            obs[..., OBS.NETWORK] = np.clip(rel, -POS_BOUND, POS_BOUND).reshape(self.B, self.A, -1)
        return obs

    # --- step -----------------------------------------------------------------------------------
    def step(self, actions: np.ndarray, active: np.ndarray | None = None):
        """Apply (B, A, 2) finite actions for one agent step.  Returns rewards (B, A), the
        reward terms (a dict term -> (B, A), every term of ``cfg.weights``: the reward is their
        sum before a failure price), terminated (B,) and truncated (B,).

        A world whose closed loop fails during the step ("diverged", "singular", "saturated") is terminated
        (``failure="terminate"``) and its agents are charged the failure price on this step's
        reward (:meth:`failure_price`); with ``failure="truncate"`` (Operator-v0) it is truncated
        without a price."""
        cfg = self.cfg
        clipped = np.clip(actions, -1.0, 1.0)
        self.clipped += np.any(clipped != actions, axis=2) & (True if active is None else np.asarray(active)[:, None])
        F = clipped.astype(np.float64) * cfg.max_force
        previous = self.F.copy()
        self.F[:] = F
        forces = self._forces
        forces[:] = 0.0
        forces[self.arm_rows.reshape(-1)] = F.reshape(-1, 2)
        loop = self.loop
        if self.ported:  # the mean over the periods each world ran (a failed world stops early)
            applied = np.zeros_like(F)
            ran = np.zeros(self.B)
            for _ in range(cfg.periods_per_action):  # forces are finite by construction (clipped actions)
                before = loop.steps.copy()
                loop.advance(forces, active=active)
                stepped = loop.steps != before
                applied[stepped] += loop.force[self.arm_rows[stepped]]
                ran += stepped
            some = ran > 0
            self.F_applied[some] = applied[some] / ran[some, None, None]
        else:
            for _ in range(cfg.periods_per_action):
                loop.advance(forces, active=active)
            self.F_applied[:] = F
        window = loop.window_margins()
        for k, v in self.step_margins.items():
            if active is None:
                v[:] = window[k]
            else:
                np.copyto(v, window[k], where=np.asarray(active))
        self._consensus = None
        dt_a = cfg.action_period
        terms = reward_terms(self.reward_step(previous), cfg.weights, dt_a)
        f2 = np.sum(F**2, axis=2)
        on = np.ones(self.B, dtype=bool) if active is None else np.asarray(active, dtype=bool)
        self.effort_l2[on] += f2[on] * dt_a
        self.effort_l1[on] += np.sqrt(f2[on]) * dt_a
        self.steps[on] += 1
        rewards = total_reward(terms)
        failed = (loop.status != "ok") & on
        self.failed |= failed
        self.price[on] = 0.0
        timeout = (self.steps >= cfg.max_agent_steps) & on
        if cfg.failure == "truncate":
            terminated = np.zeros(self.B, dtype=bool)
            truncated = timeout | failed
        else:
            terminated = failed
            truncated = timeout  # a failure on the last step is both (Gymnasium allows it)
            if failed.any():
                self.price[failed] = self.failure_price(failed, self.returns[failed] + rewards[failed])
                rewards[failed] -= self.price[failed]
        self.returns[on] += rewards[on]
        return rewards, terms, terminated, truncated

    def reward_step(self, previous_force: np.ndarray) -> RewardStep:
        """What the reward terms read now (:class:`consensus_env.rewards.RewardStep`), per world
        and agent (B, A, ...), given the forces of the step before."""
        return RewardStep(
            consensus=self.consensus()[:, None, :],
            target=self.targets,
            force=self.F,
            previous_force=previous_force,
            positions=self.loop.x.reshape(self.B, 1, self.n, 2),
        )

    def failure_price(self, worlds: np.ndarray, paid: np.ndarray) -> np.ndarray:
        """The lump charged to each agent of the failing ``worlds`` (bool mask), given its return
        ``paid`` so far (this step's ordinary reward included).

        ``failure_price="bound"`` (the default): ``T * worst_step_cost + paid``, which makes the
        failed episode's return exactly ``-T * worst_step_cost``, the lowest return a surviving
        episode of ``T`` agent steps can have (:func:`worst_step_cost`): failing never pays.
        A number: that lump (reward units), whatever was paid."""
        cfg = self.cfg
        if cfg.failure_price == "bound":
            bound = cfg.max_agent_steps * worst_step_cost(cfg, self.targets[worlds])
            return np.maximum(bound + paid, 0.0)
        return np.full(paid.shape, float(cfg.failure_price))

    def batch_info(self, a: int, terms=None, worlds=None) -> dict[str, np.ndarray]:
        """Agent ``a``'s info of every world in ``worlds`` (default: all), as arrays with one row
        per world (the layout of a Gymnasium vector env's info).  ``terms``: this step's reward
        terms (term -> (B, A), as :meth:`step` returns them; a term not given, or all without
        ``terms``, is 0), as ``reward_<term>``."""
        w = np.arange(self.B) if worlds is None else np.asarray(worlds, dtype=np.int64)
        k = w.size
        c = self.consensus()[w]
        x = self.loop.x.reshape(self.B, self.n, 2)[w]
        shift = c - self.c0[w]
        tgt = self.targets[w, a]
        d = c - tgt
        rel = x - c[:, None, :]
        zeros = np.zeros(k)
        terms = {} if terms is None else terms
        return {
            **{
                "reward_" + name: (np.asarray(terms[name], dtype=np.float64)[w, a] if name in terms else zeros.copy())
                for name in self.cfg.weights
            },
            "effort_l2": self.effort_l2[w, a].copy(),
            "effort_l1": self.effort_l1[w, a].copy(),
            "force": self.F[w, a].copy(),
            "force_applied": self.F_applied[w, a].copy(),
            **(
                {} if self.loop.port_level is None else {"port_level": self.loop.port_level[self.arm_rows[w, a]].copy()}
            ),
            "consensus": c,
            "target": tgt.copy(),
            "distance": np.hypot(d[:, 0], d[:, 1]),
            "spread": np.max(np.hypot(rel[..., 0], rel[..., 1]), axis=1),
            "shift": shift,
            "shift_norm": np.hypot(shift[:, 0], shift[:, 1]),
            "clipped": self.clipped[w, a].astype(np.int64),
            "status": np.array([str(v) for v in self.loop.status[w]], dtype=object),
            "status_code": np.array([STATUSES.index(str(v)) for v in self.loop.status[w]], dtype=np.int64),
            "failed": self.failed[w].copy(),
            "failure_price": self.price[w, a].copy(),
            "return": self.returns[w, a].copy(),
            "time": self.steps[w] * self.cfg.action_period,
            "max_gap": self.loop.max_gaps[w].astype(np.float64),
            "failure": np.array([str(v) for v in self.loop.failure[w]], dtype=object),
            "failure_code": np.array([FAILURES.index(str(v)) for v in self.loop.failure[w]], dtype=np.int64),
            **{
                (k if k in ("margin", "min_margin") else "margin_" + k): v[w].copy()
                for k, v in self.step_margins.items()
            },
        }

    def info(self, b: int, a: int, terms=None) -> dict:
        """Agent ``a``'s info in world ``b`` (Python scalars; positions and forces as (2,) arrays);
        ``terms`` as for :meth:`batch_info`."""
        rows = self.batch_info(a, terms, worlds=[b])
        return {
            key: (v[0].copy() if v.ndim > 1 else v[0].item() if v.dtype != object else str(v[0]))
            for key, v in rows.items()
        }
