"""
The documentation as a reader meets it: every public name the API reference documents has a docstring of its own,
every Python snippet of the pages and of the README runs, the results pages show every committed comparison, and the
site builds without a warning and renders in a browser with its headings and images.
"""

import functools
import http.server
import importlib
import inspect
import os
import re
import subprocess
import sys
import threading
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
DOCS = ROOT / "docs"
#: The committed comparisons: data that the results pages include, not pages of their own
RESULTS = DOCS / "results"
#: The modules the API reference must document
PUBLIC_MODULES = [
    "sb3_equivariant",
    "sb3_equivariant.groups",
    "sb3_equivariant.nn",
    "sb3_equivariant.policies",
    "sb3_equivariant.buffers",
    "sb3_equivariant.vec_normalize",
    "sb3_equivariant.callbacks",
    "sb3_equivariant.metrics",
    "sb3_equivariant.export",
    "sb3_equivariant.wrappers",
]
CHROMIUM, CHROMEDRIVER = Path("/usr/bin/chromium"), Path("/usr/bin/chromedriver")


def pages() -> list[Path]:
    """The Markdown pages of the site, and the README (the landing page of the repository and of the wheel)."""
    found = [p for p in DOCS.rglob("*.md") if RESULTS not in p.parents and "_build" not in p.parts]
    return [*sorted(found), ROOT / "README.md"]


# ------------------------------------------------------------------------------------------------ the API reference
DIRECTIVE = re.compile(r"^\.\. (automodule|autoclass|autofunction):: (\S+)\n((?:   :.*\n)*)", re.M)


def documented() -> list[tuple[str, str, object]]:
    """``(where, name, object)`` for every object the API pages document: modules, their members, classes."""
    out = []
    for page in sorted((DOCS / "api").glob("*.rst")):
        for kind, target, options in DIRECTIVE.findall(page.read_text()):
            members = re.search(r"^   :members:(.*)$", options, re.M)
            where = f"{page.name}: {target}"
            if kind != "automodule":
                module_name, _, name = target.rpartition(".")
                out.append((where, target, getattr(importlib.import_module(module_name), name)))
                continue
            module = importlib.import_module(target)
            out.append((where, target, module))
            if members is None:
                continue
            names = [n.strip() for n in members.group(1).split(",") if n.strip()] or module_members(module)
            out += [(where, f"{target}.{n}", getattr(module, n)) for n in names]
    return out


def module_members(module) -> list[str]:
    """What autodoc's ``:members:`` documents: ``__all__``, else the classes and functions the module defines."""
    if hasattr(module, "__all__"):
        return list(module.__all__)
    return [n for n, v in vars(module).items() if not n.startswith("_") and (inspect.isclass(v) or inspect.isfunction(v))
            and v.__module__ == module.__name__]  # fmt: skip


def own_docstring(obj) -> str | None:
    """The docstring an object has itself (a class's not inherited, a property's getter's)."""
    if inspect.isclass(obj):
        return obj.__dict__.get("__doc__")
    if isinstance(obj, property):
        return obj.fget.__doc__ if obj.fget is not None else None
    if isinstance(obj, (classmethod, staticmethod)):
        return obj.__func__.__doc__
    return getattr(obj, "__doc__", None)


def undocumented_methods(cls: type) -> list[str]:
    """Public methods and properties a class adds (not overriding a base's) that have no docstring."""
    missing = []
    for name, value in vars(cls).items():
        if name.startswith("_") or not (callable(value) or isinstance(value, (property, classmethod, staticmethod))):
            continue
        if any(hasattr(base, name) for base in cls.__mro__[1:]):
            continue  # an override: SB3, torch or gymnasium document what it does
        if not (own_docstring(value) or "").strip():
            missing.append(f"{cls.__qualname__}.{name}")
    return missing


def test_the_api_reference_documents_every_public_module():
    targets = {target for _, target, obj in documented() if inspect.ismodule(obj)}
    assert not [m for m in PUBLIC_MODULES if m not in targets], "add these modules to a page of docs/api/"


def test_every_public_name_in_the_api_reference_has_a_docstring():
    missing = []
    for where, name, obj in documented():
        if isinstance(obj, (str, int, float, dict, tuple, list)):  # data: autodoc shows its #: comment
            continue
        if not (own_docstring(obj) or "").strip():
            missing.append(f"{name} ({where})")
        if inspect.isclass(obj):
            missing += [f"{m} ({where})" for m in undocumented_methods(obj)]
    assert not missing, "write a docstring for: " + "; ".join(missing)


def test_every_documented_data_name_has_a_comment():
    analyzer = pytest.importorskip("sphinx.pycode").ModuleAnalyzer
    missing = []
    for where, name, obj in documented():
        if isinstance(obj, (str, int, float, dict, tuple, list)) and not name.endswith("__version__"):
            module, _, attribute = name.rpartition(".")
            if ("", attribute) not in analyzer.for_module(module).find_attr_docs():
                missing.append(f"{name} ({where})")
    assert not missing, "give these a #: comment where they are assigned: " + "; ".join(missing)


# ------------------------------------------------------------------------------------------------ snippets
FENCE = re.compile(r"^(`{3,})python\b(.*)$")


def snippets() -> list:
    """Each ```python block of the pages once (the README's quickstart is also a page's), slow ones marked."""
    found, seen = [], set()
    for page in pages():
        lines = page.read_text().split("\n")
        i = 0
        while i < len(lines):
            start = FENCE.match(lines[i])
            i += 1
            if not start:
                continue
            first = i
            while lines[i] != start.group(1):
                i += 1
            code = "\n".join(lines[first:i]) + "\n"
            i += 1
            if code in seen:
                continue
            seen.add(code)
            marks = [pytest.mark.slow] if "slow" in start.group(2).split() else []
            found.append(pytest.param(code, marks=marks, id=f"{page.relative_to(ROOT)}:{first}"))
    return found


@pytest.mark.parametrize("code", snippets())
def test_the_snippet_runs(code, tmp_path):
    (tmp_path / "snippet.py").write_text(code)
    # the checkout's code; one thread each for torch and BLAS, as on a machine shared with other work
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]),
           "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MPLBACKEND": "Agg"}  # fmt: skip
    done = subprocess.run([sys.executable, "snippet.py"], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]


# ------------------------------------------------------------------------------------------------ the pages
def test_the_results_pages_show_every_committed_comparison():
    text = "\n".join(p.read_text() for p in (DOCS / "measured").glob("*.md"))
    summaries = [p.parent.name for p in sorted(RESULTS.glob("*/summary.md"))]
    assert summaries, "no committed comparison found"
    assert not [s for s in summaries if f"../results/{s}/summary.md" not in text], "include these summaries"
    figures = [str(p.relative_to(DOCS)) for p in sorted(RESULTS.glob("*/*.png"))]
    assert not [f for f in figures if f"../{f})" not in text], "embed these figures in a results page"
    benchmarks = [p.name for p in sorted((ROOT / "benchmarks" / "results").glob("*.md"))]
    assert not [b for b in benchmarks if f"benchmarks/results/{b}\n" not in text], "include these benchmark files"


def test_the_readme_stays_a_landing_page_and_the_docs_stay_in_the_repository():
    assert len((ROOT / "README.md").read_text()) <= 12_000, "README.md is the landing page: move the details to docs/"
    outside = [str(p.relative_to(ROOT)) for p in pages() if re.search(r"\.\./shared/|DESIGN\.md", p.read_text())]
    assert not outside, f"pages that point outside the repository: {outside}"


# ------------------------------------------------------------------------------------------------ the site, built and seen
@pytest.fixture(scope="module")
def site(tmp_path_factory) -> Path:
    """The site built strictly (any warning fails), as ``make docs`` builds it."""
    pytest.importorskip("sphinx")
    out = tmp_path_factory.mktemp("site")
    built = subprocess.run([sys.executable, "-m", "sphinx", "-W", "--keep-going", "-q", "-b", "html", str(DOCS), str(out)],
                           capture_output=True, text=True, timeout=900)  # fmt: skip
    assert built.returncode == 0, (built.stdout + built.stderr)[-5000:]
    return out


@pytest.mark.slow
def test_the_site_builds_without_a_warning(site):
    assert (site / "index.html").exists() and (site / "api" / "groups.html").exists()


class _Quiet(http.server.SimpleHTTPRequestHandler):
    def log_message(self, format, *args):
        pass


@pytest.fixture(scope="module")
def browser(site):
    """Headless Chromium, driven through selenium, and the address of the site served on 127.0.0.1."""
    if not (CHROMIUM.exists() and CHROMEDRIVER.exists()):
        pytest.skip(
            f"needs Debian's chromium and chromium-driver ({CHROMIUM}, {CHROMEDRIVER} missing): "
            "apt-get install chromium chromium-driver"
        )
    webdriver = pytest.importorskip("selenium.webdriver", reason="needs selenium (the docs extra)")
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), functools.partial(_Quiet, directory=str(site)))
    threading.Thread(target=server.serve_forever, daemon=True).start()
    options = webdriver.ChromeOptions()
    options.binary_location = str(CHROMIUM)
    for argument in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage", "--window-size=1280,1024"):
        options.add_argument(argument)
    driver = webdriver.Chrome(options=options, service=webdriver.ChromeService(executable_path=str(CHROMEDRIVER)))
    driver.set_page_load_timeout(60)
    try:
        yield driver, f"http://127.0.0.1:{server.server_address[1]}"
    finally:
        driver.quit()
        server.shutdown()
        server.server_close()


#: Page, its title, headings further down, and whether it shows figures
SEEN = [
    ("index.html", "sb3-equivariant", [], True),
    ("api/groups.html", "sb3_equivariant.groups", ["Mirrors derived from MuJoCo models"], False),
    (
        "measured/sample-efficiency.html",
        "Sample efficiency",
        ["PPO on CartPole-v1", "SAC on Reacher-v5: rotation groups"],
        True,
    ),
]


@pytest.mark.slow
@pytest.mark.parametrize(("page", "title", "headings", "figures"), SEEN, ids=[s[0] for s in SEEN])
def test_a_page_renders_with_its_headings_and_images(browser, page, title, headings, figures):
    driver, address = browser
    driver.get(f"{address}/{page}")
    driver.execute_async_script(
        "const done = arguments[arguments.length - 1];"
        "Promise.all(Array.from(document.images, i => i.complete ? 0 : new Promise(r => { i.onload = i.onerror = r; })))"
        ".then(() => done());"
    )
    shown = driver.execute_script("return Array.from(document.querySelectorAll('h1, h2, h3'), h => h.textContent);")
    shown = [h.replace("#", "").replace("¶", "").strip() for h in shown]
    assert shown and shown[0] == title, shown[:3]
    assert not [h for h in headings if h not in shown], shown
    images = driver.execute_script("return Array.from(document.images, i => [i.src, i.complete && i.naturalWidth > 0]);")
    assert not [src for src, loaded in images if not loaded], "images that did not load"
    assert not figures or images, "the page shows no figure"
    if page.startswith("api/"):
        assert driver.find_elements("id", "sb3_equivariant.groups.GroupSpec"), "GroupSpec is not documented on its page"
