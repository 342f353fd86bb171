"""A new human operator model in one file: the paper's PD human with a physiological tremor.

At agent step ``k`` (time ``t = k dt``, ``dt`` the env's action period) the hand applies

    F = -kd x' - kp (x - x_h) + amplitude sin(2 pi frequency t) (1, 1)

the paper's PD force on what it sees plus a tremor of ``amplitude`` newtons at ``frequency``
hertz on both axes (a parkinsonian rest tremor lies at 4-6 Hz).  The force is held over each
action period, so a tremor faster than ``1 / (2 dt)`` (10 Hz at the default 0.05 s) aliases; at
exactly that frequency it is sampled at its zeros.  It draws nothing (``NOISE`` is empty), so
its episodes are the same whatever the seeds.  The action is ``F / max_force``, unclipped: the
env clips it.

One :func:`~baselines.policies.registry.register_human_model` call adds it to
``baselines.policies.human.MODELS`` and makes it the operator ``tremor`` (kind ``"human"``)
whose options are its parameters: ``make_operator("tremor", env, amplitude=1.0)``,
``evaluate("tremor", ...)``, ``consensus-env evaluate --operator tremor`` and a benchmark cell
with ``operator="tremor"`` know it.

Run it: ``python examples/extending/tremor_hand.py`` evaluates it next to the paper's PD
operator on two episodes of the default env.
"""

from __future__ import annotations

import numpy as np

from baselines.policies.human import HumanModel
from baselines.policies.registry import register_human_model
from baselines.policies.scripted import PDPolicy


class TremorHand(HumanModel):
    """The paper's PD force plus ``amplitude sin(2 pi frequency t)`` on both axes (see the module doc)."""

    #: name -> (default, must be > 0)
    PARAMETERS = {"kp": (30.0, False), "kd": (15.0, False), "amplitude": (2.0, False), "frequency": (5.0, True)}
    NOISE = ()  # it draws nothing

    def _new_state(self, B: int) -> None:
        self._pd = PDPolicy(reach=self.reach, max_force=self.max_force, kd=self.kd, kp=self.kp)

    def _force(self, k, obs, e, v):
        tremor = self.amplitude * np.sin(2.0 * np.pi * self.frequency * k * self.dt)
        return self._pd.force(obs) + tremor[:, None]


register_human_model("tremor", TremorHand, description="the paper's PD human with a sinusoidal tremor")


def main() -> None:
    from baselines.experiments.evaluate import evaluate

    for name in ("tremor", "pd"):
        for ep in evaluate(name, episodes=2, seed=0, duration=10.0)["per_episode"]:
            print(f"{name}, seed {ep['seed']}: return {ep['return']:.4f}, effort {ep['effort_l2']:.1f} N^2 s")


if __name__ == "__main__":
    main()
