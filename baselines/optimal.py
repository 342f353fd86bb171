"""The open-loop optimum, re-exported from :mod:`baselines.experiments.optimal`."""

from .experiments.optimal import *  # noqa: F401,F403
from .experiments.optimal import __all__  # noqa: F401
