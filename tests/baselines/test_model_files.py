"""Model files: a trained operator is loaded only from a path the user gives or from the models
the package ships (``baselines/models/``, through ``baselines.policies.trained.trained_policy``);
no pickle is loaded from anywhere else -- not from the current directory, not from a directory
named by an environment variable, not by any other function of the package.

Every file the interpreter opens while ``trained_policy`` runs is recorded with an audit hook
(PEP 578), so the checks see what really happens, not what the code claims.
"""

from __future__ import annotations

import ast
import sys
from pathlib import Path

import numpy as np
import pytest

import consensus_env  # noqa: E402,F401  (registers the envs)
from consensus_env.envs import GYM_ID

pytest.importorskip("stable_baselines3", reason="baselines.sb3 needs stable-baselines3")
from baselines import sb3  # noqa: E402

pytestmark = pytest.mark.train

REPO = Path(__file__).resolve().parents[2]
ALPHAS = (10.0, 0.05, 0.0, 0.123)

# --- audit hook: record file opens and unpickling while a flag is set -------------------------------
_RECORD: list | None = None


def _hook(event, args):
    if _RECORD is None:
        return
    if event == "open" and args and isinstance(args[0], (str, bytes, Path)):
        _RECORD.append(("open", str(args[0] if not isinstance(args[0], bytes) else args[0].decode(errors="replace"))))
    elif event in ("os.listdir", "os.scandir", "glob.glob") and args:
        _RECORD.append((event, str(args[0])))
    elif event == "pickle.find_class":
        _RECORD.append(("unpickle", f"{args[0]}.{args[1]}"))


sys.addaudithook(_hook)


class Recorder:
    def __enter__(self):
        global _RECORD
        _RECORD = []
        self.events = _RECORD
        return self

    def __exit__(self, *exc):
        global _RECORD
        _RECORD = None
        return False

    def paths(self, kinds=("open", "os.listdir", "os.scandir", "glob.glob")):
        return [Path(p).resolve() for k, p in self.events if k in kinds and p]

    @property
    def unpickled(self):
        return [p for k, p in self.events if k == "unpickle"]


def _inside(path: Path, root: Path) -> bool:
    try:
        path.resolve().relative_to(root.resolve())
        return True
    except ValueError:
        return False


@pytest.fixture(scope="module", autouse=True)
def _heavy_imports():
    """Import torch and SB3 before anything is recorded: their own start-up reads many files."""
    pytest.importorskip("stable_baselines3")
    import stable_baselines3  # noqa: F401
    import torch  # noqa: F401


@pytest.fixture
def decoy(tmp_path, monkeypatch):
    """A working directory and environment full of model files that must never be read."""
    root = tmp_path / "decoy"
    names = [sb3.shipped_name("ppo", "dynamic", a) for a in ALPHAS] + ["model.zip", "ppo.zip", "operator.zip"]
    for sub in ("", "baselines/models", "models", "runs/x"):
        d = root / sub
        d.mkdir(parents=True, exist_ok=True)
        for name in names:
            (d / name).write_bytes(b"PK\x03\x04 decoy: must never be opened")
    monkeypatch.chdir(root)
    for var in (
        "CONSENSUS_ENV_MODELS",
        "CONSENSUS_ENV_MODEL_DIR",
        "CONSENSUS_ENV_MODEL",
        "CONSENSUS_ENV_DATA",
        "SB3_MODEL_PATH",
        "MODEL_DIR",
        "MODELS_DIR",
        "XDG_DATA_HOME",
        "XDG_CACHE_HOME",
    ):
        monkeypatch.setenv(var, str(root / "models"))
    return root


@pytest.fixture(scope="module")
def user_model(tmp_path_factory):
    """A small PPO operator saved by the user (untrained: only the file format matters here)."""
    import gymnasium as gym
    from stable_baselines3 import PPO

    env = gym.make(GYM_ID, engage_time=0.0, duration=0.5)
    model = PPO("MlpPolicy", env, n_steps=64, batch_size=64, seed=0, device="cpu", policy_kwargs=dict(net_arch=[8]))
    path = tmp_path_factory.mktemp("user") / "my_operator.zip"
    model.save(path)
    env.close()
    return path


# --- without a path: the shipped models and nothing else ----------------------------------------------
@pytest.mark.parametrize("alpha", ALPHAS)
def test_shipped_lookup_reads_nothing_from_cwd_or_environment(decoy, alpha):
    with Recorder() as rec:
        try:
            policy = sb3.trained_policy(alpha, algo="ppo")
        except FileNotFoundError as exc:
            policy = None
            assert f"{alpha:g}" in str(exc), f"the error should name alpha: {exc}"
    touched = [p for p in rec.paths() if _inside(p, decoy)]
    assert not touched, f"trained_policy({alpha}) looked at {touched}"
    if policy is None:
        assert not rec.unpickled, f"nothing was found, yet {rec.unpickled[:5]} were unpickled"
    else:
        assert _inside(Path(policy.path), sb3.MODELS_DIR), policy.path
        assert policy.path.name == sb3.shipped_name("ppo", "dynamic", alpha)


def test_shipped_models_live_in_the_package_and_are_small():
    for _name, info in sb3.shipped_models().items():
        path = Path(info["path"])
        assert _inside(path, sb3.MODELS_DIR), path
        assert _inside(path, REPO / "baselines"), path
        assert path.stat().st_size < sb3.MAX_MODEL_BYTES
    assert _inside(sb3.MODELS_DIR, Path(sb3.__file__).parent), "MODELS_DIR must be inside the package"


def test_shipped_models_listing_ignores_cwd(decoy):
    with Recorder() as rec:
        sb3.shipped_models()
    touched = [p for p in rec.paths() if _inside(p, decoy)]
    assert not touched, touched
    assert not rec.unpickled, "listing models must not unpickle anything"


# --- with a path: that file, and nothing else --------------------------------------------------------
def test_user_path_loads_exactly_that_file(decoy, user_model):
    with Recorder() as rec:
        policy = sb3.trained_policy(path=str(user_model))
    assert Path(policy.path).resolve() == user_model.resolve()
    model_files = {p for p in rec.paths(("open",)) if p.suffix == ".zip"}
    assert model_files == {user_model.resolve()}, model_files
    assert not [p for p in rec.paths() if _inside(p, decoy)]
    assert not [p for p in rec.paths() if _inside(p, sb3.MODELS_DIR)], "a shipped model was read as well"
    action = policy(np.zeros(9, dtype=np.float32))
    assert action.shape == (2,) and np.all(np.abs(action) <= 1)


def test_user_path_wins_over_alpha(decoy, user_model):
    """trained_policy(alpha, path=...) must load the file given, not a shipped model for alpha."""
    with Recorder() as rec:
        policy = sb3.trained_policy(10.0, "dynamic", str(user_model))
    assert Path(policy.path).resolve() == user_model.resolve()
    assert not [p for p in rec.paths() if _inside(p, sb3.MODELS_DIR)]


def test_missing_user_path_does_not_fall_back(decoy, tmp_path):
    missing = tmp_path / "nowhere" / sb3.shipped_name("ppo", "dynamic", 0.05)
    with Recorder() as rec:
        with pytest.raises(FileNotFoundError, match="nowhere"):
            sb3.trained_policy(0.05, path=missing)
    assert not rec.unpickled
    assert not [p for p in rec.paths() if _inside(p, decoy) or _inside(p, sb3.MODELS_DIR)]


def test_a_file_that_is_not_a_model_is_refused_without_unpickling(decoy):
    bogus = decoy / "model.zip"  # the decoy bytes: not a zip
    with Recorder() as rec:
        with pytest.raises(ValueError, match="not an SB3 model"):
            sb3.trained_policy(path=bogus)
    assert not rec.unpickled


@pytest.mark.parametrize(
    "members",
    [
        {"hello.txt": "a zip, but not a model"},
        {"data": "not json", "policy.pth": ""},
        {"data": "{}", "policy.pth": "garbage"},
        {"data": '{"policy_class": {":type:": "x"}}', "policy.pth": b"\x80\x04garbage"},
    ],
    ids=["no-members", "bad-json", "empty-record", "bad-weights"],
)
@pytest.mark.filterwarnings("ignore:Detected pickle protocol:UserWarning")  # torch, on the bad weights
def test_a_zip_that_is_not_a_model_is_a_value_error_naming_it(tmp_path, members):
    import zipfile

    path = tmp_path / "odd.zip"
    with zipfile.ZipFile(path, "w") as zf:
        for name, data in members.items():
            zf.writestr(name, data)
    with pytest.raises(ValueError, match=str(path)):
        sb3.trained_policy(path=path)


# --- nothing else in the package loads pickles ----------------------------------------------------------
_LOADERS = {
    "pickle",
    "cloudpickle",
    "dill",
    "joblib",
    "marshal",
    "torch",
    "shelve",
    "PPO",
    "SAC",
    "A2C",
    "TD3",
    "DDPG",
    "DQN",
    "cls",
    "model",
    "algo",
    "algorithm",
}


def _pickle_loads(tree: ast.AST):
    """(function name, line) of every call that may unpickle: X.load/loads for X in _LOADERS,
    np.load(..., allow_pickle=True), pandas.read_pickle, shelve.open, load_from_zip_file."""
    parents = {}
    for node in ast.walk(tree):
        for child in ast.iter_child_nodes(node):
            parents[child] = node

    def enclosing(node):
        while node in parents:
            node = parents[node]
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                return node.name
        return "<module>"

    for node in ast.walk(tree):
        if not isinstance(node, ast.Call):
            continue
        f = node.func
        name = f.attr if isinstance(f, ast.Attribute) else (f.id if isinstance(f, ast.Name) else "")
        owner = f.value.id if isinstance(f, ast.Attribute) and isinstance(f.value, ast.Name) else ""
        risky = (
            (name in ("load", "loads") and owner in _LOADERS)
            or (
                name == "load"
                and owner in ("np", "numpy")
                and any(
                    k.arg == "allow_pickle" and not (isinstance(k.value, ast.Constant) and k.value.value is False)
                    for k in node.keywords
                )
            )
            or name in ("read_pickle", "load_from_zip_file", "Unpickler")
            or (owner == "shelve" and name == "open")
        )
        if risky:
            yield enclosing(node), node.lineno, f"{owner}.{name}" if owner else name


def test_only_trained_policy_loads_pickles():
    # load_model is the one unpickler: trained_policy calls it for shipped models or the path it is
    # given, and the training run for the one file named by TrainConfig.init (``--init PATH``)
    allowed = {("baselines/policies/trained.py", "load_model")}
    found, seen = [], set()
    for pkg in ("consensus_env", "baselines"):
        for path in sorted((REPO / pkg).rglob("*.py")):
            rel = path.relative_to(REPO).as_posix()
            for func, line, call in _pickle_loads(ast.parse(path.read_text(), rel)):
                seen.add((rel, func))
                if (rel, func) not in allowed:
                    found.append(f"{rel}:{line} {call} in {func}()")
    assert seen >= allowed, f"the scanner no longer sees the allowed loaders {sorted(allowed - seen)}"
    assert not found, "pickles loaded outside baselines.policies.trained.load_model:\n" + "\n".join(found)


def test_evaluate_passes_the_model_path_through(monkeypatch, user_model):
    """``consensus-env evaluate --model PATH`` goes through trained_policy with that path."""
    from baselines.experiments import evaluate
    from baselines.policies import trained

    seen = []
    real = trained.trained_policy

    def spy(*args, **kwargs):
        seen.append((args, kwargs))
        return real(*args, **kwargs)

    monkeypatch.setattr(trained, "trained_policy", spy)
    import gymnasium as gym

    env = gym.make(GYM_ID, engage_time=0.0, duration=0.5)
    policy = evaluate.make_operator("trained", env, alpha=0.05, controller="dynamic", model=str(user_model))
    env.close()
    assert seen, "make_operator did not call baselines.policies.trained.trained_policy"
    args, kwargs = seen[-1]
    assert str(user_model) in [str(a) for a in args] + [str(v) for v in kwargs.values()]
    assert Path(policy.path).resolve() == user_model.resolve()
