"""PettingZoo ParallelEnv (and its AEC view) of the operator task."""

from __future__ import annotations

import numpy as np
from gymnasium.utils import seeding
from pettingzoo import ParallelEnv
from pettingzoo.utils import conversions

from ..rewards import reward_table
from . import _common
from .core import OperatorTask, make_config

__all__ = ["ConsensusOperatorParallelEnv", "parallel_env", "env", "raw_env"]

ENV_DOC = r"""
    ## Description

    Six planar two-link arms (the paper's Table I), simulated in pymunk, run the paper's
    observer-based adaptive task-space consensus controller over a delayed directed network.
    Human operators are the agents: each pushes the end-effector of one arm with a task-space
    force. The controller's integral gain ``alpha`` sets how far the network's consensus can be
    moved (1/alpha is the manipulability index of Theorem 1); the effort-based reward makes that
    measurable.

    | | |
    |---|---|
    | Agents | ``operators`` keys, default ``["operator_0"]`` (arm 0, the paper's robot 1) |
    | Action space | ``Box(-1, 1, (2,), float32)`` per agent |
    | Observation space | ``Box(float32)``, 9 (``observe="local"``) or 9 + 2n (``"network"``) values |
    | Agent step | ``action_period`` = 0.05 s = 10 control periods of 5 ms |
    | Episode | ``duration`` = 30 s after an unseen ``engage_time`` = 10 s warm-up |

    ## Action Space

    | Num | Action | Min | Max | Unit |
    |-----|--------|-----|-----|------|
    | 0 | force on the arm's end-effector along X, divided by ``max_force`` | -1 | 1 | (N / max_force) |
    | 1 | force on the arm's end-effector along Y, divided by ``max_force`` | -1 | 1 | (N / max_force) |

    The force ``F = max_force * clip(a, -1, 1)`` (newtons, default ``max_force = 40``) is held
    over the agent step and applied at the end-effector (joint torques ``tau_h = J^T F``).  With
    the Scenario field ``port_energy`` the port has an energy tank (:mod:`consensus_env.port`):
    a force that would inject more energy than the tank holds is scaled down on the plant (the
    reward, the effort and ``info["force"]`` still count the force asked for).  With
    ``port_stop_band`` (and ``elbow_limits``) the port removes, within that many radians of an
    elbow stop, the part of the force that pushes the elbow into the stop (``port_stop``; the
    reward still counts the force asked for).
    Finite values outside the box are clipped and counted in ``info["clipped"]``; NaN, inf, a
    wrong shape, a non-numeric dtype, or unknown/missing agents raise ``ValueError``.

    ## Observation Space

    Positions are divided by the largest arm reach ``L = max(l1 + l2)`` (4.2 m), velocities by
    2 m/s; each entry is clipped to the box.  Each arm's position is in its own base frame.

    | Num | Observation | Min | Max | Unit |
    |-----|-------------|-----|-----|------|
    | 0-1 | own arm's end-effector position minus the agent's target | -3 | 3 | L (m) |
    | 2-3 | own arm's end-effector velocity | -5 | 5 | 2 m/s |
    | 4-5 | network consensus (mean end-effector position of all arms) minus the target | -3 | 3 | L (m) |
    | 6-7 | the agent's last force | -1 | 1 | max_force (N) |
    | 8 | elapsed fraction of the episode | 0 | 1 | - |
    | 9.. | (``observe="network"``) every arm's position minus the target, arm by arm | -3 | 3 | L (m) |

    Nothing the controller hides (true theta, vartheta) is observed. ``state()`` returns a
    global state for centralised critics: every arm's position and velocity, the consensus,
    every target and force, and time.

    ## Rewards

    Per agent and agent step of length ``dt_agent = action_period``, the reward is a sum of named
    terms (:data:`consensus_env.rewards.REWARD_TERMS`), each a weighted squared residual:

        reward = -sum_k w_k ||r_k||^2 * dt_agent = -(w_track * ||c - x_h||^2 + w_effort * ||F||^2) * dt_agent

    (the second form with the registered terms below), with ``c`` the network consensus, ``x_h``
    the agent's target (m) and ``F`` the applied force (N):

@REWARD_TABLE@

    ``weights`` maps terms to weights (``weights={"track": 1.0, "effort": 1e-3}``; a term not named
    keeps its default), and a term's alias is an option of its own (``w_track=``, ``w_effort=``;
    naming a term both ways, an unknown term, or a negative or non-finite weight raise
    ``ValueError``).  Defaults ``w_track = 1.0`` (1/(m^2 s)) and ``w_effort = 1e-3``
    (1/(N^2 s)): at alpha = 0.05 the paper's PD operator pays about as much for effort as for
    tracking.  A term registered with :func:`consensus_env.rewards.register_reward_term` defaults
    to weight 0 and enters the reward with a ``weights`` entry.
    ``info`` carries ``reward_<term>`` for every term (``reward_track`` and ``reward_effort``:
    its cost this step, negated; 0 for a term of weight 0), ``effort_l2``
    (integral of ||F||^2 dt, N^2 s) and ``effort_l1`` (integral of ||F|| dt, N s), ``force``
    (the force asked for, N), ``force_applied`` (the force on the plant, averaged over the control
    periods the agent step ran: ``force`` itself unless the port's energy tank or stop band
    changed it), with a tank
    ``port_level`` (the energy left in the arm's tank, J), ``consensus``,
    ``distance`` (||c - x_h||), ``spread`` (largest distance of an arm from c), ``shift`` and
    ``shift_norm`` (consensus moved since engagement, m), ``clipped`` (agent steps so far whose
    action had a component outside [-1, 1]), ``status`` ("ok", "diverged", "singular",
    "saturated") and ``status_code`` (its index into ``consensus_env.STATUSES``), ``failure``
    (the check that ended the run: "torque_limit", "torque", "det", "gap", "speed", "finite";
    "" while it runs) and ``failure_code`` (its index into
    ``consensus_env.margins.FAILURES`` = ("", *those checks*)), ``failed``, ``failure_price``
    (the lump charged on this step, 0 otherwise), ``return`` (the return so far, the price
    included), ``time``, ``max_gap``, and the failure margins (:mod:`consensus_env.margins`; 0
    failing, 1 far): ``margin`` and ``margin_torque``, ``margin_det``, ``margin_gap``,
    ``margin_speed``, ``margin_finite`` (the least over this step's control periods) and
    ``min_margin`` (the least ``margin`` since engagement).  The PettingZoo env's infos hold
    numbers only: they carry ``status_code`` and ``failure_code`` without the names
    (``consensus_env.STATUSES[info["status_code"]]`` is the status), so that libraries which
    stack infos into arrays (TorchRL's ``PettingZooWrapper``) can take them.

    **Failure price.** If the closed loop fails during an agent step (status "diverged",
    "singular" or "saturated"), that step's reward also carries a lump ``P`` per agent, so that breaking the
    network never pays: by default (``failure_price="bound"``)

        P = T * c_max + R_paid,   c_max = sum_k w_k B_k dt_agent
                                        = (w_track (L + 2 gap_limit + ||x_h||)^2 + w_effort 2 max_force^2) dt_agent

    with ``B_k`` each term's worst case per step (the table's last column), ``T`` the episode's agent steps and ``R_paid`` the return so far (<= 0, this step's
    ordinary reward included).  The failed episode's return is then exactly ``-T * c_max``, the
    lowest return any surviving episode can have (each step's consensus lies within the largest
    reach ``L`` of the bases, the pymunk joints stretching by at most ``gap_limit``; each force
    within ``sqrt(2) max_force``).  ``failure_price=<number>`` charges that fixed lump instead
    (a number below the bound lets some failures pay: use it knowingly).

    ## Starting State

    ``reset`` builds a fresh pymunk world from the scenario (default: the paper's Sec. V-A; the
    graph and q0 are a documented reconstruction), then runs ``engage_time`` seconds of the
    closed loop with no operator force, which the agents do not see.  Without measurement noise
    this warm-up is identical every time and is computed once per process and restored bit for
    bit.  ``target=(2.6, 0.9)`` (Sec. V-B) by default; ``target="random"`` draws one per episode,
    shared by all agents, from the seeded generator inside every arm's reachable workspace; a
    mapping gives each agent its own target, a pair or ``"random"`` (a draw of its own) — same
    target: cooperation; different targets: a tug of war.  ``reset(options={"target": ...})``
    overrides it for one episode (other option keys are ignored).  A scenario whose closed loop
    fails during the warm-up itself (before any operator acts) is refused: ``reset`` raises
    ``ValueError``.

    ## Episode End

    * Termination: the closed loop failed (status "diverged", "singular" or "saturated" in ``info``,
      ``info["failed"]``): an absorbing failure, for every agent at once, priced as above.
      Observations stay finite (the last healthy state).
    * Truncation: the time limit, ``duration`` seconds after engagement, and nothing else.  A
      failure on the last step is both terminated and truncated.
    * ``failure="truncate"`` restores Operator-v0's semantics: a failure truncates, unpriced.

    The next ``reset`` recovers.

    ## Arguments

    | Argument | Default | Meaning |
    |---|---|---|
    | ``operators`` | ``{"operator_0": 0}`` | agent name -> arm index (distinct arms) |
    | ``target`` | ``(2.6, 0.9)`` | pair, ``"random"``, or {agent: pair or "random"} |
    | ``engage_time`` | 10.0 | unseen warm-up before the agents act (s) |
    | ``action_period`` | 0.05 | agent step (s), a whole number of control periods |
    | ``duration`` | 30.0 | episode length after the warm-up (s) |
    | ``max_force`` | 40.0 | force of a unit action (N) |
    | ``observe`` | ``"local"`` | ``"local"`` or ``"network"`` |
    | ``weights`` | the terms' defaults | reward term -> weight (the terms above) |
    | ``w_track``, ``w_effort`` | 1.0, 1e-3 | the weights of ``track`` and ``effort`` (aliases into ``weights``) |
    | ``failure`` | ``"terminate"`` | ``"terminate"`` (priced absorbing failure) or ``"truncate"`` (v0) |
    | ``failure_price`` | ``"bound"`` | ``"bound"`` (the return of a failed episode is the worst survivable one) or a lump >= 0 |
    | ``render_mode`` | None | None, ``"rgb_array"`` or ``"human"`` |
    | ``scenario`` | Sec. V-A | a :class:`~consensus_env.Scenario` |
    | any Scenario field | | e.g. ``alpha=0.05``, ``controller="kinematic"``, ``KI=0``, ``noise=(...)`` |

    Unknown keyword arguments raise ``ValueError``.  Pickling and ``copy.deepcopy`` keep the
    settings, spaces and random generator but not a running simulation: a copy must be reset.

    ## Version History

    * v1: a closed-loop failure ("diverged", "singular", "saturated") terminates the episode with a failure
      price in the last reward (before: an unpriced truncation, which made breaking the network
      the best policy for an operator that could do it); a warm-up that fails is refused at
      reset; ``info`` gains ``failed``, ``failure_price`` and ``return``.  Observations, actions
      and the ordinary reward are unchanged, so policies trained on v0 run on v1 unchanged.
    * v1, later: ``info`` gains ``status_code`` and ``failure_code``, and the PettingZoo env's
      infos carry them instead of the strings ``status`` and ``failure`` (numbers only, for array-based MARL libraries); what an agent
      observes and earns is unchanged.
    * v1, later: the reward is a sum of named, registered terms weighted by ``weights`` (``w_track``
      and ``w_effort`` its aliases), and ``info`` carries ``reward_<term>`` for each; with the
      default weights the reward is the same, bit for bit.
    * v1, later: ``info`` gains ``force_applied`` and, with an energy tank, ``port_level``
      (what the operator port let through, and what its tank holds); what an agent observes and
      earns is unchanged.
    * v0: initial release.  Still registered, with ``failure="truncate"``, to reproduce results
      and models made with it (Gymnasium warns that v1 exists).
""".replace("@REWARD_TABLE@", reward_table(indent="    "))


def _numeric(info: dict) -> dict:
    """An agent's info as the PettingZoo env gives it: without the names of the status and of
    the failure (strings, which array-based MARL libraries cannot stack); ``status_code`` and
    ``failure_code`` keep them."""
    info.pop("status")
    info.pop("failure")
    return info


class ConsensusOperatorParallelEnv(_common.RenderMixin, ParallelEnv):
    __doc__ = "Operators of the paper's networked arms, as a PettingZoo ParallelEnv.\n" + ENV_DOC

    metadata = {
        "render_modes": list(_common.RENDER_MODES),
        "name": "consensus_operator_v1",
        "is_parallelizable": True,
        "render_fps": 20,
    }

    def __init__(self, render_mode=None, **kwargs):
        self.render_mode = _common.check_render_mode(render_mode)
        self.config = make_config(**kwargs)
        self.metadata = dict(self.metadata, render_fps=_common.render_fps(self.config))
        self.possible_agents = list(self.config.agents)
        self.agents = []
        self._task = None
        self._obs_spaces = {a: _common.observation_space(self.config) for a in self.possible_agents}
        self._act_spaces = {a: _common.action_space() for a in self.possible_agents}
        self.state_space = _common.state_space(self.config)
        self._np_random = None
        self._renderer = None
        self._closed = False

    # --- lazily built task (keeps construction, pickling and deepcopy cheap) ------------------------
    @property
    def task(self) -> OperatorTask:
        if self._task is None:
            self._task = OperatorTask(self.config)
        return self._task

    def observation_space(self, agent):
        if agent not in self.possible_agents:
            raise ValueError(f"unknown agent {agent!r}; agents are {self.possible_agents}")
        return self._obs_spaces[agent]

    def action_space(self, agent):
        if agent not in self.possible_agents:
            raise ValueError(f"unknown agent {agent!r}; agents are {self.possible_agents}")
        return self._act_spaces[agent]

    # --- API -------------------------------------------------------------------------------------
    def reset(self, seed=None, options=None):
        if seed is not None or self._np_random is None:
            self._np_random, _ = seeding.np_random(seed)
        task = self.task
        task.reset_copy(0, self._np_random, options)
        self.agents = list(self.possible_agents)
        obs = task.observe()[0]
        observations = {a: obs[i] for i, a in enumerate(self.agents)}
        infos = {a: _numeric(task.info(0, i)) for i, a in enumerate(self.agents)}
        if self.render_mode == "human":
            self.render()
        return observations, infos

    def step(self, actions):
        if self._task is None or self._np_random is None:
            raise RuntimeError("step() called before reset(): call reset() first")
        if not self.agents:
            raise RuntimeError(
                "step() called after the episode ended (all agents terminated or truncated): call reset()"
            )
        if not isinstance(actions, dict):
            raise ValueError(f"actions must be a dict agent -> action, got {type(actions).__name__}")
        unknown = sorted(set(actions) - set(self.agents), key=str)
        missing = sorted(set(self.agents) - set(actions), key=str)
        if unknown or missing:
            raise ValueError(f"actions must name every live agent exactly once: unknown {unknown}, missing {missing}")
        task = self.task
        acts = np.stack([_common.check_action(a, actions[a]) for a in self.agents])[None]
        rewards, terms, terminated, truncated = task.step(acts)
        obs = task.observe()[0]
        term, trunc = bool(terminated[0]), bool(truncated[0])
        observations = {a: obs[i] for i, a in enumerate(self.agents)}
        rew = {a: float(rewards[0, i]) for i, a in enumerate(self.agents)}
        terminations = {a: term for a in self.agents}
        truncations = {a: trunc for a in self.agents}
        infos = {a: _numeric(task.info(0, i, terms)) for i, a in enumerate(self.agents)}
        if term or trunc:
            self.agents = []
        if self.render_mode == "human":
            self.render()
        return observations, rew, terminations, truncations, infos

    def state(self) -> np.ndarray:
        if self._task is None or self._np_random is None:
            raise RuntimeError("state() called before reset()")
        return _common.global_state(self.task)

    def _ready(self) -> bool:
        return not self._closed and self._task is not None and self._np_random is not None

    def close(self):
        self._close_renderer()
        self._closed = True

    def __getstate__(self):
        """Pickling and copying keep the settings, spaces and generator, not the running
        simulation (pymunk's batch buffers cannot be pickled): a copy starts unreset, and after
        ``reset()`` behaves exactly as the original would."""
        state = self.__dict__.copy()
        state["_renderer"] = None
        state["_task"] = None
        state["agents"] = []
        return state


def parallel_env(render_mode=None, **kwargs) -> ConsensusOperatorParallelEnv:
    """The operator task as a PettingZoo ``ParallelEnv`` (see :class:`ConsensusOperatorParallelEnv`)."""
    return ConsensusOperatorParallelEnv(render_mode=render_mode, **kwargs)


def raw_env(render_mode=None, **kwargs):
    """The AEC view of :func:`parallel_env` without PettingZoo's order-enforcing wrapper."""
    return conversions.parallel_to_aec_wrapper(parallel_env(render_mode=render_mode, **kwargs))


def env(render_mode=None, **kwargs):
    """The AEC view of :func:`parallel_env` (PettingZoo's ``parallel_to_aec`` conversion)."""
    return conversions.parallel_to_aec(parallel_env(render_mode=render_mode, **kwargs))
