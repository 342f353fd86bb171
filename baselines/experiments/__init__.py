"""Experiments on the operator envs: the evaluation every other experiment builds on
(:mod:`.evaluate`), the manipulability benchmark (:mod:`.benchmark`) and the open-loop optimum
(:mod:`.optimal`)."""
