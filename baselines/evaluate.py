"""The evaluation, re-exported from :mod:`baselines.experiments.evaluate`."""

from .experiments.evaluate import *  # noqa: F401,F403
from .experiments.evaluate import __all__  # noqa: F401
