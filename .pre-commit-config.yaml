# pre-commit (https://pre-commit.com): `pip install -e ".[dev]" && pre-commit install`.
# The same checks run in the tests (tests/test_habits.py), so CI enforces them too.
repos:
  - repo: https://github.com/astral-sh/ruff-pre-commit
    rev: v0.17.7
    hooks:
      - id: ruff-check
        args: [--fix]
      - id: ruff-format
  - repo: local
    hooks:
      - id: mypy
        name: mypy (consensus_env)
        entry: mypy
        language: system
        pass_filenames: false
        files: ^consensus_env/
  - repo: https://github.com/pre-commit/pre-commit-hooks
    rev: v5.0.0
    hooks:
      - id: end-of-file-fixer
      - id: trailing-whitespace
      - id: check-added-large-files
        args: [--maxkb=2048]
