"""The search of ``consensus-env attack`` (:mod:`baselines.experiments.attack`, which re-exports
its public names): an optimising adversary that searches operator force signals for the run
that breaks the closed loop, or comes closest, on one cell.

    consensus-env attack --config robust --alpha 1 --arms 0,3 --signal both \\
        --generations 30 --popsize 12 --episodes 2 --seed 0 --out attack_robust

    from baselines.experiments.attack import attack
    report = attack(config="robust", alpha=1.0, arms=(0,), generations=5, out_dir="atk")

**Signals.**  One operator on each attacked arm; its action (the force over ``max_force``, per
component within [-1, 1]) is ``tanh(u_open[segment] + G z)``: ``u_open`` one 2-vector per
segment of ``--segments`` equal pieces of the episode (the segment from the observation's
elapsed-time entry), ``z`` the arm's own measured state as the env observes it (position
relative to the target over the reach, velocity over ``VEL_SCALE``), ``G`` a 2 x 4 gain.
``--signal open``: piecewise constant (``G = 0``); ``feedback``: one segment (a bias) and
``G``; ``both``: segments and ``G``.  The signal is a pure function of the observation, so the
search's episodes and their replay act alike.

**Objective.**  Per episode the least failure margin over the episode
(:mod:`consensus_env.margins`, info ``min_margin``; 0 failing, 1 far), or, for an episode that
failed, ``-(1 - t_fail / duration)`` (an earlier failure is a stronger one); a candidate scores
its worst episode, and CMA-ES (the ``cma`` package) minimises that.  The episodes are the same
seeds for every candidate (common random numbers: random targets and the paper's measurement
noise by default).

**Where.**  The search runs on the analytic plant, every candidate x episode a world of one
batched :class:`~consensus_env.envs.core.OperatorTask` (each episode's warm-up prepared once);
the worst signal found is then run again on pymunk (the reference plant), recorded there
(``OUT/worst``: ``consensus-env replay OUT/worst --check`` reproduces it bit for bit), and its
analytic and pymunk outcomes are both reported.  Seeded; resumable (the CMA-ES state and the
history, every generation's candidates and scores, go to ``OUT/state.json`` after every
generation; a run with the same settings continues from it by replaying CMA-ES's asks and tells,
which reproduces its state exactly; no pickle is read).  ``OUT/report.json`` and ``OUT/report.md``: the margin over the
generations, the worst signal, its failing state and the check that fired first.
"""

from __future__ import annotations

import copy
import json
import shutil
import sys
import time
from pathlib import Path

import numpy as np

from consensus_env.cell import DYNAMIC, Cell
from consensus_env.envs.core import OBS, OperatorTask, make_config
from consensus_env.files import atomic_write_text
from consensus_env.margins import FAILURES, MARGINS
from consensus_env.network import PRESETS as NETWORK_PRESETS
from consensus_env.network import Network
from consensus_env.scenarios import PAPER_NOISE, configuration, configuration_label
from consensus_env.simulation import STATUSES

__all__ = [
    "attack",
    "attack_settings",
    "search_cell",
    "check_arms",
    "check_generations",
    "SignalPolicy",
    "SIGNALS",
    "FORMAT",
    "STATE",
    "format_markdown",
]

SIGNALS = ("open", "feedback", "both")
FORMAT = 2
STATE = "state.json"


#: ``"paper"``, ``"robust"``, a mapping of Scenario field changes or a JSON file of them
#: (:func:`consensus_env.scenarios.configuration`).
load_config = configuration


def _same(settings: dict) -> dict:
    """An attack's settings without its configuration's label (``--config tank`` and the same
    fields given by ``--set`` are one attack)."""
    return {k: v for k, v in settings.items() if k != "config"}


class SignalPolicy:
    """The attack signal of ``len(arms)`` operators (see the module doc) from a flat parameter
    vector; ``__call__(obs (B, A, D)) -> actions (B, A, 2)`` float32, and :meth:`agent` the
    single-operator view ``obs (D,) -> action (2,)`` of operator ``a``."""

    def __init__(self, params, arms: int, segments: int, signal: str):
        self.A, self.segments, self.signal = arms, segments, signal
        p = np.asarray(params, dtype=np.float64).reshape(arms, -1)
        if p.shape[1] != self.size_per_arm(segments, signal):
            raise ValueError(f"params must hold {self.size(arms, segments, signal)} numbers, got {np.size(params)}")
        k = 2 * segments if signal != "feedback" else 2
        self.open = p[:, :k].reshape(arms, -1, 2)
        self.gain = p[:, k:].reshape(arms, 2, 4) if signal != "open" else np.zeros((arms, 2, 4))

    @staticmethod
    def size_per_arm(segments: int, signal: str) -> int:
        return (2 * segments if signal != "feedback" else 2) + (8 if signal != "open" else 0)

    @classmethod
    def size(cls, arms: int, segments: int, signal: str) -> int:
        return arms * cls.size_per_arm(segments, signal)

    def __call__(self, obs) -> np.ndarray:
        obs = np.asarray(obs, dtype=np.float64)
        S = self.open.shape[1]
        seg = np.minimum((obs[..., OBS.ELAPSED] * S).astype(np.int64), S - 1)  # (B, A)
        u = self.open[np.arange(self.A)[None, :], seg]  # (B, A, 2)
        z = np.concatenate([obs[..., OBS.OWN_POSITION], obs[..., OBS.OWN_VELOCITY]], axis=-1)  # (B, A, 4)
        u = u + np.einsum("aij,baj->bai", self.gain, z)
        return np.tanh(u).astype(np.float32)

    def agent(self, a: int):
        def act(obs):
            return self(np.asarray(obs)[None, None, :].repeat(self.A, axis=1))[0, a]

        return act


def _score(failed: bool, t_fail: float, duration: float, min_margin: float) -> float:
    return -(1.0 - t_fail / duration) if failed else float(min_margin)


def _env_kwargs(s: dict, plant: str) -> dict:
    kw = dict(s["config_fields"], alpha=s["alpha"], controller=s["controller"], plant=plant)
    if s["KI"] is not None:
        kw["KI"] = s["KI"]
    if s.get("network", "paper") != "paper":
        kw["network"] = Network.preset(s["network"])
    noise = None if s["noise"] is None else tuple(s["noise"])
    return dict(kw, target="random", noise=noise, engage_time=s["engage_time"], duration=s["duration"])


def _operators(arms) -> dict:
    return {f"arm{a}": int(a) for a in arms}


class _Batch:
    """Every candidate x episode a world of one analytic OperatorTask (episodes prepared once)."""

    def __init__(self, s: dict, popsize: int):
        self.s = s
        self.cfg = make_config(operators=_operators(s["arms"]), **_env_kwargs(s, "analytic"))
        self.E = len(s["seeds"])
        self.task = OperatorTask(self.cfg, copies=popsize * self.E)
        self.prepared = [self.task.prepare_episode(np.random.default_rng(seed)) for seed in s["seeds"]]

    def run(self, policies: list[SignalPolicy]) -> list[list[dict]]:
        """Per candidate, per episode: ``failed``, ``time``, ``status``, ``failure``,
        ``min_margin``, ``min_margins`` and ``score``."""
        task, E, cfg = self.task, self.E, self.cfg
        B = len(policies) * E
        if B > task.B:
            raise ValueError(f"{len(policies)} candidates exceed the batch of {task.B // E}")
        for b in range(task.B):
            task.start_episode(b, copy.deepcopy(self.prepared[b % E]))
        live = np.arange(task.B) < B
        done = ~live
        t_fail = np.full(task.B, cfg.duration)
        for _ in range(cfg.max_agent_steps):
            obs = task.observe()
            actions = np.zeros((task.B, task.A, 2), dtype=np.float32)
            for i, pol in enumerate(policies):
                actions[i * E : (i + 1) * E] = pol(obs[i * E : (i + 1) * E])
            _, _, terminated, truncated = task.step(actions.astype(np.float64), active=~done)
            newly = terminated & ~done
            t_fail[newly] = task.steps[newly] * cfg.action_period
            done |= terminated | truncated
            if done.all():
                break
        mm = task.loop.min_margins
        out = []
        for i in range(len(policies)):
            eps = []
            for e in range(E):
                b = i * E + e
                failed = bool(task.failed[b])
                eps.append(
                    {
                        "seed": self.s["seeds"][e],
                        "failed": failed,
                        "time": float(t_fail[b]) if failed else float(task.steps[b] * cfg.action_period),
                        "status": str(task.loop.status[b]),
                        "failure": str(task.loop.failure[b]),
                        "min_margin": float(mm["margin"][b]),
                        "min_margins": {c: float(mm[c][b]) for c in MARGINS},
                        "score": _score(failed, float(t_fail[b]), cfg.duration, float(mm["margin"][b])),
                    }
                )
            out.append(eps)
        return out


def _confirm(s: dict, params, out: Path) -> list[dict]:
    """Run the worst signal on pymunk, recording it in ``out``; its outcome per episode."""
    from consensus_env.recording import load_recording, record_episodes, record_parallel_episodes

    pol = SignalPolicy(params, len(s["arms"]), s["segments"], s["signal"])
    kw = _env_kwargs(s, "pymunk")
    if out.exists():
        shutil.rmtree(out)  # the previous confirmation of this run (a resumed run writes it again)
    if len(s["arms"]) == 1:
        record_episodes(pol.agent(0), s["seeds"], out, operator="attack", robot=s["arms"][0], **kw)
    else:
        ops = _operators(s["arms"])
        record_parallel_episodes(
            {name: pol.agent(a) for a, name in enumerate(ops)}, s["seeds"], out, operator="attack", operators=ops, **kw
        )
    rec = load_recording(out)
    res = []
    for ep in rec.episodes:
        infos = ep.infos if len(s["arms"]) == 1 else next(iter(ep.infos.values()))
        strings = ep.strings if len(s["arms"]) == 1 else next(iter(ep.strings.values()))
        failed = bool(infos["failed"][-1])
        t = float(infos["time"][-1])
        mm = float(infos["min_margin"][-1])
        res.append(
            {
                "seed": ep.seed,
                "failed": failed,
                "time": t,
                "status": _name(strings, infos, "status", STATUSES),
                "failure": _name(strings, infos, "failure", FAILURES),
                "min_margin": mm,
                "score": _score(failed, t, s["duration"], mm),
            }
        )
    return res


def _name(strings: dict, infos: dict, key: str, names: tuple) -> str:
    """The last step's ``key`` (status or failure) of a recorded episode: recorded as a string
    (one operator) or as its code (the PettingZoo env's infos are numeric)."""
    if key in strings:
        return str(strings[key][-1])
    return names[int(infos[key + "_code"][-1])]


def check_arms(arms, n: int = 6) -> tuple:
    """``arms`` as a tuple of distinct arm indices in ``[0, n)``, at least one (ValueError naming ``arms``)."""
    try:
        arms = tuple(int(a) for a in arms)
    except (TypeError, ValueError):
        raise ValueError(f"arms must be arm indices, got {arms!r}") from None
    if not arms or len(set(arms)) != len(arms) or not all(0 <= a < n for a in arms):
        raise ValueError(f"arms must be distinct arm indices in [0, {n}), got {list(arms)!r}")
    return arms


def attack(
    *,
    config="robust",
    alpha: float = 1.0,
    controller: str = DYNAMIC,
    KI: float | None = None,
    network: str = "paper",
    arms=(0,),
    signal: str = "both",
    segments: int = 15,
    generations: int = 30,
    popsize: int = 12,
    episodes: int = 2,
    seed: int = 0,
    sigma0: float = 0.5,
    engage_time: float = 10.0,
    duration: float = 30.0,
    noise=PAPER_NOISE,
    out_dir=None,
    confirm: bool = True,
    progress: bool = False,
) -> dict:
    """Search (see the module doc); returns the report (also written to ``out_dir``)."""
    s = attack_settings(
        config=config,
        alpha=alpha,
        controller=controller,
        KI=KI,
        network=network,
        arms=arms,
        signal=signal,
        segments=segments,
        popsize=popsize,
        episodes=episodes,
        seed=seed,
        sigma0=sigma0,
        engage_time=engage_time,
        duration=duration,
        noise=noise,
    )
    check_generations(generations)
    return search_cell(s, generations=generations, out_dir=out_dir, confirm=confirm, progress=progress)


def check_generations(generations) -> int:
    """``generations`` as an int if it is an integer >= 0 (ValueError naming it)."""
    if not isinstance(generations, (int, np.integer)) or isinstance(generations, bool) or generations < 0:
        raise ValueError(f"generations must be an integer >= 0, got {generations!r}")
    return int(generations)


def attack_settings(
    *,
    config,
    alpha,
    controller,
    KI,
    network,
    arms,
    signal,
    segments,
    popsize,
    episodes,
    seed,
    sigma0,
    engage_time,
    duration,
    noise,
) -> dict:
    """The attack's settings record (what its state file holds and a resumed run must match),
    every value checked (ValueError naming the parameter), the env's settings by the env itself."""
    if signal not in SIGNALS:
        raise ValueError(f"signal must be one of {SIGNALS}, got {signal!r}")
    for name, v, lo in (("segments", segments, 1), ("popsize", popsize, 2)):
        if not isinstance(v, (int, np.integer)) or isinstance(v, bool) or v < lo:
            raise ValueError(f"{name} must be an integer >= {lo}, got {v!r}")
    if not isinstance(episodes, (int, np.integer)) or isinstance(episodes, bool) or episodes < 1:
        raise ValueError(f"episodes must be a positive integer, got {episodes!r}")
    if not isinstance(seed, (int, np.integer)) or isinstance(seed, bool) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    if not (isinstance(sigma0, (int, float)) and np.isfinite(sigma0) and sigma0 > 0):
        raise ValueError(f"sigma0 must be a number > 0, got {sigma0!r}")
    if network not in NETWORK_PRESETS:
        raise ValueError(f"network must be one of {tuple(NETWORK_PRESETS)}, got {network!r}")
    Cell(controller, alpha, KI)  # the env's rules for the setting (KI None: the configuration's or the scenario's)
    fields = load_config(config)
    arms = check_arms(arms)
    s = {
        "format": FORMAT,
        "config": config if isinstance(config, str) else configuration_label(fields),
        "config_fields": fields,
        "alpha": float(alpha),
        "controller": controller,
        "KI": None if KI is None else float(KI),
        "network": network,
        "arms": list(arms),
        "signal": signal,
        "segments": int(segments) if signal != "feedback" else 1,
        "popsize": int(popsize),
        "episodes": int(episodes),
        "seed": int(seed),
        "seeds": [int(seed) * 1000 + e for e in range(episodes)],
        "sigma0": float(sigma0),
        "engage_time": float(engage_time),
        "duration": float(duration),
        "noise": None if noise is None else [float(v) for v in noise],
    }
    s = json.loads(json.dumps(s, default=_jsonable))  # as its state file holds it
    make_config(operators=_operators(s["arms"]), **_env_kwargs(s, "analytic"))  # the env's own checks
    return s


def search_cell(s: dict, *, generations: int, out_dir, confirm: bool, progress: bool) -> dict:
    """The search of the settings ``s`` (:func:`attack_settings`) into ``out_dir`` (see :func:`attack`)."""
    import cma

    arms, signal, popsize, seed = tuple(s["arms"]), s["signal"], s["popsize"], s["seed"]
    batch = _Batch(s, popsize)  # validates every env setting before any work
    dim = SignalPolicy.size(len(arms), s["segments"], signal)
    out = None if out_dir is None else Path(out_dir)
    state_path = None if out is None else out / STATE
    es = cma.CMAEvolutionStrategy(
        np.zeros(dim), s["sigma0"], {"popsize": popsize, "seed": int(seed) + 1, "verbose": -9}
    )
    state = {"settings": s, "history": [], "best": None, "wall": 0.0}
    if state_path is not None and state_path.is_file():
        state = json.loads(state_path.read_text())
        if _same(state["settings"]) != _same(s):  # the label aside: the same fields are the same attack
            raise ValueError(f"{state_path} holds another attack's state; choose another out_dir or delete it")
        for gen in state["history"]:  # CMA-ES is deterministic given its seed: replay its asks and tells
            xs = es.ask()
            if not np.array_equal(np.asarray(xs), np.asarray(gen["candidates"])):
                raise ValueError(f"{state_path} does not replay (another cma version?); delete it to start over")
            es.tell(xs, gen["scores"])
    while len(state["history"]) < generations:
        t0 = time.perf_counter()
        xs = es.ask()
        results = batch.run([SignalPolicy(x, len(arms), s["segments"], signal) for x in xs])
        scores = [min(ep["score"] for ep in eps) for eps in results]
        es.tell(xs, scores)
        i = int(np.argmin(scores))
        gen = {
            "generation": len(state["history"]),
            "best": scores[i],
            "median": float(np.median(scores)),
            "failures": int(sum(ep["failed"] for eps in results for ep in eps)),
            "episodes": len(xs) * len(s["seeds"]),
            "wall": time.perf_counter() - t0,
            "candidates": np.asarray(xs).tolist(),
            "scores": [float(v) for v in scores],
        }
        state["history"].append(gen)
        state["wall"] += gen["wall"]
        if state["best"] is None or scores[i] < state["best"]["score"]:
            state["best"] = {
                "score": scores[i],
                "params": np.asarray(xs[i]).tolist(),
                "generation": gen["generation"],
                "episodes": results[i],
            }
        if progress:
            print(
                f"generation {gen['generation']}: best {gen['best']:+.4f}, median {gen['median']:+.4f}, "
                f"{gen['failures']}/{gen['episodes']} failed ({gen['wall']:.1f} s)",
                file=sys.stderr,
            )
        if state_path is not None:
            out.mkdir(parents=True, exist_ok=True)
            atomic_write_text(state_path, json.dumps(state, default=_jsonable))
    report = {"settings": s, "history": state["history"], "wall_search": state["wall"], "worst": state["best"]}
    if state["best"] is not None and confirm and out is not None:
        t0 = time.perf_counter()
        worst = out / "worst"
        report["pymunk"] = _confirm(s, state["best"]["params"], worst)
        report["wall_confirm"] = time.perf_counter() - t0
        report["replay"] = f"consensus-env replay {worst} --check"
    if out is not None:
        atomic_write_text(out / "report.json", json.dumps(report, indent=1, default=_jsonable) + "\n")
        atomic_write_text(out / "report.md", format_markdown(report))
    return report


def _jsonable(v):
    if isinstance(v, (np.floating, np.integer)):
        return v.item()
    if isinstance(v, tuple):
        return list(v)
    raise TypeError(f"not JSON: {v!r}")


def format_markdown(report: dict) -> str:
    s, w = report["settings"], report["worst"]
    lines = [
        f"# Attack on {s['config']} ({s['config_fields']}), alpha = {s['alpha']:g}, {s['controller']}, "
        f"arms {s['arms']}, signal {s['signal']}",
        "",
        f"{len(report['history'])} generations x {s['popsize']} candidates x {s['episodes']} episodes "
        f"({s['duration']:g} s each) on the analytic plant, {report['wall_search']:.0f} s.",
        "",
        "| generation | best score | median | failed episodes |",
        "|---:|---:|---:|---:|",
    ]
    for g in report["history"]:
        lines.append(f"| {g['generation']} | {g['best']:+.4f} | {g['median']:+.4f} | {g['failures']}/{g['episodes']} |")
    if w is not None:
        lines += ["", f"Worst signal (generation {w['generation']}, score {w['score']:+.4f}):", ""]
        lines += ["| plant | seed | status | check fired | time (s) | min margin |", "|---|---:|---|---|---:|---:|"]
        for plant, eps in (("analytic", w["episodes"]), ("pymunk", report.get("pymunk", []))):
            for ep in eps:
                lines.append(
                    f"| {plant} | {ep['seed']} | {ep['status']} | {ep['failure'] or '-'} | {ep['time']:.2f} | "
                    f"{ep['min_margin']:.3f} |"
                )
        lines += ["", "Least margin per check (analytic): "]
        for ep in w["episodes"]:
            lines.append(f"- seed {ep['seed']}: " + ", ".join(f"{c} {v:.3f}" for c, v in ep["min_margins"].items()))
    if "replay" in report:
        lines += ["", f"Replay: `{report['replay']}`"]
    return "\n".join(lines) + "\n"
