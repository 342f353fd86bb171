"""The settings of one ``consensus-env networks`` run: :class:`NetworksConfig`, one typed record
whose fields are the command's options (:func:`consensus_env.options.add_fields` builds them, in
field order, from each field's default and ``metadata``: the shared option it is, its help, its
argparse type or action), and :meth:`NetworksConfig.kwargs`, the keyword arguments of
:func:`consensus_env.apps.networks.run_studies` it stands for; with the studies' names
(:data:`STUDIES`) and the default output directory.  Re-exported by
:mod:`consensus_env.apps.networks`.
"""

from __future__ import annotations

import argparse
import dataclasses
from dataclasses import dataclass, field

from ..options import (
    ADDRESS,
    BACKEND,
    NO_FIGURES,
    NO_PROGRESS,
    OUT,
    PLANT,
    QUICK,
    WORKERS,
    AppendTuple,
    record_from_args,
)

__all__ = ["NetworksConfig", "config_from_args", "STUDIES", "DEFAULT_OUT"]

#: Where the command writes its figures (and its cells, in ``cells/``) unless told otherwise.
DEFAULT_OUT = "docs/img"
#: The studies, in the order they run.
STUDIES = ("alpha0", "alpha10", "switching", "effort")


@dataclass(frozen=True)
class NetworksConfig:
    """The options of one ``consensus-env networks`` run, one field each (its ``metadata`` is its
    help), with the defaults of :func:`~consensus_env.apps.networks.run_studies` (but the
    progress, which a command shows).  ``study`` None: every study of :data:`STUDIES`.  The values
    are checked where they are used (the studies and the runner), as a Python call checks them;
    the command line's choices and types check them first.  The fields are named after the
    options (``study``, ``no_figures``, ``no_progress``); :meth:`kwargs` names them as
    :func:`~consensus_env.apps.networks.run_studies` does."""

    study: tuple[str, ...] | None = field(
        default=None,
        metadata={"action": AppendTuple, "choices": STUDIES, "help": "run only this study (repeatable)"},
    )
    plant: str = field(default="pymunk", metadata={"option": PLANT, "help": "the plant (default: pymunk, the paper's)"})
    out: str = field(
        default=DEFAULT_OUT,
        metadata={"option": OUT, "help": "figure directory; the runs are cached in OUT/cells (default: %(default)s)"},
    )
    quick: bool = field(
        default=False,
        metadata={"option": QUICK, "help": "short runs and a coarse sweep (a smoke test, not the documented numbers)"},
    )
    backend: str = field(default="local", metadata={"option": BACKEND})
    workers: int | None = field(default=None, metadata={"option": WORKERS})
    address: str | None = field(default=None, metadata={"option": ADDRESS})
    no_figures: bool = field(default=False, metadata={"option": NO_FIGURES})
    no_progress: bool = field(default=False, metadata={"option": NO_PROGRESS})

    def kwargs(self) -> dict:
        """The keyword arguments of :func:`~consensus_env.apps.networks.run_studies` this record
        stands for (``studies``, every one of :data:`STUDIES` for None, ``figures`` and
        ``progress`` for the fields ``study``, ``no_figures`` and ``no_progress``; every other field
        by its name)."""
        own = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        study = own.pop("study")
        renamed = {
            "studies": STUDIES if study is None else study,
            "figures": not own.pop("no_figures"),
            "progress": not own.pop("no_progress"),
        }
        return {**own, **renamed}


def config_from_args(args: argparse.Namespace) -> NetworksConfig:
    """The :class:`NetworksConfig` of parsed ``consensus-env networks`` arguments."""
    return record_from_args(NetworksConfig, args)
