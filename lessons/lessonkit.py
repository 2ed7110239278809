"""What every lesson shares: quick or full mode, where figures go, checks with a verdict, quoting code
from its file, and the exercise checker. Nothing of reinforcement learning lives here: the lessons use
tinyrl's own modules for that.

    from lessonkit import FULL, SEED, SEEDS, SEEDS_NOTE, Checks, exercise, figure, quote, reveal, try_exercise

Quick mode is the default (each lesson runs in about a minute or less on one core); ``--full`` on the
command line, or the environment variable ``TINYRL_LESSON_FULL=1`` in a notebook, selects the real run.
``--seed N`` (or ``TINYRL_LESSON_SEED=N``) trains the lessons' agents from another seed (default 0):
a claim that an agent learns should hold for every seed, not only the one the lesson was written with.
``SEEDS`` is what a training lesson loops over: (SEED,) in quick mode, (SEED, SEED + 1, SEED + 2) with
``--full``, where each claim must hold in every seed; ``SEEDS_NOTE`` names them in the checks' text.

Exercises: each lesson's exercise is a stub that the learner fills in; its reference solution lives in
``lessons/solutions/NN_name.py``, beside the questions' answers. ``@exercise(N)`` over the learner's
function keeps it as written, or, with ``--solutions`` (``TINYRL_LESSON_SOLUTIONS=1``), puts lesson N's
reference solution of the same name in its place. ``try_exercise`` runs the checker and reports a stub
as "not attempted yet", which the verdict line repeats. ``reveal(N, key)`` prints the answer to a question
of the lesson with ``--answers`` (``TINYRL_LESSON_ANSWERS=1``), and otherwise says how to see it.

One BLAS thread: importing lessonkit loads NumPy and limits its BLAS to one thread for the rest of the
process (threadpoolctl's limit, which holds whichever was imported first), whatever
OPENBLAS_NUM_THREADS says. The lessons' times and numbers are those of one thread; with two, small
float32 products cost more than they save, and a training run's numbers change (another summation
order).
Figures are written to ``lessons/out/`` (git-ignored), or to ``$TINYRL_LESSON_OUT`` when it is set (the
tests use a temporary folder).

In a notebook (an IPython kernel: Jupyter, VS Code), ``figure`` also shows each figure below its cell, and
``quote`` prints its source once: neither the text ``quote`` returns nor the path ``figure`` returns is
shown again as the cell's ``Out[]``.
"""

from __future__ import annotations

import inspect
import os
import sys
import textwrap
from pathlib import Path

import numpy  # noqa: F401  (loaded first: threadpoolctl limits only libraries already loaded)
from threadpoolctl import threadpool_limits


def _flag(option: str, variable: str) -> bool:
    """True when ``option`` is on the command line or the environment variable is set (not "" or "0")."""
    return option in sys.argv[1:] or os.environ.get(variable, "") not in ("", "0")


FULL = _flag("--full", "TINYRL_LESSON_FULL")
SOLUTIONS = _flag("--solutions", "TINYRL_LESSON_SOLUTIONS")     # run the exercises' reference solutions
ANSWERS = _flag("--answers", "TINYRL_LESSON_ANSWERS")           # print the answers to the questions


def _seed() -> int:
    args = [part for arg in sys.argv[1:] for part in (arg.split("=", 1) if arg.startswith("--seed=") else [arg])]
    if args[-1:] == ["--seed"]:
        raise SystemExit("--seed needs a value: the lesson seed, a whole number ≥ 0, e.g. --seed 3")
    text = args[args.index("--seed") + 1] if "--seed" in args else os.environ.get("TINYRL_LESSON_SEED", "0")
    try:
        seed = int(text)
    except ValueError:
        raise SystemExit(f"--seed {text!r}: the lesson seed must be a whole number ≥ 0, e.g. --seed 3") from None
    if seed < 0:
        raise SystemExit(f"--seed {seed}: the lesson seed must be ≥ 0")
    return seed


SEED = _seed()
# The seeds a training lesson checks its claims over: one in quick mode (CI runs it, in about a minute),
# three with --full, and a claim must then hold in every one. SEEDS_NOTE says which, where a check states
# its claim, so that a quick run never passes for more than it measured.
SEEDS = (SEED, SEED + 1, SEED + 2) if FULL else (SEED,)
SEEDS_NOTE = (f"seeds {SEED}, {SEED + 1}, {SEED + 2}" if FULL
              else f"quick mode: one seed, {SEED}; --full checks seeds {SEED}, {SEED + 1}, {SEED + 2}")
BLAS_LIMIT = threadpool_limits(limits=1, user_api="blas")   # the whole process; .restore_original_limits() undoes it
OUT = Path(os.environ.get("TINYRL_LESSON_OUT") or Path(__file__).resolve().parent / "out")
REPO = Path(__file__).resolve().parent.parent


class LessonCheckFailed(AssertionError):
    """A claim the lesson makes did not hold: the message names the claim and the measured value."""


class Checks:
    """Each claim of a lesson, checked where it is made; ``verdict()`` ends the lesson.

        checks = Checks("Lesson 1")
        checks("the analytic gradient matches finite differences", err < 1e-6, f"error {err:.1e}")
        checks.verdict()
    """

    def __init__(self, lesson: str) -> None:
        self.lesson, self.passed, self.not_attempted = lesson, [], []

    def __call__(self, claim: str, ok, measured: str = "") -> None:
        detail = f"  ({measured})" if measured else ""
        if not bool(ok):
            print(f"  ✘ {claim}{detail}")
            raise LessonCheckFailed(f"{self.lesson}: this claim did not hold: {claim}{detail}")
        self.passed.append(claim)
        print(f"  ✔ {claim}{detail}")

    def verdict(self) -> None:
        """The lesson's last line: every check passed, and whether the exercise is still to be written."""
        if not self.not_attempted:
            print(f"\nVERDICT: {self.lesson}: all {len(self.passed)} checks passed.")
            return
        if len(self.not_attempted) == 1:
            what = f"the exercise was not attempted yet: write {self.not_attempted[0]} in the exercise cell"
        else:
            names = ", ".join(self.not_attempted[:-1]) + " and " + self.not_attempted[-1]
            what = f"the exercises were not attempted yet: write {names} in the exercise cells"
        print(f"\nVERDICT: {self.lesson}: all {len(self.passed)} checks passed; {what} and run the lesson again "
              "(--solutions runs the reference solution).")


def _kernel():
    """The IPython shell of a running notebook kernel, or None in a plain script."""
    if "ipykernel" not in sys.modules:
        return None
    from IPython import get_ipython

    shell = get_ipython()
    return shell if getattr(shell, "kernel", None) is not None else None


class QuotedSource(str):
    """The text ``quote`` printed. It is a plain string, but a notebook does not show it again as the
    cell's result when ``quote(...)`` is the cell's last line (IPython asks the object to display
    itself, and it displays nothing)."""

    def _ipython_display_(self) -> None:
        pass


class SavedFigure(type(Path())):
    """Where ``figure`` saved a figure: a plain path, which a notebook does not show as the cell's result
    when ``figure(...)`` is the cell's last line (the figure itself is shown instead)."""

    def _ipython_display_(self) -> None:
        pass


def quote(obj, lines: tuple[int, int] | None = None) -> str:
    """Print the source of a tinyrl function, class or module, read from its file (so it cannot drift),
    with the file and line it starts at. ``lines`` = (first, last), 1-based within that source, prints
    only part of it."""
    source, start = inspect.getsourcelines(obj)
    path = Path(inspect.getsourcefile(obj)).resolve()
    try:
        where = path.relative_to(REPO)
    except ValueError:
        where = path
    if lines is not None:
        first, last = lines
        source, start = source[first - 1:last], start + first - 1
    text = "".join(source)
    print(f"--- {where}, line {start} ---")
    print(text.rstrip("\n"))
    print("---")
    return QuotedSource(text)


def quote_between(obj, start: str, stop: str | None = None) -> str:
    """Print the lines of ``obj``'s source from the first line containing ``start`` up to (not including)
    the next line containing ``stop`` (to the end if None): e.g. one pseudocode tag's block,
    ``quote_between(TD3.update, "# [13]", "# [14]")``. Found by text, so it follows the file."""
    source, _ = inspect.getsourcelines(obj)
    first = next((i for i, line in enumerate(source) if start in line), None)
    if first is None:
        raise ValueError(f"'{start}' does not occur in the source of {obj.__qualname__}")
    last = len(source)
    if stop is not None:
        last = next((i for i in range(first + 1, len(source)) if stop in source[i]), len(source))
    return quote(obj, lines=(first + 1, last))


def figure(fig, name: str) -> Path:
    """Save a matplotlib figure as OUT/name (PNG), close it, print where it went. In a notebook, also show
    the saved file below the cell (an image/png output), so the notebook holds the figure it wrote."""
    import matplotlib.pyplot as plt

    OUT.mkdir(parents=True, exist_ok=True)
    path = OUT / name
    fig.savefig(path, dpi=110)
    plt.close(fig)               # closed, so a notebook's inline backend does not draw it a second time
    print(f"[figure] {name} written to the lesson output folder")
    if _kernel() is not None:
        from IPython.display import Image, display

        display(Image(filename=str(path)), metadata={"filename": name})
    return SavedFigure(path)


def pyplot():
    """matplotlib.pyplot, drawing off-screen when run as a script (figures are saved, not shown)."""
    import matplotlib

    if _kernel() is None:
        matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


class ExerciseResult:
    """What ``try_exercise`` found: true when the learner's answer passed its checker. A notebook does not
    show it as the cell's result when ``try_exercise(...)`` is the cell's last line (the printed report
    is what to read)."""

    def __init__(self, passed: bool) -> None:
        self.passed = passed

    def __bool__(self) -> bool:
        return self.passed

    def __repr__(self) -> str:
        return f"ExerciseResult(passed={self.passed})"

    def _ipython_display_(self) -> None:
        pass


def try_exercise(checks: Checks, name: str, checker, answer, wrong_answer, also_right=()) -> ExerciseResult:
    """Run the checker on the learner's answer, on known-right variants and on known-wrong answers.

    A checker takes an answer (a function) and returns None when it is right, or a message saying what is
    wrong. The learner's answer must pass; while it is still the stub (it raises NotImplementedError) the
    exercise is reported as not attempted, what to write is printed, and the lesson carries on. Every
    function in ``also_right`` (other correct formulations: the checker must not reject a right answer)
    must pass; ``wrong_answer`` (one function or several: typical mistakes) must each be caught.
    -> an ExerciseResult, true when the learner's answer passed, false when it is not attempted yet."""
    print(f"Exercise: {name}")
    attempted, problem = _run_checker(checker, answer)
    if not attempted:
        print(f"  your answer: NOT ATTEMPTED YET. {problem}")
        print("  (the lesson's other checks still run; --solutions or TINYRL_LESSON_SOLUTIONS=1 runs the "
              "reference solution from lessons/solutions/)")
        checks.not_attempted.append(getattr(answer, "__name__", name))
    else:
        print(f"  your answer: {'correct' if problem is None else 'NOT YET: ' + problem}")
        checks(f"the exercise answer for {name} passes its checker", problem is None, problem or "")
    for variant in also_right:
        _, trouble = _run_checker(checker, variant)
        print(f"  another correct formulation ({_about(variant)}): "
              f"{'accepted' if trouble is None else 'REJECTED: ' + trouble}")
        checks(f"the checker for {name} accepts another correct formulation", trouble is None, trouble or "")
    for wrong in (wrong_answer if isinstance(wrong_answer, (list, tuple)) else (wrong_answer,)):
        _, caught = _run_checker(checker, wrong)
        verdict = "accepted (the checker is too weak!)" if caught is None else "caught: " + caught
        print(f"  a known-wrong answer ({_about(wrong)}): {verdict}")
        checks(f"the checker for {name} catches a wrong answer", caught is not None)
    return ExerciseResult(attempted and problem is None)


def _about(function) -> str:
    """A variant's docstring on one line (what it does differently), or its name."""
    return " ".join((function.__doc__ or function.__name__).split())


def _run_checker(checker, answer) -> tuple[bool, str | None]:
    """-> (attempted, problem): (False, the stub's message) for a stub; (True, None) when right; (True, what
    is wrong) otherwise, including an answer that raises."""
    try:
        return True, checker(answer)
    except NotImplementedError as stub:
        return False, str(stub) or "the function is still a stub"
    except Exception as error:                    # a learner's bug: say which, rather than a traceback
        return True, f"your function raised {type(error).__name__}: {error}"


# ---- reference solutions and answers (lessons/solutions/) ------------------------------------------------

SOLUTIONS_DIR = Path(__file__).resolve().parent / "solutions"


def reference(lesson: int):
    """Lesson N's module of reference solutions, ``lessons/solutions/NN_*.py``: its exercise's solution, the
    typical wrong answers and other correct formulations its checker is tried on, and ``ANSWERS``, the
    answers to its questions. Loaded from its file (the folder is not a package on the import path)."""
    import importlib.util

    found = sorted(SOLUTIONS_DIR.glob(f"{lesson:02d}_*.py"))
    if len(found) != 1:
        raise FileNotFoundError(f"expected one file lessons/solutions/{lesson:02d}_*.py, found {found}")
    name = f"lesson_solutions_{lesson:02d}"
    if name not in sys.modules:
        spec = importlib.util.spec_from_file_location(name, found[0])
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        spec.loader.exec_module(module)
    return sys.modules[name]


def exercise(lesson: int):
    """Decorator over the learner's function in lesson N's exercise cell: keeps it as written, or with
    ``--solutions`` (``TINYRL_LESSON_SOLUTIONS=1``) returns the reference solution of the same name."""
    def choose(function):
        return getattr(reference(lesson), function.__name__) if SOLUTIONS else function
    return choose


def reveal(lesson: int, key: str) -> None:
    """The answer to question ``key`` of lesson N, printed with ``--answers`` (``TINYRL_LESSON_ANSWERS=1``);
    without it, a line saying how to see it (so the lesson can be worked through first)."""
    text = reference(lesson).ANSWERS[key]
    if ANSWERS:
        print(f"Answer ({key}):")
        print(textwrap.fill(" ".join(text.split()), width=100, initial_indent="  ", subsequent_indent="  "))
    else:
        print(f"(the answer to '{key}' is hidden: think it through, then run with --answers, or set "
              "TINYRL_LESSON_ANSWERS=1, to see it)")
