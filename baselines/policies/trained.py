"""Trained operators: SB3 model files as policies, the shipped models, and the checks that come
before any model file is unpickled.

* :func:`trained_policy` loads a shipped operator (``baselines/models/``) or a file you name, as
  a :class:`TrainedPolicy`; :func:`shipped_models` lists the shipped ones.
* :func:`read_model_zip` checks that a file is an SB3 model zip (its ``data`` and
  ``policy.pth`` members) and reads its plain-JSON members without unpickling anything;
  :func:`load_model` is the one function of the package that unpickles a model.

**Security.** SB3 model files are pickles: loading one can run arbitrary code.  Load only files
you trust (the shipped ones, or ones you trained yourself).  Nothing is loaded from the current
directory or from a directory named by an environment variable.

Needs stable-baselines3 (the ``train`` extra) only to load a model; listing and checking do not.
"""

from __future__ import annotations

import io
import json
import os
import pickle
import re
import zipfile
from pathlib import Path

import numpy as np

__all__ = [
    "ALGOS",
    "MODELS_DIR",
    "MAX_MODEL_BYTES",
    "METADATA_MEMBER",
    "TrainedPolicy",
    "deterministic_actions",
    "trained_policy",
    "shipped_models",
    "shipped_name",
    "read_model_zip",
    "read_metadata",
    "load_model",
]

#: Algorithms a model file may hold.
ALGOS = ("ppo", "sac")
#: Where the shipped models live (inside the package).
MODELS_DIR = Path(__file__).resolve().parents[1] / "models"
#: Size limit of a shipped model, bytes.
MAX_MODEL_BYTES = 2_000_000
#: The plain-JSON member of a model zip that holds the run's settings.
METADATA_MEMBER = "consensus_env.json"
_SHIPPED_RE = re.compile(r"^(?P<algo>[a-z]+)_(?P<controller>[a-z]+)_alpha(?P<alpha>[^_]+?)(?:_KI(?P<KI>[^_]+))?\.zip$")


def shipped_name(algo: str = "ppo", controller: str = "dynamic", alpha: float = 0.05, KI: float | None = None) -> str:
    """File name of a shipped model, e.g. ``ppo_dynamic_alpha0.05.zip``."""
    return f"{algo}_{controller}_alpha{float(alpha):g}" + ("" if KI is None else f"_KI{float(KI):g}") + ".zip"


def read_model_zip(source, label: str | None = None) -> dict:
    """Check that ``source`` (a path, or the bytes of a file) is an SB3 model zip, without
    unpickling anything.  Returns ``{"metadata": <our JSON member or {}>, "data": <SB3's JSON
    record>, "algo": "ppo" | "sac" | None}``; raises ValueError naming the file (``label``,
    default the path) when it is not a zip or lacks SB3's ``data`` and ``policy.pth`` members."""
    name = label if label is not None else os.fspath(source) if not isinstance(source, bytes) else "<bytes>"
    try:
        with zipfile.ZipFile(io.BytesIO(source) if isinstance(source, bytes) else source) as zf:
            names = set(zf.namelist())
            meta = json.loads(zf.read(METADATA_MEMBER)) if METADATA_MEMBER in names else {}
            data = json.loads(zf.read("data")) if "data" in names else None
    except (zipfile.BadZipFile, ValueError, UnicodeDecodeError):
        raise ValueError(f"{name} is not an SB3 model zip") from None
    if data is None or "policy.pth" not in names:
        raise ValueError(f"{name} is not an SB3 model zip (no 'data' and 'policy.pth' members)")
    if not isinstance(meta, dict) or not isinstance(data, dict):
        raise ValueError(f"{name} is not an SB3 model zip (its JSON members are not objects)")
    policy_class = data.get("policy_class")
    module = str(policy_class.get("__module__", "")) if isinstance(policy_class, dict) else ""
    # our metadata names the algorithm; without it, SB3's record of the policy class does
    algo = meta.get("config", {}).get("algo") or ("sac" if ".sac." in module else "ppo" if module else None)
    return {"metadata": meta, "data": data, "algo": algo}


def read_metadata(path) -> dict:
    """The ``consensus_env.json`` member of a model zip ({} if it has none); ValueError if the
    file is not an SB3 model zip."""
    return read_model_zip(path)["metadata"]


def _algo_class(algo: str):
    if algo == "ppo":
        from stable_baselines3 import PPO

        return PPO
    if algo == "sac":
        from stable_baselines3 import SAC

        return SAC
    raise ValueError(f"unknown algo {algo!r}; choose from {list(ALGOS)}")


def load_model(source, algo: str, *, label: str, **load_kwargs):
    """Unpickle the SB3 ``algo`` model in ``source`` (a path or the bytes of a file, already
    checked by :func:`read_model_zip`) with ``cls.load(..., device="cpu", **load_kwargs)``.  A
    file SB3 cannot load raises ValueError naming ``label``.  Only files you trust."""
    cls = _algo_class(algo)
    try:
        return cls.load(io.BytesIO(source) if isinstance(source, bytes) else source, device="cpu", **load_kwargs)
    except (
        AssertionError,
        KeyError,
        IndexError,
        TypeError,
        RuntimeError,
        ValueError,
        AttributeError,
        EOFError,
        pickle.UnpicklingError,
        zipfile.BadZipFile,
    ) as e:
        raise ValueError(f"{label} is not a compatible {algo} model: {type(e).__name__}: {e}") from None


def shipped_models() -> dict:
    """The models shipped in ``baselines/models/``: file stem -> path, algo, controller, alpha,
    KI, size in bytes, and (from the model's JSON member) the command that regenerates it and
    its final evaluation."""
    found = {}
    for path in sorted(MODELS_DIR.glob("*.zip")):
        m = _SHIPPED_RE.match(path.name)
        if m is None:
            continue
        meta = read_metadata(path)
        found[path.stem] = {
            "path": str(path),
            "algo": m["algo"],
            "controller": m["controller"],
            "alpha": float(m["alpha"]),
            "KI": None if m["KI"] is None else float(m["KI"]),
            "bytes": path.stat().st_size,
            "command": meta.get("command"),
            "final_eval": meta.get("final_eval"),
            "pd_reference": meta.get("pd_reference"),
        }
    return found


def deterministic_actions(model, obs) -> np.ndarray:
    """An SB3 model's deterministic actions for one observation (D,) or a batch (B, D), float32.
    A batch is evaluated row by row: torch's batched matmul rounds a row by its position in the
    batch, and a world's action must not depend on the batch it is evaluated in."""
    obs = np.asarray(obs, dtype=np.float32)
    if obs.ndim == 2:
        rows = [np.asarray(model.predict(row, deterministic=True)[0], dtype=np.float32) for row in obs]
        return np.stack(rows) if rows else np.zeros((0, 2), np.float32)
    return np.asarray(model.predict(obs, deterministic=True)[0], dtype=np.float32)


class TrainedPolicy:
    """A loaded SB3 operator as a policy: ``policy(obs)`` maps an observation (D,) or a batch
    (B, D) to deterministic normalised forces (2,) or (B, 2), float32 in [-1, 1].  A batch is
    evaluated row by row, so each row's action is the one its observation gets alone."""

    def __init__(self, model, path: Path, metadata: dict):
        self.model, self.path, self.metadata = model, path, metadata
        norm = metadata.get("obs_normalization")
        self._norm = (
            None
            if norm is None
            else (np.asarray(norm["mean"]), np.sqrt(np.asarray(norm["var"]) + norm["epsilon"]), float(norm["clip_obs"]))
        )

    def __call__(self, obs):
        obs = np.asarray(obs, dtype=np.float32)
        if obs.ndim not in (1, 2):
            raise ValueError(f"obs must have shape (D,) or (B, D), got {obs.shape}")
        return self._act(obs)

    def _act(self, obs: np.ndarray) -> np.ndarray:
        if self._norm is not None:  # as SB3's VecNormalize.normalize_obs with the training statistics
            mean, std, clip = self._norm
            obs = np.clip((obs - mean) / std, -clip, clip).astype(np.float32)
        return np.clip(deterministic_actions(self.model, obs), -1.0, 1.0)

    def __repr__(self):
        return f"TrainedPolicy({str(self.path)!r})"


def trained_policy(
    alpha: float | None = None,
    controller: str = "dynamic",
    path: str | os.PathLike | None = None,
    *,
    KI: float | None = None,
    algo: str = "ppo",
) -> TrainedPolicy:
    """A trained operator as a policy (see :class:`TrainedPolicy`).

    With ``path``: that file, and nothing else.  Without: the shipped model for ``algo``,
    ``controller``, ``alpha`` (and ``KI``) in ``baselines/models/`` (see :func:`shipped_models`),
    and nothing else; FileNotFoundError (naming alpha) when none is shipped.  A file that is not
    an SB3 model zip raises ValueError naming it, before anything is unpickled.

    SB3 model files are pickles and loading one can run arbitrary code: load only files you
    trust (the shipped ones, or your own).  Needs only stable-baselines3 (the ``train`` extra)."""
    if path is None:
        if alpha is None:
            raise ValueError("trained_policy needs alpha (for a shipped model) or path (for your own file)")
        if algo not in ALGOS:
            raise ValueError(f"unknown algo {algo!r}; choose from {list(ALGOS)}")
        path = MODELS_DIR / shipped_name(algo, controller, alpha, KI)
        if not path.is_file():
            have = sorted(shipped_models())
            raise FileNotFoundError(
                f"no shipped {algo} operator for alpha={float(alpha):g} (controller={controller!r}"
                + ("" if KI is None else f", KI={float(KI):g}")
                + f"): {path.name} is not in "
                f"{MODELS_DIR}; shipped: {have}. Train one with `consensus-env train --algo {algo} "
                f"--alpha {float(alpha):g} ... --ship` or pass path="
            )
    else:
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"no model file {path}")
    info = read_model_zip(path)
    algo = info["algo"] or algo
    if algo not in ALGOS:
        raise ValueError(f"unknown algo {algo!r} in {path}; choose from {list(ALGOS)}")
    # schedules are pickled closures: replace them (inference does not use them)
    custom = {"learning_rate": 0.0, "lr_schedule": lambda _: 0.0, "clip_range": lambda _: 0.0}
    model = load_model(path, algo, label=str(path), custom_objects=custom)
    return TrainedPolicy(model, path, info["metadata"])
