"""Deterministic benchmark cells: the rule (deterministic_episodes) against every seed run
explicitly, one episode standing for every seed, the classification of the grids, the tables
and the paired comparison with one episode per side."""

import numpy as np
import pytest

from baselines.experiments import benchmark as bm
from baselines.experiments.cells import evaluation_kwargs
from baselines.experiments.evaluate import evaluate, paired_difference
from baselines.policies import registry
from baselines.policies.human import MODELS as HUMAN_MODELS
from consensus_env.network import Network
from consensus_env.scenarios import PAPER_NOISE

SEEDS = [0, 1, 2]
#: Per-episode numbers that must agree bit for bit between the one episode and every seed's.
FIELDS = ("return", "effort_l2", "effort_l1", "final_distance", "shift", "gain", "status", "target")


def _cell(operator, *, alphas=(0.05,), KIs=(), **kw):
    cells, _ = bm.grid(
        alphas=alphas, KIs=KIs, operators=(operator,), episodes=len(SEEDS), duration=0.5, configs=("paper",), **kw
    )
    (cell,) = cells
    return cell


@pytest.mark.parametrize(
    "operator, grid_kw",
    [
        ("pd", {}),
        ("trained", {}),  # the shipped CMA-ES operator of dynamic alpha = 0.05
        ("delayed_pd", {}),  # a human model with its noise off (the default noise = 0)
        ("proportional", dict(alphas=(), KIs=(0.0,))),  # the kinematic controller
        ("pd", dict(network="switching")),  # a switching network that switches in sequence draws nothing
    ],
)
def test_a_deterministic_cell_runs_once_and_that_episode_is_every_seeds(operator, grid_kw):
    """The rule calls the cell deterministic; the cell runs one episode and says it stands for
    every seed; each seed run explicitly (alone, and all together as before) gives that episode
    bit for bit."""
    cell = _cell(operator, **grid_kw)
    assert bm.deterministic_cell(cell) is True
    r = bm.run_cell(cell)["result"]
    assert r["deterministic"] is True and r["episodes"] == 1 and r["seeds"] == [0]
    assert r["seeds_represented"] == SEEDS and len(r["per_episode"]) == 1
    (once,) = r["per_episode"]
    kw = evaluation_kwargs(cell)
    together = evaluate(seeds=SEEDS, **kw)  # every seed, as the benchmark ran them before
    assert together["deterministic"] is True and together["seeds_represented"] == SEEDS
    alone = [evaluate(seeds=[s], **kw)["per_episode"][0] for s in SEEDS]
    for ep in together["per_episode"] + alone:
        for f in FIELDS:
            assert ep[f] == once[f], (operator, ep["seed"], f)


@pytest.mark.parametrize(
    "what, operator, evaluate_kw",
    [
        ("measurement noise", "pd", dict(noise=PAPER_NOISE)),
        ("a random target", "pd", dict(target="random")),
        ("jittered, lossy links", "pd", dict(network=Network.preset("lossy"))),
        ("random switching", "pd", dict(network=None)),  # filled in below
        ("a noisy human model", "crossover", {}),
        ("a noisy human model", "impedance", {}),
    ],
)
def test_a_cell_the_rule_calls_random_runs_every_seed_and_the_seeds_differ(what, operator, evaluate_kw):
    """Each way a seed reaches an episode makes the rule say no; the evaluation then runs every
    seed even when asked to run a deterministic one once, and two seeds give different episodes
    (so the rule's no is not a formality)."""
    if what == "random switching":
        from consensus_env.switching import SwitchingNetwork, paper_split

        net = SwitchingNetwork([(W, 0.5) for W in paper_split()], 0.05, order="random", max_dwell=0.5)
        evaluate_kw = dict(network=net)
    kw = dict(alpha=0.05, duration=0.5, **evaluate_kw)
    r = evaluate(operator, seeds=SEEDS, once_if_deterministic=True, **kw)
    assert r["deterministic"] is False and r["episodes"] == len(SEEDS) and r["seeds_represented"] == SEEDS
    returns = [e["return"] for e in r["per_episode"]]
    assert len(set(returns)) > 1, (what, returns)


def test_zero_noise_is_no_noise():
    """Noise sigmas of 0 (a scenario with noise=(0, 0, 0)) and a human model's noise parameter at
    0 draw nothing that reaches the episode: deterministic, and every seed indeed the same."""
    kw = dict(alpha=0.05, duration=0.5, noise=(0.0, 0.0, 0.0))
    r = evaluate("pd", seeds=SEEDS, **kw)
    assert r["deterministic"] is True and r["returns"] == [r["returns"][0]] * len(SEEDS)


def test_a_human_model_is_deterministic_exactly_when_its_noise_is_off():
    """The operator part of the rule reads the policy the cell runs: a human model with its noise
    on draws from its seeds (two seeds differ), with it off it does not (every seed the same)."""
    import gymnasium

    from consensus_env.envs import GYM_ID

    env = gymnasium.make(GYM_ID, alpha=0.05, duration=0.5)
    for noisy, quiet in (
        (dict(noise=0.2), dict(noise=0.0)),  # delayed_pd
    ):
        for params, expected in ((noisy, False), (quiet, True)):
            policy = HUMAN_MODELS["delayed_pd"].for_env(env, **params)
            assert registry.deterministic_operator(policy) is expected
            r = evaluate(policy, seeds=SEEDS, alpha=0.05, duration=0.5, once_if_deterministic=True)
            assert r["deterministic"] is expected
            if expected:
                assert r["episodes"] == 1
                assert evaluate(policy, seeds=SEEDS, alpha=0.05, duration=0.5)["returns"] == [r["returns"][0]] * 3
            else:
                assert len(set(r["returns"])) == len(SEEDS)
    env.close()
    # a callable that declares nothing is not taken to be deterministic
    assert registry.deterministic_operator(lambda obs: np.zeros((len(obs), 2), np.float32)) is False


def test_the_default_grid_is_deterministic_and_the_random_variants_are_not():
    """Every cell of the default sweep (both configurations, the scripted and trained operators,
    the paper's fixed target) is deterministic, with or without certificates and with Remark 5's
    cells; random targets, jittered or lossy networks and the noisy human models are not; the
    delayed PD human (noise off by default) is."""
    cells, _ = bm.grid(configs=bm.CONFIGS, joint_pd_KDs=(40.0,))
    assert len(cells) >= 54 and {c["operator"] for c in cells} >= {"zero", "pd", "proportional", "trained"}
    assert all(bm.deterministic_cell(c) for c in cells)
    cert, _ = bm.grid(alphas=(0.05,), KIs=(10.0,), operators=("pd",), certificates=True, joint_pd_KDs=(40.0,))
    assert all(bm.deterministic_cell(c) for c in cert)
    kw = dict(alphas=(0.05,), KIs=(10.0,))
    for variant in (dict(target="random"), dict(network="jitter"), dict(network="lossy")):
        cells, _ = bm.grid(operators=("zero", "pd"), **kw, **variant)
        assert not any(bm.deterministic_cell(c) for c in cells), variant
    cells, _ = bm.grid(operators=("delayed_pd", "crossover", "impedance"), **kw)
    assert {c["operator"]: bm.deterministic_cell(c) for c in cells} == {
        "delayed_pd": True,
        "crossover": False,
        "impedance": False,
    }


def test_certificate_cells_still_work_with_one_episode(tmp_path):
    """A deterministic cell with certificates measures them on its one episode, the ratio every
    seed's own run gives."""
    (cell,) = bm.grid(
        alphas=(1.0,), KIs=(), operators=("pd",), episodes=2, duration=3.0, plant="analytic", certificates=True
    )[0]
    r = bm.run_cell(cell)["result"]
    assert r["deterministic"] and r["episodes"] == 1 and r["seeds_represented"] == [0, 1]
    (ratio,) = [e["certificate_ratio"] for e in r["per_episode"]]
    each = evaluate(seeds=[0, 1], certificates=True, **evaluation_kwargs(cell))
    assert [e["certificate_ratio"] for e in each["per_episode"]] == [ratio, ratio] and 0.0 < ratio <= 1.0


def test_the_paired_comparison_of_deterministic_cells_is_one_exact_difference(tmp_path):
    """Trained - PD on deterministic cells: one difference (n = 1, no interval), the difference of
    the two episodes, equal to every seed's explicit difference; the table and the summary show it
    without an interval."""
    payload = bm.benchmark(
        tmp_path / "b",
        alphas=(0.05,),
        KIs=(),
        operators=("pd", "trained"),
        episodes=len(SEEDS),
        duration=0.5,
        configs=("paper",),
        workers=1,
        progress=False,
        figures=False,
    )
    (p,) = payload["summary"]["paired"]
    assert p["deterministic"] is True and p["n"] == 1 and p["seeds_represented"] == SEEDS
    rows = {r["operator"]: r for r in payload["rows"]}
    for m in ("return", "effort_l2", "final_distance"):
        d = p["metrics"][m]
        assert d["ci95"] is None and d["differences"] == [d["mean"]]
        assert d["mean"] == rows["trained"][f"mean_{m}"] - rows["pd"][f"mean_{m}"]
    # every seed run explicitly gives that difference
    trained = evaluate("trained", seeds=SEEDS, alpha=0.05, duration=0.5)
    pd = evaluate("pd", seeds=SEEDS, alpha=0.05, duration=0.5)
    full = paired_difference(trained, pd)
    assert full["deterministic"] is False and full["n"] == len(SEEDS)
    assert full["metrics"]["return"]["differences"] == [p["metrics"]["return"]["mean"]] * len(SEEDS)
    md = (tmp_path / "b" / "results.md").read_text()
    line = next(ln for ln in md.splitlines() if ln.startswith("| dynamic | 0.05 | - | cmaes_"))
    assert "[" not in line and f"{p['metrics']['return']['mean']:+.3f} |" in line
    assert "every seed (deterministic: one episode each stands for seeds 0..2)" in payload["summary"]["text"]
    # a deterministic result that ran once pairs with a full one seed by seed
    once = evaluate("pd", seeds=SEEDS, alpha=0.05, duration=0.5, once_if_deterministic=True)
    mixed = paired_difference(trained, once)
    assert mixed["n"] == len(SEEDS) and mixed["seeds"] == SEEDS and mixed["deterministic"] is False
    assert mixed["metrics"]["return"]["differences"] == full["metrics"]["return"]["differences"]


def test_once_if_deterministic_must_be_a_bool():
    with pytest.raises(ValueError, match="once_if_deterministic"):
        evaluate("pd", seeds=[0], alpha=0.05, duration=0.5, once_if_deterministic="yes")


class _FalselyDeterministic:
    """PD that declares ``deterministic`` but adds to each world's force a bias drawn from that
    world's reset seed."""

    deterministic = True

    def __init__(self, env):
        self.pd = registry.make_operator("pd", env)
        self.bias = np.zeros(2)

    def reset(self, seeds):
        self.bias = np.stack([np.random.default_rng(int(s)).uniform(-0.5, 0.5, size=2) for s in seeds])

    def __call__(self, obs):
        return np.clip(self.pd(obs) + self.bias, -1.0, 1.0)


def test_a_false_deterministic_declaration_is_caught_not_trusted():
    """An operator that declares itself deterministic but draws from its seeds: the rule believes
    the declaration (it reads no actions), but running once checks a second seed and refuses
    the run by name; without the declaration the same operator runs every seed and they differ.
    An honest operator passes the check and reports its first seed."""
    import gymnasium

    from consensus_env.envs import GYM_ID

    env = gymnasium.make(GYM_ID, alpha=0.05, duration=0.5)
    try:
        liar = _FalselyDeterministic(env)
        assert registry.deterministic_operator(liar) is True
        with pytest.raises(ValueError, match=r"declares deterministic=True, but seeds 0 and 1 gave different"):
            evaluate(liar, seeds=SEEDS, alpha=0.05, duration=0.5, once_if_deterministic=True)
        with pytest.raises(ValueError, match="seeds 0 and 1"):  # one world per vector env, too
            evaluate(liar, seeds=SEEDS, alpha=0.05, duration=0.5, once_if_deterministic=True, num_envs=1)
        honest = _FalselyDeterministic(env)
        honest.reset = lambda seeds: None  # the bias stays 0
        r = evaluate(honest, seeds=SEEDS, alpha=0.05, duration=0.5, once_if_deterministic=True)
        assert r["episodes"] == 1 and r["seeds_represented"] == SEEDS
        assert r["returns"] == evaluate("pd", seeds=[0], alpha=0.05, duration=0.5)["returns"]
        liar.deterministic = False
        r = evaluate(liar, seeds=SEEDS, alpha=0.05, duration=0.5, once_if_deterministic=True)
        assert r["deterministic"] is False and len(set(r["returns"])) == len(SEEDS)
    finally:
        env.close()
