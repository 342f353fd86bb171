"""The scripted operators, re-exported from :mod:`baselines.policies.scripted`."""

from .policies.scripted import *  # noqa: F401,F403
from .policies.scripted import __all__  # noqa: F401
