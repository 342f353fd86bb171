"""The execution backends, re-exported from :mod:`consensus_env.backends` (where every pool of
the package, the reproduction's included, gets them)."""

from consensus_env.backends import *  # noqa: F401,F403
from consensus_env.backends import __all__  # noqa: F401
