"""The lessons: each one parses into notebook cells, runs cell by cell in quick mode with the reference
solutions (``TINYRL_LESSON_SOLUTIONS=1``) and all its own checks passing (its verdict line) and its
figures written; the fast ones also run as a learner first gets them (the exercise a stub: "not
attempted yet" in the verdict, every other check still run) and print the same numbers twice; each
exercise cell runs on its own after the lesson's first cell; every question has its answer.

Time: this file took 113 s of CPU (251 s of wall time, 57 tests) on 2026-12-18 on the README's Intel
Xeon, with two trainings sharing its two cores: lesson 8 alone 92 s of wall time, lesson 10 41 s,
lessons 5, 7 and 9 21–26 s each, the rest under 11 s; the learner runs, the exercise cells on their own
and the second runs of the fast lessons a few seconds together.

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
NOT_ATTEMPTED = re.compile(r"^VERDICT: Lesson (\d+): all (\d+) checks passed; the exercises? (?:was|were) not "
                           r"attempted yet: write (\w+(?:(?:, | and )\w+)*) in the exercise cells?", re.M)
SOLUTIONS = LESSON_DIR / "solutions"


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


def run_cell_by_cell(path: Path, out_dir: Path, monkeypatch, solutions: bool = True, only=None) -> dict:
    """Execute a lesson's code cells in order in one namespace, in quick mode, figures to out_dir; with the
    reference solutions, or as the learner gets it (solutions=False). ``only``: the indices of the code
    cells to run (all by default). -> the namespace the cells ran in."""
    monkeypatch.setenv("TINYRL_LESSON_OUT", str(out_dir))
    monkeypatch.delenv("TINYRL_LESSON_FULL", raising=False)
    monkeypatch.delenv("TINYRL_LESSON_ANSWERS", raising=False)
    if solutions:
        monkeypatch.setenv("TINYRL_LESSON_SOLUTIONS", "1")
    else:
        monkeypatch.delenv("TINYRL_LESSON_SOLUTIONS", raising=False)
    monkeypatch.setattr(sys, "argv", [str(path)])
    monkeypatch.syspath_prepend(str(LESSON_DIR))
    sys.modules.pop("lessonkit", None)            # re-read TINYRL_LESSON_OUT and the flags
    namespace = {"__name__": "__main__"}
    code = [(i, source) for i, (kind, source) in enumerate(cells(path)) if kind == "code"]
    try:
        for k, (i, source) in enumerate(code):
            if only is None or k in only:
                exec(compile(source, f"{path.name} (cell {i})", "exec"), namespace)
    finally:                                      # lessonkit pinned BLAS to one thread: give the suite its own
        if "lessonkit" in sys.modules:
            sys.modules["lessonkit"].BLAS_LIMIT.restore_original_limits()
    return namespace


def exercise_cells(path: Path) -> list[int]:
    """Indices (among the code cells) of the exercise's cells: the code after '## Exercise', less the verdict."""
    index, found, inside = -1, [], False
    for kind, source in cells(path):
        if kind == "markdown":
            inside = inside or "## Exercise" in source
        else:
            index += 1
            if inside and "checks.verdict()" not in source:
                found.append(index)
    return found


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
    assert sum("## Exercise" in s for s in markdown) == 1, "one exercise section per lesson, at its end"
    assert any("try_exercise(" in s for s in code), "the exercise is run through its checker"
    assert "checks.verdict()" in code[-1], "the last cell gives the verdict"


@pytest.mark.parametrize("path", LESSONS, ids=IDS)
def test_the_exercise_ships_as_a_stub_and_its_solution_lives_apart(path):
    """Each of the learner's functions (lesson 4 has two) is a stub that says what to write; the reference of
    the same name is in lessons/solutions/NN_name.py; every question's answer is there too, and every answer
    has its question."""
    number = int(path.name[:2])
    source = path.read_text()
    stubs = list(re.finditer(rf"@exercise\({number}\)[^\n]*\ndef (\w+)\(", source))
    assert stubs, f"{path.name}: no function decorated with @exercise({number})"
    solution = SOLUTIONS / path.name
    assert solution.exists(), f"no reference solutions file lessons/solutions/{path.name}"
    namespace = {}
    exec(compile(solution.read_text(), str(solution), "exec"), namespace)
    for stub in stubs:
        body = source[stub.end():].split("\n\n\n")[0]
        assert 'raise NotImplementedError(\n        "write ' in body or 'raise NotImplementedError("write ' in body, \
            f"{stub.group(1)}: the stub raises NotImplementedError('write …: what to compute, shapes, the formula')"
        assert "return" not in body.split("raise NotImplementedError")[0].split('"""')[-1], \
            f"{stub.group(1)}: the stub computes nothing"
        assert callable(namespace.get(stub.group(1))), f"{solution.name} does not define {stub.group(1)}"
    asked = set(re.findall(rf'reveal\({number}, "([^"]+)"\)', source))
    assert asked, f"{path.name} asks no question"
    assert asked == set(namespace["ANSWERS"]), "each question has an answer, and each answer a question"
    for key in asked:
        assert re.search(rf"\*\*Question \({re.escape(key)}\)\.\*\*", source), f"no 'Question ({key}).' cell"


@pytest.mark.parametrize("path", LESSONS, ids=IDS)
def test_the_exercise_cells_run_on_their_own(path, tmp_path, capsys, monkeypatch):
    """Self-contained: the lesson's first cell (imports and setup), then only the exercise's cells."""
    run_cell_by_cell(path, tmp_path, monkeypatch, only={0, *exercise_cells(path)})
    out = capsys.readouterr().out
    assert "your answer: correct" in out and "✘" not in out, out[-2000:]


@pytest.mark.parametrize("path", LESSONS, ids=IDS)
def test_the_exercise_cells_as_the_learner_gets_them(path, tmp_path, capsys, monkeypatch):
    """The stub left as it is, the exercise's cells on their own: "not attempted yet" with what to write, and
    still every other correct formulation accepted and every typical mistake caught."""
    run_cell_by_cell(path, tmp_path, monkeypatch, solutions=False, only={0, *exercise_cells(path)})
    out = capsys.readouterr().out
    assert "your answer: NOT ATTEMPTED YET. write " in out and "✘" not in out, out[-2000:]
    tried = re.findall(r"^  a known-wrong answer \(.*\): (caught|accepted)", out, re.M)
    assert tried and set(tried) == {"caught"}, out[-2000:]


def test_lesson_12s_checker_says_what_each_typical_mistake_is(tmp_path, capsys, monkeypatch):
    """im2col for a stride s: the checker accepts the three correct formulations and names each mistake."""
    import numpy as np

    path = LESSON_DIR / "12_seeing.py"
    namespace = run_cell_by_cell(path, tmp_path, monkeypatch, only={0, *exercise_cells(path)})
    checker, ref = namespace["check_image_to_columns"], namespace["ref"]
    for right in (ref.image_to_columns, ref.image_to_columns_by_offsets, ref.image_to_columns_by_windows,
                  namespace["im2col"]):                                  # tinyrl's own im2col is right too
        assert checker(right) is None, right.__name__
    diagnoses = {ref.image_to_columns_ignoring_the_stride: "have shape (60, 27), expected (18, 27)",
                 ref.image_to_columns_one_window_short: "have shape (8, 27), expected (18, 27)",
                 ref.image_to_columns_channels_first: "the right numbers in the order (c, i, j)",
                 ref.image_to_columns_transposed_patch: "two spatial axes swapped",
                 lambda x, kernel, s: ref.image_to_columns(x, kernel, s).astype(np.float32): "keep x's dtype",
                 lambda x, kernel, s: ref.image_to_columns(x, kernel, s)[::-1]: "row 0 (image 0, output pixel"}
    for wrong, words in diagnoses.items():
        message = checker(wrong)
        assert message is not None and words in message, (wrong.__doc__, message)


@pytest.mark.parametrize("path", LESSONS, ids=IDS)
def test_lesson_runs_and_its_checks_pass(path, tmp_path, capsys, monkeypatch):
    run_cell_by_cell(path, tmp_path, monkeypatch)
    out = capsys.readouterr().out
    verdict = VERDICT.search(out)
    assert verdict and int(verdict.group(1)) == int(path.name[:2]), out[-2000:]
    assert int(verdict.group(2)) >= 5, "a lesson checks what it claims"
    assert "✘" not in out
    assert "the checker for" in out and "catches a wrong answer" in out
    assert "your answer: correct" in out and "NOT ATTEMPTED" not in out
    assert "(the answer to '" in out, "the questions' answers are hidden without --answers"
    figures = sorted(p.name for p in tmp_path.glob(f"{path.name[:2]}_*.png"))
    assert figures, f"{path.name} wrote no figure to the lesson output folder"


@pytest.mark.parametrize("name", FAST)
def test_fast_lessons_as_the_learner_gets_them(name, tmp_path, capsys, monkeypatch):
    """The stub left as it is: the lesson says "not attempted yet" and what to write, runs every other
    check (the checker still catches the wrong answers), and its verdict says the exercise is not done."""
    path = LESSON_DIR / f"{name}.py"
    run_cell_by_cell(path, tmp_path, monkeypatch, solutions=False)
    out = capsys.readouterr().out
    verdict = NOT_ATTEMPTED.search(out)
    assert verdict and int(verdict.group(1)) == int(name[:2]), out[-2000:]
    stubs = re.findall(rf"@exercise\({int(name[:2])}\)[^\n]*\ndef (\w+)\(", path.read_text())
    assert re.split(", | and ", verdict.group(3)) == stubs, "the verdict names every exercise still to write"
    assert "your answer: NOT ATTEMPTED YET. write " in out and "✘" not in out
    assert "catches a wrong answer" in out and "accepts another correct formulation" in out
    assert not VERDICT.search(out)


def test_lesson_4_sigma_checker_catches_each_typical_mistake(tmp_path, capsys, monkeypatch):
    """Lesson 4's adaptive-σ checker (σ ← α σ if d ≤ δ, else σ / α) on the lesson's exercise cells alone, as
    the learner gets them: the stub is "not attempted yet"; each typical mistake of its solutions file is
    caught, saying on which side of δ the case was; every other correct formulation is accepted; and a few
    mistakes that the solutions file does not list are caught too (a list returned, δ doubled, α ignored)."""
    path = LESSON_DIR / "04_exploration_noise.py"
    namespace = run_cell_by_cell(path, tmp_path, monkeypatch, solutions=False, only={0, *exercise_cells(path)})
    out = capsys.readouterr().out
    check, solutions = namespace["check_adapt_sigma"], namespace["reference"](4)
    with pytest.raises(NotImplementedError, match="write adapt_sigma"):
        check(namespace["adapt_sigma"])
    assert "your answer: NOT ATTEMPTED YET. write adapt_sigma(" in out
    mistakes = {"adapt_sigma_inverted": "so σ should grow",           # σ / α when d ≤ δ: wrong from the first step
                "adapt_sigma_grows_both_ways": "so σ should shrink",  # α σ also when d > δ
                "adapt_sigma_against_sigma": "so σ should grow",      # d ≤ σ: d ~ 0.03 is not below σ = 0.01
                "adapt_sigma_additive": "so σ should grow"}           # σ + 0.01 is not 1.01 σ
    for name, words in mistakes.items():
        wrong = getattr(solutions, name)
        message = check(wrong)
        assert message and words in message and "AdaptiveParamNoise.adapt gives" in message, (name, message)
        assert f"a known-wrong answer ({' '.join(wrong.__doc__.split())}): caught: " in out, name
    for name in ("adapt_sigma", "adapt_sigma_as_power", "adapt_sigma_in_logs", "adapt_sigma_numpy",
                 "adapt_sigma_strict"):
        assert check(getattr(solutions, name)) is None, name
    assert "one number" in check(lambda sigma, d, delta, alpha: [sigma * alpha, sigma / alpha])
    assert "should shrink" in check(lambda sigma, d, delta, alpha: sigma * alpha if d <= 2 * delta else sigma / alpha)
    assert "should grow" in check(lambda sigma, d, delta, alpha: sigma * 1.01 if d <= delta else sigma / 1.01)


def test_answers_are_printed_with_the_flag(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("TINYRL_LESSON_ANSWERS", "1")
    path = LESSON_DIR / "06_deterministic_policy_gradient.py"
    monkeypatch.setenv("TINYRL_LESSON_OUT", str(tmp_path))
    monkeypatch.setattr(sys, "argv", [str(path), "--solutions"])
    monkeypatch.syspath_prepend(str(LESSON_DIR))
    sys.modules.pop("lessonkit", None)
    namespace = {"__name__": "__main__"}
    try:
        for i, (kind, source) in enumerate(cells(path)):
            if kind == "code":
                exec(compile(source, f"{path.name} (cell {i})", "exec"), namespace)
    finally:
        sys.modules["lessonkit"].BLAS_LIMIT.restore_original_limits()
    out = capsys.readouterr().out
    assert "Answer (critic untouched):" in out and "(the answer to '" not in out
    assert VERDICT.search(out)


@pytest.mark.parametrize("name", FAST)
def test_fast_lessons_print_the_same_numbers_twice(name, tmp_path, capsys, monkeypatch):
    path = LESSON_DIR / f"{name}.py"
    outputs = []
    for run in range(2):
        run_cell_by_cell(path, tmp_path / str(run), monkeypatch)
        outputs.append(capsys.readouterr().out)
    assert outputs[0] == outputs[1]


def test_the_path_is_complete_and_listed():
    assert [int(p.name[:2]) for p in LESSONS] == list(range(1, 13))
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

    def calls(answer):                            # a checker: run the answer, right when it returns 1
        return None if answer() == 1 else f"got {answer()}"

    def stub():
        raise NotImplementedError("write stub: return 1")

    checks = lessonkit.Checks("Lesson 0")
    assert lessonkit.try_exercise(checks, "one", calls, stub, lambda: 2, also_right=[lambda: 1]).passed is False
    checks.verdict()
    out = capsys.readouterr().out
    assert "your answer: NOT ATTEMPTED YET. write stub: return 1" in out
    assert "the exercise was not attempted yet: write stub in the exercise cell" in out
    with pytest.raises(lessonkit.LessonCheckFailed, match="accepts another correct formulation"):
        lessonkit.try_exercise(checks, "one", calls, lambda: 1, lambda: 2, also_right=[lambda: 3])
    def broken():
        raise KeyError("oops")
    with pytest.raises(lessonkit.LessonCheckFailed, match="raised KeyError"):
        lessonkit.try_exercise(checks, "one", calls, broken, lambda: 2)


TRAINING = ["07_ddpg_on_pendulum", "08_td3_three_tricks", "09_sac_squashed_gaussian", "10_her_fetch_reach"]


def test_seeds_are_one_in_quick_mode_and_three_with_full():
    """lessonkit.SEEDS: (SEED,) in quick mode, three seeds with --full; SEEDS_NOTE says which."""
    import os
    import subprocess

    code = "import lessonkit\nprint(lessonkit.SEEDS)\nprint(lessonkit.SEEDS_NOTE)"
    env = {k: v for k, v in os.environ.items() if not k.startswith("TINYRL_LESSON_")}
    for args, seeds, note in (([], "(0,)", "quick mode: one seed, 0; --full checks seeds 0, 1, 2"),
                              (["--full"], "(0, 1, 2)", "seeds 0, 1, 2"),
                              (["--full", "--seed", "4"], "(4, 5, 6)", "seeds 4, 5, 6")):
        out = subprocess.run([sys.executable, "-c", code, *args], cwd=LESSON_DIR, env=env, capture_output=True,
                             text=True, timeout=60)
        assert out.returncode == 0, out.stderr
        assert out.stdout.splitlines() == [seeds, note], (args, out.stdout)


@pytest.mark.parametrize("name", TRAINING)
def test_training_lessons_check_their_claims_over_the_seeds(name):
    """Each training lesson trains once per seed of SEEDS and names the seeds where it states a claim."""
    source = (LESSON_DIR / f"{name}.py").read_text()
    assert "for seed in SEEDS:" in source, f"{name} does not loop over SEEDS"
    assert "({SEEDS_NOTE})" in source, f"{name}'s checks do not say which seeds they measured"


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
