import importlib
import os

import pytest

# OPENBLAS_CORETYPE as the machine or the user set it before the tests started (some machines set one):
# tests check that nothing in the suite changes it, not that it is absent.
INHERITED_CORETYPE = os.environ.get("OPENBLAS_CORETYPE")

# One BLAS thread per test process: the suite's numbers don't depend on it and this keeps runs steady.
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

# The notebook and website tests skip without their optional tools (the docs extra, a Chromium), as the
# README's command runs them. CI installs the tools and sets TINYRL_REQUIRE_DOCS_TOOLS=1: then a missing
# tool fails those tests instead of skipping them, so a broken install cannot pass for a skip.
REQUIRE_DOCS_TOOLS = os.environ.get("TINYRL_REQUIRE_DOCS_TOOLS") == "1"


def need_module(name: str):
    """``pytest.importorskip(name)``, or a plain import (an ImportError fails) with TINYRL_REQUIRE_DOCS_TOOLS=1."""
    return importlib.import_module(name) if REQUIRE_DOCS_TOOLS else pytest.importorskip(name)


def skip_unless_required(reason: str) -> None:
    """Skip (the whole module, when called at its top) for ``reason``, or fail with TINYRL_REQUIRE_DOCS_TOOLS=1."""
    if REQUIRE_DOCS_TOOLS:
        pytest.fail(f"{reason} (TINYRL_REQUIRE_DOCS_TOOLS=1: CI installs it)", pytrace=False)
    pytest.skip(reason, allow_module_level=True)


TINY = {"hidden": [8, 8], "start_steps": 100, "batch_size": 16}      # networks small enough for a second


def finished_tiny_run(folder):
    """A finished 400-step TD3 Pendulum run with TINY networks in ``folder`` (evaluations at 200 and 400,
    checkpoints every 200 steps): the earlier run that fixtures build their odd files around."""
    from tinyrl.train import new_run, train

    run = new_run("td3", "Pendulum-v1", folder, agent_overrides=TINY,
                  run_overrides={"steps": 400, "eval_every": 200, "eval_episodes": 1, "checkpoint_every": 200,
                                 "log_every": 100})
    train(run, progress=False)
    return run


def results_script(name: str):
    """results/NAME.py imported as a module (the results folder is no package), for tests of its main()."""
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "results" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module
