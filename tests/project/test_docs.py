"""The documentation: the site builds in strict mode, every relative link resolves, the README
keeps the two commands CI depends on, and the environments page carries the env's docstring.

``python tests/project/test_docs.py`` rewrites the generated part of ``docs/environments.md`` from
:data:`consensus_env.envs.parallel.ENV_DOC` (the docstring of both operator envs).
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
DOCS = ROOT / "docs"
ENV_PAGE = DOCS / "environments.md"
BEGIN = "<!-- BEGIN generated from consensus_env.envs.parallel.ENV_DOC by `python tests/project/test_docs.py`; do not edit -->"
END = "<!-- END generated -->"

#: The README's two commands, character for character (CI and the checks run them).
COMMANDS = (
    "python3 -m venv .venv && . .venv/bin/activate && pip install torch==2.13.0 && pip install -e '.[all]' "
    "&& consensus-env benchmark --out benchmark_out",
    "python3 -m venv .venv && . .venv/bin/activate && pip install torch==2.13.0 && pip install -e '.[all]' "
    "&& python -m pytest",
)

_ROLE = re.compile(r":(?:class|func|meth|data|mod|attr|obj|exc):`(~?)([^`]+)`")
_FENCE = re.compile(r"^(```|~~~).*?^\1", re.M | re.S)
_CODE = re.compile(r"(`+)(?:(?!\1).)+?\1", re.S)
_LINK = re.compile(r"!?\[[^\]]*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")
_SCHEME = re.compile(r"^[a-zA-Z][a-zA-Z0-9+.-]*:")


def environments_block() -> str:
    """The env docstring as Markdown: dedented, Sphinx roles turned into code spans."""
    from consensus_env.envs.parallel import ENV_DOC

    text = textwrap.dedent(ENV_DOC).strip("\n")
    text = _ROLE.sub(lambda m: "`" + (m.group(2).rsplit(".", 1)[-1] if m.group(1) else m.group(2)) + "`", text)
    return f"{BEGIN}\n\n{text}\n\n{END}"


def _generated_part(page: str) -> str:
    start, end = page.find(BEGIN), page.find(END)
    assert start >= 0 and end > start, f"{ENV_PAGE} lost its generated block ({BEGIN!r} ... {END!r})"
    return page[start : end + len(END)]


def write_environments_page() -> None:
    page = ENV_PAGE.read_text(encoding="utf-8")
    ENV_PAGE.write_text(page.replace(_generated_part(page), environments_block()), encoding="utf-8")


def _markdown_files() -> list[Path]:
    return [ROOT / "README.md", *sorted(DOCS.glob("*.md"))]


def _relative_links(markdown: str) -> list[str]:
    """Targets of the Markdown links and images outside code that name a file by a relative path."""
    text = _CODE.sub("", _FENCE.sub("", markdown))
    links = []
    for target in _LINK.findall(text):
        if target.startswith("#") or _SCHEME.match(target) or target.startswith("//"):
            continue
        links.append(target)
    return links


#: The pages whose repository paths in code spans are checked too (the README and the pages this
#: test's owner writes; the other pages' paths are their authors').
PATH_CHECKED = (
    "README.md",
    "index.md",
    "environments.md",
    "reproduce.md",
    "benchmark.md",
    "training.md",
    "speed.md",
    "guarantees.md",
    "api.md",
)
_REPO_PATH = re.compile(r"`((?:consensus_env|baselines|tests|docs|examples)/[\w./-]+\.(?:py|md|png|zip))`")


@pytest.mark.parametrize("path", _markdown_files(), ids=lambda p: str(p.relative_to(ROOT)))
def test_relative_links_point_at_existing_files(path):
    missing = []
    for target in _relative_links(path.read_text(encoding="utf-8")):
        file = target.split("#", 1)[0].split("?", 1)[0]
        if not (path.parent / file).exists():
            missing.append(target)
    assert not missing, f"{path.relative_to(ROOT)} links to missing files: {missing}"


@pytest.mark.parametrize("name", PATH_CHECKED)
def test_repository_paths_named_in_the_pages_exist(name):
    path = ROOT / name if name == "README.md" else DOCS / name
    named = set(_REPO_PATH.findall(path.read_text(encoding="utf-8")))
    missing = sorted(p for p in named if not (ROOT / p).exists())
    assert not missing, f"{name} names files that do not exist: {missing}"


def test_link_checker_sees_links_and_skips_code():
    sample = "[a](x.md) ![b](img/y.png) [c](https://e.org) [d](#top) `[e](no.md)`\n```\n[f](no.md)\n```\n[g](z.md#s)\n"
    assert _relative_links(sample) == ["x.md", "img/y.png", "z.md#s"]


def test_readme_keeps_the_two_commands():
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    for command in COMMANDS:
        assert f"\n{command}\n" in readme, f"README.md must keep this command line verbatim: {command}"
    assert "torch==2.13.0" in (ROOT / ".ci" / "run").read_text(encoding="utf-8")


def test_nav_lists_every_page_and_only_existing_ones():
    yaml = pytest.importorskip("yaml", reason="PyYAML (a dependency of mkdocs) is not installed")
    config = yaml.safe_load((ROOT / "mkdocs.yml").read_text(encoding="utf-8"))

    def pages(nav):
        for item in nav:
            value = next(iter(item.values())) if isinstance(item, dict) else item
            if isinstance(value, list):
                yield from pages(value)
            else:
                yield value

    listed = list(pages(config["nav"]))
    assert all((DOCS / p).is_file() for p in listed), [p for p in listed if not (DOCS / p).is_file()]
    unlisted = sorted({p.name for p in DOCS.glob("*.md")} - set(listed))
    assert not unlisted, f"add these pages to the nav of mkdocs.yml: {unlisted}"
    assert len(listed) == len(set(listed)), "a page is in the nav twice"


def test_environments_page_carries_the_env_docstring():
    page = ENV_PAGE.read_text(encoding="utf-8")
    assert _generated_part(page) == environments_block(), (
        "docs/environments.md is out of date with consensus_env.envs.parallel.ENV_DOC: "
        "run `python tests/project/test_docs.py` to regenerate it"
    )


def test_site_builds_in_strict_mode(tmp_path):
    for module in ("mkdocs", "material", "mkdocstrings", "mkdocstrings_handlers.python"):
        pytest.importorskip(module, reason=f"{module} is not installed (the 'docs' extra: pip install -e '.[docs]')")
    site = tmp_path / "site"
    env = {**os.environ, "NO_MKDOCS_2_WARNING": "1"}
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "mkdocs",
            "build",
            "--strict",
            "--quiet",
            "-f",
            str(ROOT / "mkdocs.yml"),
            "-d",
            str(site),
        ],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, f"mkdocs build --strict failed:\n{proc.stdout}\n{proc.stderr}"
    assert (site / "index.html").is_file()
    api = (site / "api" / "index.html").read_text(encoding="utf-8")
    for name in ("predicted_consensus", "ClosedLoop", "Scenario", "OperatorVectorEnv", "evaluate"):
        assert name in api, f"the API page lost {name}"
    assert "Failure price" in (site / "environments" / "index.html").read_text(encoding="utf-8")


if __name__ == "__main__":
    write_environments_page()
    print(f"wrote the generated block of {ENV_PAGE.relative_to(ROOT)}")
