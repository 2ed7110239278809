"""The lessons' website: built by ``docs/build.py`` and opened page by page in real headless Chromium.

The build here runs four quick lessons (1, 2, 4, 6: seconds each) through jupytext and nbclient, and shows
the other eight without outputs (the full build, ``python docs/build.py``, runs all twelve, about three
minutes of CPU: too long to add to the suite twice, since tests/test_lessons.py already runs each one).
Each page is loaded from disk by Chromium with a small script added at its end: once the page has loaded,
it writes, for every <img>, whether it finished loading and its natural width, into the DOM, which
``--dump-dom`` prints. A figure that is missing or not a decodable image has natural width 0.

Skipped when the site's tools (the ``docs`` extra: mkdocs, jupytext, nbclient, ipykernel) or a Chromium
binary are missing, or when Chromium cannot start under the address-space limit of the process (ulimit -v),
unless TINYRL_REQUIRE_DOCS_TOOLS=1 (CI installs the tools and sets it: then each of those fails instead).
Time: about 45 s (the build about 20 s, then 1 to 2 s per page).
"""

import html
import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import need_module, skip_unless_required

for module in ("mkdocs", "jupytext", "nbclient", "ipykernel"):
    need_module(module)
CHROMIUM = next(filter(None, map(shutil.which, ("chromium", "chromium-browser", "google-chrome"))), None)
if CHROMIUM is None:
    skip_unless_required("no Chromium binary (Debian: apt-get install chromium)")

REPO = Path(__file__).resolve().parent.parent
LESSONS = sorted(p.stem for p in (REPO / "lessons").glob("[0-9][0-9]_*.py"))
# The lessons the test executes: four that take seconds (the others' pages then say they were not run).
# TINYRL_SITE_LESSONS=all executes all twelve (minutes), which is how the whole site is checked.
RUN = ([stem[:2] for stem in LESSONS] if os.environ.get("TINYRL_SITE_LESSONS") == "all"
       else ["01", "02", "04", "06"])
PAGES = [f"lessons/{stem}.html" for stem in LESSONS] + [
    "index.html", "results.html", "running.html", "agents/ddpg.html", "agents/td3.html", "agents/sac.html"]
PROBE = """<script>
window.addEventListener("load", function () {
  var found = Array.prototype.map.call(document.images, function (img) {
    return {src: img.getAttribute("src"), complete: img.complete, width: img.naturalWidth};
  });
  var out = document.createElement("pre");
  out.id = "image-probe";
  out.textContent = JSON.stringify(found);
  document.body.appendChild(out);
});
</script>
"""


def chromium(url: str, profile: Path) -> subprocess.CompletedProcess:
    return subprocess.run([CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--no-first-run",
                           f"--user-data-dir={profile}", "--virtual-time-budget=10000", "--dump-dom", url],
                          capture_output=True, text=True, timeout=180)


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    root = tmp_path_factory.mktemp("site")
    if "<body" not in chromium("data:text/html,<p>hello</p>", root / "profile").stdout:
        import resource  # POSIX only, like the limit itself

        limit = resource.getrlimit(resource.RLIMIT_AS)[0]
        if limit != resource.RLIM_INFINITY:           # Chromium reserves far more address space than it uses
            skip_unless_required(f"Chromium does not start under this process's address-space limit "
                                 f"({limit >> 20} MiB, ulimit -v); run these tests without it")
        pytest.fail("Chromium printed no page for a one-line data: URL")
    subprocess.run([sys.executable, str(REPO / "docs" / "build.py"), "--lessons", ",".join(RUN),
                    "--out", str(root / "site"), "--cache", str(root / "notebooks")], cwd=REPO, check=True)
    return root / "site"


def open_in_chromium(page: Path, profile: Path) -> tuple[str, list[dict]]:
    """The page's DOM after it loaded, and what the probe found for each image."""
    text = page.read_text()
    if 'id="image-probe"' not in text:
        page.write_text(text.replace("</body>", PROBE + "</body>"))
    done = chromium(page.as_uri(), profile)
    dom = done.stdout
    found = re.search(r'<pre id="image-probe">(.*?)</pre>', dom, re.S)
    assert found, f"Chromium printed no page for {page.name} (exit {done.returncode}): {done.stderr[-1500:]}"
    return dom, json.loads(html.unescape(found.group(1)))


@pytest.mark.parametrize("name", PAGES)
def test_every_figure_on_the_page_loads(site, name, tmp_path):
    dom, images = open_in_chromium(site / name, tmp_path / "profile")
    broken = [img["src"] for img in images if not (img["complete"] and img["width"] > 0)]
    assert not broken, f"{name}: these images did not load: {broken}"
    stem = Path(name).stem
    if name.startswith("lessons/") and stem[:2] in RUN:
        written = re.findall(r"\[figure\] (\S+) written", dom)
        assert written and len(images) == len(written), f"{len(written)} figures written, {len(images)} on the page"
        assert "VERDICT: Lesson" in dom and "✔" in dom
    elif name.startswith("lessons/"):
        assert "did not run this lesson" in dom and not images
    elif name == "index.html":
        assert len(images) == 3                       # the README's three GIFs
        for stem in LESSONS:                          # the path links every lesson
            assert f'href="lessons/{stem}.html"' in dom
    elif name == "results.html":
        assert len(images) >= 9


def test_a_lesson_page_keeps_the_order_prose_code_output_figure(site, tmp_path):
    dom, _ = open_in_chromium(site / "lessons" / "02_gradient_checking.html", tmp_path / "profile")
    main = dom[dom.index('role="main"'):]                                     # the page, not the sidebar
    shown = re.sub(r'<img [^>]*src="([^"]+)"[^>]*>', r"[image \1]", main)    # what a reader sees, in order
    text = html.unescape(re.sub(r"<[^>]+>", "", shown))
    marks = [text.index(f"Lesson 2 of {len(LESSONS)}"), text.index("The picture"),
             text.index('figure(fig, "02_error_vs_h.png")'), text.index("[figure] 02_error_vs_h.png written"),
             text.index("[image img/02_error_vs_h.png]"), text.index("VERDICT: Lesson 2")]
    assert marks == sorted(marks)
    assert text.count("def numerical_grad(") == 1, "the quoted source appears once"


@pytest.mark.parametrize("agent", ["ddpg", "td3", "sac"])
def test_the_agent_pages_link_each_pseudocode_line_to_its_code(site, agent):
    page = (site / "agents" / f"{agent}.html").read_text()
    links = re.findall(r'id="P(\d+)"><span class="pn"><a href="#L(\d+)"', page)
    assert len(links) >= 10, "most pseudocode lines have a tagged block of code"
    for n, line_number in links:
        line = re.search(rf'<span class="line" id="L{line_number}">.*?\n?(?=<span class="line"|</pre>)', page, re.S)
        assert f"# [{n}]" in html.unescape(re.sub("<[^>]+>", "", line.group(0))), f"[{n}] -> line {line_number}"


def test_the_site_loads_nothing_from_the_network(site):
    for page in site.rglob("*.html"):
        assert not re.search(r'<(script|link|img)[^>]+(src|href)="(https?:)?//', page.read_text()), page


def test_the_probe_tells_a_broken_figure_from_a_good_one(site, tmp_path):
    page = site / "lessons" / "probe-check.html"
    page.write_text('<html><body><img src="img/02_error_vs_h.png"><img src="img/missing.png">'
                    '<img src="../extra.css"></body></html>')
    _, images = open_in_chromium(page, tmp_path / "profile")
    assert [img["width"] > 0 for img in images] == [True, False, False]


def test_a_quote_of_an_agent_links_to_its_line_on_the_agent_page(site):
    pages = "".join((site / "lessons" / f"{stem}.html").read_text() for stem in LESSONS)
    links = re.findall(r'href="\.\./agents/(\w+)\.html#L(\d+)"', pages)
    assert links, "lesson 6 quotes TD3.update"
    for agent, line in links:
        assert f'id="L{line}"' in (site / "agents" / f"{agent}.html").read_text()
