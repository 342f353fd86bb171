"""Linear residual operators: the paper's PD human plus a learnt linear correction.

A :class:`LinearOperator` acts as

    a = clip(base(o) + W o_local + b, -1, 1)

with ``o_local`` the first :data:`~consensus_env.envs.core.OBS` ``.LOCAL_SIZE`` entries of the
operator observation (own position and velocity, consensus, last force, elapsed fraction),
``W`` (2, LOCAL_SIZE) and ``b`` (2,) the learnt parameters, and ``base`` the PD human
(:class:`~baselines.policies.scripted.PDPolicy`) or nothing.  With ``W = 0, b = 0`` it *is*
the base operator, so training starts from PD.  Where PD's force is not saturated (the base
clips it to [-1, 1] before the correction is added), PD with other gains, the
consensus-pushing law (:class:`~baselines.policies.scripted.ProportionalPolicy`) and every
mix of the two lie in the class.  ``consensus-env train --algo cmaes`` learns ``W`` and ``b``
(:mod:`baselines.training.es`).

Files are plain JSON (no pickle: loading one runs no code), written by :func:`save_operator`
and read by :func:`load_operator`::

    {"format": "consensus_env.linear_operator", "version": 1,
     "weights": [[...], [...]], "bias": [bx, by], "base": {"name": "pd", ...} | null,
     "env": {...}, "config": {...}, "command": "...", "final_eval": {...}, "pd_reference": {...}}

Each row's action depends on its own observation only (the product is an elementwise multiply
and a sum over the last axis), so a world's action does not depend on the batch it is in.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from consensus_env.envs.core import OBS
from consensus_env.files import atomic_write_text

from .scripted import base_policy, base_record

__all__ = [
    "FORMAT",
    "FORMAT_VERSION",
    "N_PARAMETERS",
    "PARAMETER_SCALES",
    "LinearOperator",
    "linear_actions",
    "save_operator",
    "load_operator",
]

FORMAT = "consensus_env.linear_operator"
FORMAT_VERSION = 1
#: Entries of ``theta`` (``W`` row by row, then ``b``).
N_PARAMETERS = 2 * OBS.LOCAL_SIZE + 2


def _scales() -> np.ndarray:
    per_entry = np.zeros(OBS.LOCAL_SIZE)
    per_entry[OBS.OWN_POSITION] = per_entry[OBS.CONSENSUS] = 1.0
    per_entry[OBS.OWN_VELOCITY] = 0.1
    per_entry[OBS.FORCE] = 0.05
    per_entry[OBS.ELAPSED] = 0.1
    scales = np.concatenate([per_entry, per_entry, [0.05, 0.05]])
    scales.setflags(write=False)
    return scales


#: The size of a meaningful change of each entry of ``theta`` (CMA-ES's initial step per
#: coordinate, times ``sigma0``).  Positions are divided by the reach L = 4.2 m, so a gain of
#: 1 on them is 40 N / 4.2 m = 9.5 N/m, a third of PD's kp = 30 N/m; a velocity gain of 0.1 is
#: 2 N s/m, and PD's kd = 15 N s/m is close to the value (about 2 kd) where the sampled loop
#: chatters; feeding back the last force with a gain near 1 makes the force oscillate.
PARAMETER_SCALES = _scales()
#: Largest file :func:`load_operator` reads, bytes.
MAX_FILE_BYTES = 2_000_000


def linear_actions(weights: np.ndarray, bias: np.ndarray, obs: np.ndarray, base=None) -> np.ndarray:
    """``clip(base(obs) + W obs_local + b, -1, 1)`` as float32, row by row.

    ``obs`` (D,) or (B, D); ``weights`` (2, L) and ``bias`` (2,) shared by every row, or
    (B, 2, L) and (B, 2) with one set per row (the batched candidates of a training
    generation).  The one definition of a linear operator's action: training and
    :class:`LinearOperator` both call it."""
    obs = np.asarray(obs, dtype=np.float64)
    local = obs[..., : OBS.LOCAL_SIZE]
    # elementwise product and a sum over the last axis: a row's result is independent of the batch
    a = np.sum(np.asarray(weights)[..., :, :] * local[..., None, :], axis=-1) + bias
    if base is not None:
        a = a + base(obs)
    return np.clip(a, -1.0, 1.0).astype(np.float32)


@dataclass(frozen=True, eq=False)
class LinearOperator:
    """A linear residual operator (see the module doc): ``policy(obs)`` maps an observation (D,)
    or a batch (B, D) to normalised forces (2,) or (B, 2), float32 in [-1, 1]."""

    weights: np.ndarray
    bias: np.ndarray
    base: object = None
    metadata: dict = field(default_factory=dict)
    path: Path | None = None

    #: A linear law of the observation: no draws (``baselines.policies.registry.deterministic_operator``).
    deterministic = True

    def __post_init__(self):
        w = np.array(self.weights, dtype=np.float64)
        b = np.array(self.bias, dtype=np.float64)
        if w.shape != (2, OBS.LOCAL_SIZE) or not np.all(np.isfinite(w)):
            raise ValueError(f"weights must be a finite (2, {OBS.LOCAL_SIZE}) array, got shape {w.shape}")
        if b.shape != (2,) or not np.all(np.isfinite(b)):
            raise ValueError(f"bias must be a finite (2,) array, got shape {b.shape}")
        w.setflags(write=False)
        b.setflags(write=False)
        object.__setattr__(self, "weights", w)
        object.__setattr__(self, "bias", b)

    @classmethod
    def from_vector(cls, theta, base=None, **kwargs) -> LinearOperator:
        """The operator of the parameter vector ``theta`` (:data:`N_PARAMETERS`: ``W`` row by row, then ``b``)."""
        theta = np.asarray(theta, dtype=np.float64)
        if theta.shape != (N_PARAMETERS,):
            raise ValueError(f"theta must have shape ({N_PARAMETERS},), got {theta.shape}")
        return cls(theta[: 2 * OBS.LOCAL_SIZE].reshape(2, OBS.LOCAL_SIZE), theta[2 * OBS.LOCAL_SIZE :], base, **kwargs)

    @property
    def vector(self) -> np.ndarray:
        return np.concatenate([self.weights.reshape(-1), self.bias])

    def __call__(self, obs):
        obs = np.asarray(obs, dtype=np.float32)
        if obs.ndim not in (1, 2) or obs.shape[-1] < OBS.LOCAL_SIZE:
            raise ValueError(f"obs must have shape (D,) or (B, D) with D >= {OBS.LOCAL_SIZE}, got {obs.shape}")
        return linear_actions(self.weights, self.bias, obs, self.base)

    def __repr__(self):
        return f"LinearOperator({'' if self.path is None else repr(str(self.path))})"


def save_operator(path, operator: LinearOperator, **metadata) -> Path:
    """Write ``operator`` (and ``metadata``: JSON-serialisable settings, evaluations, the
    command) to ``path`` as JSON, atomically."""
    record = {
        **metadata,
        "format": FORMAT,
        "version": FORMAT_VERSION,
        "weights": operator.weights.tolist(),
        "bias": operator.bias.tolist(),
        "base": base_record(operator.base),
    }
    path = Path(path)
    atomic_write_text(path, json.dumps(record, indent=1, sort_keys=True, allow_nan=False) + "\n")
    return path


def load_operator(path) -> LinearOperator:
    """The operator in the JSON file ``path``; ValueError naming the file when it is not one."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no operator file {path}")
    if path.stat().st_size > MAX_FILE_BYTES:
        raise ValueError(f"{path} is larger than {MAX_FILE_BYTES} bytes: not a linear operator file")
    try:
        record = json.loads(path.read_text(), parse_constant=lambda c: math.nan)
    except (ValueError, UnicodeDecodeError):
        raise ValueError(f"{path} is not a linear operator file (not JSON)") from None
    if not isinstance(record, dict) or record.get("format") != FORMAT:
        raise ValueError(f"{path} is not a linear operator file (no format {FORMAT!r})")
    if record.get("version") != FORMAT_VERSION:
        raise ValueError(f"{path}: linear operator format version {record.get('version')!r} is not {FORMAT_VERSION}")
    try:
        return LinearOperator(
            record["weights"],
            record["bias"],
            base_policy(record.get("base")),
            {k: v for k, v in record.items() if k not in ("weights", "bias")},
            Path(os.fspath(path)),
        )
    except (KeyError, TypeError, ValueError) as exc:
        raise ValueError(f"{path} is not a valid linear operator file: {exc}") from None
