# ruff on the files of each commit, with the settings in pyproject.toml that CI checks (.ci/run).
#   pip install -e ".[dev]" && pre-commit install        # once, in your clone
#   pre-commit run --all-files                           # the whole repository, as CI does
# A local hook: pre-commit installs the pinned ruff from PyPI (keep the pin equal to .ci/run's).
repos:
  - repo: local
    hooks:
      - id: ruff
        name: ruff check
        entry: ruff check --force-exclude
        language: python
        additional_dependencies: ["ruff==0.17.7"]
        types_or: [python, pyi]
        require_serial: true
