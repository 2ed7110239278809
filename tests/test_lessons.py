"""The lessons: each one parses into notebook cells, runs cell by cell in quick mode with all its own
checks passing (its verdict line) and its figures written, and the fast ones print the same numbers
twice.

Time: the lessons add about 3 minutes of CPU to the suite (each alone on one core, one BLAS thread:
lessons 1, 2, 4, 6 about 1–2 s each, 3 about 7 s, 11 about 9 s, 5 and 7 about 12 s, 9 about 20 s,
10 about 33 s, 8 about 80 s; the second run of the four fast lessons about 6 s). In one full-suite run
on the README's machine, with two training runs on its two cores, these tests took 256 s of the
suite's 387 s, lesson 8 alone 117 s.

A lesson is a plain script in the "percent" format that Jupyter (jupytext) and VS Code read as a
notebook: ``# %%`` starts a code cell, ``# %% [markdown]`` a markdown cell whose lines are comments.
The cells are parsed here without nbformat or jupytext, and run one after another in one namespace,
as a notebook kernel would.
"""

import ast
import re
import sys
from pathlib import Path

import pytest

LESSON_DIR = Path(__file__).parent.parent / "lessons"
LESSONS = sorted(LESSON_DIR.glob("[0-9][0-9]_*.py"))
IDS = [p.stem for p in LESSONS]
FAST = ["01_backprop_by_hand", "02_gradient_checking", "04_exploration_noise", "06_deterministic_policy_gradient"]
VERDICT = re.compile(r"^VERDICT: Lesson (\d+): all (\d+) checks passed\.$", re.M)


def cells(path: Path) -> list[tuple[str, str]]:
    """[(kind, source)] with kind "markdown" or "code", split at the ``# %%`` markers."""
    found, kind, lines = [], None, []
    for line in path.read_text().splitlines():
        if line.startswith("# %%"):
            if kind is not None:
                found.append((kind, "\n".join(lines)))
            kind, lines = ("markdown" if "[markdown]" in line else "code"), []
        elif kind is not None:
            lines.append(line)
        elif line.strip():
            raise AssertionError(f"{path.name}: text before the first '# %%' cell marker: {line!r}")
    if kind is not None:
        found.append((kind, "\n".join(lines)))
    return found


def run_cell_by_cell(path: Path, out_dir: Path, monkeypatch) -> None:
    """Execute a lesson's code cells in order in one namespace, in quick mode, figures to out_dir."""
    monkeypatch.setenv("TINYRL_LESSON_OUT", str(out_dir))
    monkeypatch.delenv("TINYRL_LESSON_FULL", raising=False)
    monkeypatch.setattr(sys, "argv", [str(path)])
    monkeypatch.syspath_prepend(str(LESSON_DIR))
    sys.modules.pop("lessonkit", None)            # re-read TINYRL_LESSON_OUT
    namespace = {"__name__": "__main__"}
    try:
        for i, (kind, source) in enumerate(cells(path)):
            if kind == "code":
                exec(compile(source, f"{path.name} (cell {i})", "exec"), namespace)
    finally:                                      # lessonkit pinned BLAS to one thread: give the suite its own
        if "lessonkit" in sys.modules:
            sys.modules["lessonkit"].BLAS_LIMIT.restore_original_limits()


@pytest.mark.parametrize("path", LESSONS, ids=IDS)
def test_lesson_is_notebook_cells(path):
    parsed = cells(path)
    number = int(path.name[:2])
    assert parsed[0][0] == "markdown" and parsed[0][1].startswith(f"# # Lesson {number} — "), \
        "the first cell is a markdown title '# # Lesson N — ...'"
    assert f"python lessons/{path.name}" in parsed[0][1], "the title cell says how to run the lesson"
    for kind, source in parsed:
        if kind == "markdown":
            assert all(not line or line.startswith("#") for line in source.splitlines()), \
                f"a markdown cell holds code:\n{source}"
        else:
            ast.parse(source)                      # every code cell is valid Python on its own
    code = [s for k, s in parsed if k == "code"]
    markdown = [s for k, s in parsed if k == "markdown"]
    assert len(code) >= 4 and len(markdown) >= 4
    assert sum("## Exercise" in s for s in markdown) == 1, "one exercise per lesson"
    assert any("try_exercise(" in s for s in code), "the exercise is run through its checker"
    assert "checks.verdict()" in code[-1], "the last cell gives the verdict"


@pytest.mark.parametrize("path", LESSONS, ids=IDS)
def test_lesson_runs_and_its_checks_pass(path, tmp_path, capsys, monkeypatch):
    run_cell_by_cell(path, tmp_path, monkeypatch)
    out = capsys.readouterr().out
    verdict = VERDICT.search(out)
    assert verdict and int(verdict.group(1)) == int(path.name[:2]), out[-2000:]
    assert int(verdict.group(2)) >= 5, "a lesson checks what it claims"
    assert "✘" not in out
    assert "the checker for" in out and "catches a wrong answer" in out
    figures = sorted(p.name for p in tmp_path.glob(f"{path.name[:2]}_*.png"))
    assert figures, f"{path.name} wrote no figure to the lesson output folder"


@pytest.mark.parametrize("name", FAST)
def test_fast_lessons_print_the_same_numbers_twice(name, tmp_path, capsys, monkeypatch):
    path = LESSON_DIR / f"{name}.py"
    outputs = []
    for run in range(2):
        run_cell_by_cell(path, tmp_path / str(run), monkeypatch)
        outputs.append(capsys.readouterr().out)
    assert outputs[0] == outputs[1]


def test_the_path_is_complete_and_listed():
    assert [int(p.name[:2]) for p in LESSONS] == list(range(1, 12))
    readme = (LESSON_DIR / "README.md").read_text()
    for path in LESSONS:
        assert f"`{path.name}`" in readme, f"lessons/README.md does not list {path.name}"


def test_checks_stop_at_a_false_claim_and_a_weak_checker_is_reported(monkeypatch, capsys):
    monkeypatch.syspath_prepend(str(LESSON_DIR))
    import lessonkit

    checks = lessonkit.Checks("Lesson 0")
    checks("one is one", 1 == 1)
    with pytest.raises(lessonkit.LessonCheckFailed, match="two is one"):
        checks("two is one", 2 == 1, "measured 2")
    accepts_anything = lambda answer: None
    with pytest.raises(lessonkit.LessonCheckFailed, match="catches a wrong answer"):
        lessonkit.try_exercise(checks, "nothing", accepts_anything, lambda: 1, lambda: 2)
    assert "accepted (the checker is too weak!)" in capsys.readouterr().out


def test_quote_reads_the_source_file(monkeypatch, capsys):
    monkeypatch.syspath_prepend(str(LESSON_DIR))
    import lessonkit
    from tinyrl.agents.td3 import TD3

    block = lessonkit.quote_between(TD3.update, "# [10]", "# [11]")
    printed = capsys.readouterr().out
    assert "tinyrl/agents/td3.py, line" in printed
    assert block.lstrip().startswith("# [10]") and "np.minimum(q1_next, q2_next)" in block and "# [11]" not in block


def test_lessons_use_one_blas_thread_whatever_the_environment_says():
    """lessonkit's promise: one BLAS thread, even with OPENBLAS_NUM_THREADS=2 and NumPy imported first."""
    import os
    import subprocess

    env = {**os.environ, "OPENBLAS_NUM_THREADS": "2", "OMP_NUM_THREADS": "2"}
    for first in ("numpy, lessonkit", "lessonkit, numpy"):              # either import order
        code = (f"import {first}\nfrom threadpoolctl import threadpool_info\n"
                "print([lib['num_threads'] for lib in threadpool_info() if lib['user_api'] == 'blas'])")
        out = subprocess.run([sys.executable, "-c", code], cwd=LESSON_DIR, env=env, capture_output=True, text=True,
                             timeout=60)
        assert out.returncode == 0, out.stderr
        assert out.stdout.strip() == "[1]", f"import {first}: {out.stdout}"
