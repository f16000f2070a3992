# pre-commit hooks: the same checks as .ci/run, with the ruff and mypy pinned in setup.cfg's test
# extras (install them with `pip install -e '.[test]'`, then `pre-commit install`).
repos:
  - repo: local
    hooks:
      - id: ruff-check
        name: ruff check
        entry: ruff check --force-exclude
        language: system
        types_or: [python, pyi]
      - id: ruff-format
        name: ruff format --check
        entry: ruff format --check --force-exclude
        language: system
        types_or: [python, pyi]
      - id: mypy
        name: mypy vnla_tools
        entry: mypy vnla_tools
        language: system
        pass_filenames: false
        types: [python]
