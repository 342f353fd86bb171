"""A plain env.step loop on consensus_env/Operator-v1: the paper's PD human, then random actions.

python examples/step_loop.py [--steps N]
"""

import argparse

import gymnasium as gym

import consensus_env  # noqa: F401  (registers consensus_env/Operator-v1)
from baselines.policies.scripted import PDPolicy


def run(policy_name: str, steps: int, seed: int = 0) -> dict:
    env = gym.make("consensus_env/Operator-v1", alpha=0.05)
    obs, info = env.reset(seed=seed)
    policy = PDPolicy.for_env(env)
    total = 0.0
    for _ in range(steps):
        action = policy(obs) if policy_name == "pd" else env.action_space.sample()
        obs, reward, terminated, truncated, info = env.step(action)
        total += reward
        if terminated or truncated:
            break
    env.close()
    return {
        "policy": policy_name,
        "return": total,
        "distance": info["distance"],
        "effort_l2": info["effort_l2"],
        "shift": info["shift_norm"],
        "status": info["status"],
    }


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=600, help="agent steps (600 = the whole 30 s episode)")
    args = parser.parse_args(argv)
    for name in ("pd", "random"):
        r = run(name, args.steps)
        print(
            f"{r['policy']:>6}: return {r['return']:8.3f}  consensus-target {r['distance']:.3f} m  "
            f"effort {r['effort_l2']:9.1f} N^2 s  shift {r['shift']:.3f} m  status {r['status']}"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
