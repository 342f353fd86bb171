"""The layout of baselines/: each sub-package imports only the layers below it (no cycle), no
module imports another's private names, reproduce never imports baselines, and the documented
import paths re-export the very objects of their new homes."""

from __future__ import annotations

import ast
import importlib
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
#: What each part of baselines may import from baselines (policies <- experiments <- training).
ALLOWED = {
    "arguments": set(),
    "policies": {"arguments", "policies"},
    "experiments": {"arguments", "policies", "experiments"},
    "training": {"arguments", "policies", "experiments", "training"},
}
REEXPORTS = {"sb3", "evaluate", "benchmark", "optimal", "scripted", "backends"}


def _imports(path: Path):
    """(module imported, names) of every import in ``path``, relative imports resolved."""
    rel = path.relative_to(REPO).with_suffix("")
    package = list(rel.parts[:-1])
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield alias.name, []
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[: len(package) - node.level + 1]
                module = ".".join(base + ([node.module] if node.module else []))
            else:
                module = node.module or ""
            yield module, [a.name for a in node.names]


def _part(module: str) -> str | None:
    parts = module.split(".")
    return parts[1] if parts[0] == "baselines" and len(parts) > 1 else None


def test_each_layer_imports_only_the_layers_below():
    bad = []
    for path in sorted((REPO / "baselines").rglob("*.py")):
        rel = path.relative_to(REPO / "baselines")
        own = rel.parts[0] if len(rel.parts) > 1 else rel.stem
        if own in REEXPORTS or own == "__init__":
            continue
        for module, _ in _imports(path):
            part = _part(module)
            if part is not None and part not in ALLOWED[own]:
                bad.append(f"{rel}: imports {module}")
    assert not bad, "\n".join(bad)


def test_no_private_names_cross_modules():
    paths = [
        *sorted((REPO / "baselines").rglob("*.py")),
        REPO / "consensus_env" / "apps" / "reproduce.py",
        REPO / "consensus_env" / "backends.py",
    ]
    bad = []
    for path in paths:
        for module, names in _imports(path):
            if module.startswith(("baselines", "consensus_env")):
                bad += [
                    f"{path.relative_to(REPO)}: from {module} import {n}"
                    for n in names
                    if n.startswith("_") and not n.startswith("__")
                ]
    assert not bad, "\n".join(bad)


def test_reproduce_and_backends_do_not_import_baselines():
    for name in ("apps/reproduce.py", "backends.py"):
        mods = [m for m, _ in _imports(REPO / "consensus_env" / name)]
        assert not [m for m in mods if m.startswith("baselines")], (name, mods)


@pytest.mark.parametrize(
    "old, new, names",
    [
        ("baselines.evaluate", "baselines.experiments.evaluate", ["evaluate", "run_episodes", "format_summary", "run"]),
        ("baselines.benchmark", "baselines.experiments.benchmark", ["benchmark", "grid", "run_cell", "ROW_COLUMNS"]),
        ("baselines.optimal", "baselines.experiments.optimal", ["optimise", "phase_returns", "OpenLoopPolicy"]),
        ("baselines.scripted", "baselines.policies.scripted", ["PDPolicy", "ZeroPolicy", "make_policy", "SCRIPTED"]),
        ("baselines.backends", "consensus_env.backends", ["run_tasks", "check_options", "BACKENDS"]),
    ],
)
def test_documented_paths_re_export_the_new_homes(old, new, names):
    a, b = importlib.import_module(old), importlib.import_module(new)
    for n in names:
        assert getattr(a, n) is getattr(b, n), n


def test_sb3_re_exports():
    pytest.importorskip("stable_baselines3")
    from baselines import sb3
    from baselines.experiments.evaluate import evaluate
    from baselines.policies import trained
    from baselines.training import adapters, config, run

    assert sb3.evaluate is evaluate and sb3.trained_policy is trained.trained_policy
    assert sb3.shipped_models is trained.shipped_models and sb3.TrainConfig is config.TrainConfig
    assert sb3.train is run.train and sb3.train_shared is run.train_shared
    assert sb3.make_vec_env is adapters.make_vec_env


def test_cli_points_at_the_new_modules():
    from consensus_env.cli import SUBCOMMANDS

    assert SUBCOMMANDS["evaluate"][0] == "baselines.experiments.evaluate"
    assert SUBCOMMANDS["benchmark"][0] == "baselines.experiments.benchmark"
    assert SUBCOMMANDS["optimal"][0] == "baselines.experiments.optimal"
    assert SUBCOMMANDS["train"][0] == "baselines.training.cli"


def test_models_ship_inside_the_package():
    """Every file under baselines/models/ is package data (a wheel carries it)."""
    import tomllib

    from baselines.policies.trained import FIXED_TARGET_DIR, MODELS_DIR

    assert MODELS_DIR == REPO / "baselines" / "models" and FIXED_TARGET_DIR.parent == MODELS_DIR
    assert sorted(MODELS_DIR.glob("*.json")) and sorted(FIXED_TARGET_DIR.glob("*.zip"))
    patterns = tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"]["package-data"]["baselines"]
    root = REPO / "baselines"
    files = [p for p in MODELS_DIR.rglob("*") if p.is_file() and "__pycache__" not in p.parts]
    missing = [str(p.relative_to(root)) for p in files if not any(p.relative_to(root).match(pat) for pat in patterns)]
    assert not missing, f"not package data in pyproject.toml: {missing}"


def test_the_command_line_parser_imports_neither_torch_nor_sb3():
    """Building every subcommand's options stays light: torch and SB3 load only when a run does."""
    import subprocess
    import sys

    from consensus_env.cli import SUBCOMMANDS

    code = (
        "import sys; from consensus_env.cli import build_parser; parser = build_parser(); "
        "subs = next(a for a in parser._actions if a.dest == 'command').choices; "
        "[p.format_help() for p in subs.values()]; "  # every subcommand's module and options, loaded
        "print(len(subs), sorted(m for m in ('torch', 'stable_baselines3', 'baselines.training.cli') if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=REPO)
    assert out.stdout.strip() == f"{len(SUBCOMMANDS)} ['baselines.training.cli']", out.stdout + out.stderr


@pytest.mark.parametrize(
    "module, parts",
    [
        ("baselines.experiments.evaluate", ["statistics", "rollouts", "operator_choice"]),
        ("baselines.experiments.benchmark", ["cells", "tables", "figures", "benchmark_config"]),
        ("baselines.experiments.attack", ["attack_search", "attack_config"]),
        ("baselines.experiments.delay_margin", ["delay_margin_config"]),
    ],
)
def test_a_split_module_re_exports_its_parts(module, parts):
    """evaluate, benchmark and attack were split into parts; every public name of a part is still
    importable from the module it left, as the very same object."""
    old = importlib.import_module(module)
    for part in parts:
        new = importlib.import_module(f"baselines.experiments.{part}")
        assert new.__all__, part
        missing = [n for n in new.__all__ if getattr(old, n, None) is not getattr(new, n)]
        assert not missing, f"{module} does not re-export {missing} of {part}"
        defined = [n for n in new.__all__ if getattr(getattr(new, n), "__module__", new.__name__) != new.__name__]
        assert not [n for n in defined if callable(getattr(new, n))], f"{part} re-exports {defined} from elsewhere"


def test_no_module_is_over_700_lines():
    """Every Python file of the repository (library, baselines, examples, tests): a module with
    one job is easier to change; split by job."""
    files = [p for d in ("consensus_env", "baselines", "examples", "tests") for p in sorted((REPO / d).rglob("*.py"))]
    assert len(files) > 100
    long = {
        str(p.relative_to(REPO)): n
        for p in files
        if "__pycache__" not in p.parts and (n := len(p.read_text(encoding="utf-8").splitlines())) > 700
    }
    assert not long, long
