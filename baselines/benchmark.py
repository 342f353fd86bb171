"""The manipulability benchmark, re-exported from :mod:`baselines.experiments.benchmark`."""

from .experiments.benchmark import *  # noqa: F401,F403
from .experiments.benchmark import __all__  # noqa: F401
