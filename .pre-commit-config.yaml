# The checks .ci/run makes besides the tests, before each commit: `pip install pre-commit && pre-commit install`.
# They use the project's own venv (language: system), so they check with the locked ruff and mypy.
repos:
  - repo: local
    hooks:
      - id: ruff-check
        name: ruff check
        entry: .venv/bin/ruff check
        language: system
        types: [python]
      - id: ruff-format
        name: ruff format --check
        entry: .venv/bin/ruff format --check
        language: system
        types: [python]
      - id: mypy
        name: mypy src/
        entry: .venv/bin/mypy src/simpact
        language: system
        pass_filenames: false
        types: [python]
