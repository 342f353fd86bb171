"""Project habits: the tree is linted, formatted and type-checked; the package's sources and docs
cite no issue numbers and no design files kept outside the repository; the version has one source.

Each check comes with a test that it fails on a synthetic violation, so a check that silently
stopped looking would be noticed."""

import importlib.metadata
import importlib.util
import re
import subprocess
import sys
from pathlib import Path

import pytest

import consensus_env

ROOT = Path(__file__).resolve().parents[2]


def _needs(module: str) -> None:
    if importlib.util.find_spec(module) is None:
        pytest.skip(f"{module} is not installed (the 'dev' extra: pip install -e '.[dev]')")


def _run(*args: str, cwd: Path = ROOT, stdin: str | None = None, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", *args], cwd=cwd, input=stdin, capture_output=True, text=True, timeout=timeout
    )


def _report(proc: subprocess.CompletedProcess) -> str:
    return f"exit {proc.returncode}\n{proc.stdout}\n{proc.stderr}"


# --- ruff ----------------------------------------------------------------------------------------------
@pytest.mark.parametrize("command", [("check", "."), ("format", "--check", ".")], ids=["check", "format"])
def test_ruff_is_clean(command):
    _needs("ruff")
    proc = _run("ruff", *command)
    assert proc.returncode == 0, _report(proc)


@pytest.mark.parametrize(
    "command, source",
    [(("check",), "import os\n"), (("format", "--check"), "x=1\n")],
    ids=["check", "format"],
)
def test_ruff_fails_on_a_violation(command, source):
    _needs("ruff")
    proc = _run("ruff", *command, "--isolated", "--stdin-filename", "synthetic.py", "-", stdin=source)
    assert proc.returncode == 1, _report(proc)


# --- mypy ----------------------------------------------------------------------------------------------
def test_mypy_is_clean():
    """``mypy`` from the repository root, with its configuration (pyproject.toml); about 30 s with an
    empty cache, a second or so with the ``.mypy_cache`` of an earlier run."""
    _needs("mypy")
    proc = _run("mypy", timeout=300)
    assert proc.returncode == 0, _report(proc)


def test_mypy_fails_on_a_violation(tmp_path):
    _needs("mypy")
    source = "class A:\n    def __init__(self) -> None:\n        self.x: int | None = None\n\n\nA().x + 1\n"
    proc = _run("mypy", "--config-file=", f"--cache-dir={tmp_path / 'cache'}", "-c", source, cwd=tmp_path)
    assert proc.returncode == 1 and "[operator]" in proc.stdout, _report(proc)


# --- citations -----------------------------------------------------------------------------------------
#: "issue #12", "Issue 12", "issues #3": an issue tracker is not part of the repository.
ISSUE = re.compile(r"\bissues?\s*(?:#\s*)?\d+", re.IGNORECASE)
#: Design notes kept outside the repository.
DESIGN_FILES = re.compile(r"\b(?:DESIGN|ANCHORS)\.md\b")
#: Source and documentation files (the package's data files, e.g. baselines/models/*.zip, are not).
TEXT_SUFFIXES = {".py", ".pyi", ".md", ".rst", ".txt", ".toml", ".cfg", ".ini", ".yaml", ".yml", ".json"}


def citations(text: str) -> list[tuple[int, str]]:
    """The issue numbers and outside design files ``text`` cites, each with its line number."""
    found = [(m.start(), m.group(0)) for pattern in (ISSUE, DESIGN_FILES) for m in pattern.finditer(text)]
    return [(text.count("\n", 0, start) + 1, cited) for start, cited in sorted(found)]


def _text_files() -> list[Path]:
    files = []
    for folder in ("consensus_env", "baselines", "tests", "docs", "examples"):
        for path in sorted((ROOT / folder).rglob("*")):
            if path.is_file() and path.suffix in TEXT_SUFFIXES and "__pycache__" not in path.parts:
                files.append(path)
    files += [ROOT / name for name in ("README.md", "CHANGELOG.md", "mkdocs.yml", "pyproject.toml")]
    # this file quotes what it looks for
    return [p for p in files if p != Path(__file__).resolve()]


def test_sources_cite_no_issue_numbers_or_outside_design_files():
    files = _text_files()
    assert any(p.name == "__init__.py" for p in files) and any(p.parts[-2] == "baselines" for p in files)
    found = []
    for path in files:
        found += [f"{path.relative_to(ROOT)}:{n}: {c!r}" for n, c in citations(path.read_text(encoding="utf-8"))]
    assert not found, "cite the paper, a docs/ page or the code itself instead:\n" + "\n".join(found)


@pytest.mark.parametrize(
    "text",
    [
        "fixed in issue #12",
        "see Issue 7",
        "as issues #3 and #4 asked",
        "the limits of ANCHORS.md",
        "Symbols follow the paper and ``DESIGN.md``:",
        "a fix for the issue\n# 12 of the tracker",
    ],
)
def test_a_citation_is_found(text):
    assert citations(text)


def test_a_citation_is_found_on_its_line():
    assert citations("line one\nline two, see issue #5\nDESIGN.md") == [(2, "issue #5"), (3, "DESIGN.md")]


@pytest.mark.parametrize(
    "text",
    [
        "the paper's Sec. V-B, eq. 14",
        "colour #1f77b4",
        "tissue 3 of the atlas",
        "docs/failures.md and README.md",
        "an issue of timing, not of numbers",
    ],
)
def test_no_citation_is_found(text):
    assert citations(text) == []


# --- the version ---------------------------------------------------------------------------------------
def _pyproject() -> dict:
    try:
        import tomllib
    except ModuleNotFoundError:  # Python 3.10
        tomllib = pytest.importorskip("tomli", reason="reading pyproject.toml needs tomllib (3.11) or tomli")
    return tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))


def version_problems(pyproject: dict, installed: str, module: str) -> list[str]:
    """Why the version would not have one source: ``consensus_env.__version__``, which pyproject.toml
    reads (a dynamic version) and the installed metadata repeats."""
    problems = []
    project = pyproject.get("project", {})
    if "version" in project:
        problems.append(f"pyproject.toml [project] sets version = {project['version']!r}")
    if "version" not in project.get("dynamic", []):
        problems.append("pyproject.toml [project] does not declare the version dynamic")
    attr = pyproject.get("tool", {}).get("setuptools", {}).get("dynamic", {}).get("version", {}).get("attr")
    if attr != "consensus_env.__version__":
        problems.append(f"[tool.setuptools.dynamic] version reads {attr!r}, not consensus_env.__version__")
    if installed != module:
        problems.append(f"installed metadata says {installed!r}, consensus_env.__version__ {module!r} (reinstall)")
    return problems


def test_the_version_has_one_source():
    try:
        installed = importlib.metadata.version("consensus_env")
    except importlib.metadata.PackageNotFoundError:
        pytest.skip("consensus_env is not installed (pip install -e .): no metadata to compare")
    assert version_problems(_pyproject(), installed, consensus_env.__version__) == []


def test_a_second_version_source_is_found():
    good = _pyproject()
    v = consensus_env.__version__
    assert version_problems(good, v, v) == []
    static = {**good, "project": {**good["project"], "version": v, "dynamic": []}}
    assert len(version_problems(static, v, v)) == 2
    other_attr = {**good, "tool": {"setuptools": {"dynamic": {"version": {"attr": "consensus_env.VERSION"}}}}}
    assert len(version_problems(other_attr, v, v)) == 1
    assert len(version_problems(good, "0.0.1", v)) == 1
