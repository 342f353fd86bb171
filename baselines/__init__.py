"""Operators for the consensus_env environments and the experiments built on them.

``policies/``     scripted laws, trained SB3 models (and the shipped ones), open-loop sequences
``training/``     SB3 training: settings, env adapters, the evaluation callback, runs, command line
``experiments/``  the one evaluation, the manipulability benchmark, the open-loop optimum
``arguments``     the argument checks and argparse types the modules share

``baselines.sb3``, ``.evaluate``, ``.benchmark``, ``.optimal``, ``.scripted`` and ``.backends``
re-export the documented names from their homes.
"""
