# pre-commit install: ruff (lint and format) and mypy on each commit. The hooks run the
# pinned versions in .venv-lint (bash dev/test.sh makes it from dev/lint.txt), so they need no network and match CI.
repos:
  - repo: local
    hooks:
      - id: ruff
        name: ruff check
        entry: .venv-lint/bin/python -m ruff check --fix
        language: system
        types: [python]
      - id: ruff-format
        name: ruff format
        entry: .venv-lint/bin/python -m ruff format
        language: system
        types: [python]
      - id: mypy
        name: mypy
        entry: .venv-lint/bin/python -m mypy
        language: system
        types: [python]
        pass_filenames: false
