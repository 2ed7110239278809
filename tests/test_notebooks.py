"""The lessons as notebooks: two quick lessons are converted from their ``# %%`` script by jupytext and
executed by nbclient in a real IPython kernel (ipykernel, in this venv), with ``lessons/`` as the working
directory, as Jupyter would run them. Each figure the lesson writes must also be in the notebook (an
image/png output, the same bytes as the file), and a cell ending in ``quote(...)`` or ``figure(...)`` must
show no ``Out[]`` repeating the source or the path that they return.

Skipped when the notebook tools (the ``notebooks`` extra: jupytext, nbclient, ipykernel) are not
installed, unless TINYRL_REQUIRE_DOCS_TOOLS=1 (CI installs them and sets it: then a missing tool fails).
Time: about 8 s (a kernel start and lessons 2 and 4, seconds each).
"""

import base64
import re
from pathlib import Path

import pytest
from conftest import need_module

jupytext = need_module("jupytext")
nbclient = need_module("nbclient")
need_module("ipykernel")

REPO = Path(__file__).resolve().parent.parent
LESSON_DIR = REPO / "lessons"
QUICK = ["02_gradient_checking", "04_exploration_noise"]
QUOTE_HEADER = re.compile(r"^--- (\S+), line (\d+) ---$", re.M)


def execute(name: str, out_dir: Path, monkeypatch):
    monkeypatch.setenv("TINYRL_LESSON_OUT", str(out_dir))      # the kernel inherits this environment
    monkeypatch.delenv("TINYRL_LESSON_FULL", raising=False)
    monkeypatch.setenv("TINYRL_LESSON_SOLUTIONS", "1")         # the exercises answered: every check must pass
    monkeypatch.setenv("PYTHONPATH", str(REPO))                # this checkout's tinyrl, whatever is installed
    notebook = jupytext.read(LESSON_DIR / f"{name}.py")
    client = nbclient.NotebookClient(notebook, timeout=600, kernel_name="python3",
                                     resources={"metadata": {"path": str(LESSON_DIR)}})
    client.execute()
    return notebook


def text_of(output) -> str:
    if output["output_type"] == "stream":
        return output["text"]
    return output.get("data", {}).get("text/plain", "")


@pytest.mark.parametrize("name", QUICK)
def test_lesson_runs_as_a_notebook_with_its_figures_inline_and_quotes_once(name, tmp_path, monkeypatch):
    notebook = execute(name, tmp_path, monkeypatch)
    code = [cell for cell in notebook.cells if cell.cell_type == "code"]
    outputs = [output for cell in code for output in cell.outputs]
    printed = "".join(o["text"] for o in outputs if o["output_type"] == "stream" and o["name"] == "stdout")
    assert re.search(rf"^VERDICT: Lesson {int(name[:2])}: all \d+ checks passed\.$", printed, re.M), printed[-2000:]
    assert not [o for o in outputs if o["output_type"] == "error"]

    # Figures: each one written is shown once, below the cell that drew it, with the saved file's bytes.
    written = re.findall(r"^\[figure\] (\S+) written", printed, re.M)
    images = [o for o in outputs if "image/png" in o.get("data", {})]
    assert written and len(images) == len(written), f"{len(written)} figures written, {len(images)} shown"
    for image, filename in zip(images, written):
        assert base64.b64decode(image["data"]["image/png"]) == (tmp_path / filename).read_bytes()

    # No cell shows a result of its own (an Out[]): the lessons print what they show, as a script would,
    # and the values quote() and figure() return (the source, the path) are not shown a second time.
    results = [(cell.source.splitlines()[-1], o["data"].get("text/plain", "")) for cell in code
               for o in cell.outputs if o["output_type"] == "execute_result"]
    assert not results, results

    # Quotes: every quoted source appears once in the notebook.
    quoting = [cell for cell in code if "quote(" in cell.source or "quote_between(" in cell.source]
    assert quoting, "the lesson quotes tinyrl's code"
    everything = "".join(text_of(o) for o in outputs)
    headers = QUOTE_HEADER.findall(everything)
    assert headers and len(headers) == len(set(headers))
    for where, line in headers:
        body = everything.split(f"--- {where}, line {line} ---\n")[1].split("\n---\n")[0]
        assert body.strip() and everything.count(body) == 1, f"the quote of {where} appears more than once"
