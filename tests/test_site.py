"""The built documentation site (``mkdocs build`` into site/; CI runs this file after building it
with VICT_MC_SITE=site, which makes a missing site a failure): it works offline, loading nothing
from outside, and every executed tutorial that draws a figure shows it (no Taichi log lines)."""

import json
import os
import re
from html.parser import HTMLParser
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SITE = ROOT / os.environ.get("VICT_MC_SITE", "site")
REMOTE = re.compile(r"^\s*(https?:)?//", re.IGNORECASE)
LOADED_LINKS = {"stylesheet", "icon", "shortcut", "apple-touch-icon", "preload", "prefetch", "modulepreload",
                "manifest", "preconnect", "dns-prefetch"}  # fmt: skip
"""The ``<link rel>`` kinds a browser fetches (canonical, alternate, next, ... it does not)."""
CSS_URL = re.compile(r"""(?:url\(\s*['"]?|@import\s+['"])\s*((?:https?:)?//[^'")\s]+)""", re.IGNORECASE)


def _site() -> Path:
    if not (SITE / "index.html").exists():
        if "VICT_MC_SITE" in os.environ:
            pytest.fail(f"{SITE}: no built site (mkdocs build first)")
        pytest.skip("no built site (mkdocs build, then VICT_MC_SITE=site pytest tests/test_site.py)")
    return SITE


class Resources(HTMLParser):
    """The URLs a page makes the browser fetch: scripts, stylesheets and icons, images, frames,
    media, objects, and ``url(...)`` in inline styles."""

    def __init__(self):
        super().__init__()
        self.loaded: list[str] = []

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag == "link" and set((a.get("rel") or "").lower().split()) & LOADED_LINKS:
            self.loaded.append(a.get("href") or "")
        for name in ("src", "data", "poster"):
            if a.get(name) and tag in ("script", "img", "iframe", "source", "video", "audio", "embed", "object",
                                       "input", "track"):  # fmt: skip
                self.loaded.append(a[name])
        if a.get("srcset"):
            self.loaded += [part.split()[0] for part in a["srcset"].split(",") if part.strip()]
        if a.get("style"):
            self.loaded += CSS_URL.findall(a["style"])

    def handle_data(self, data):  # <style> blocks
        self.loaded += CSS_URL.findall(data)


def remote_resources(html: str) -> list[str]:
    parser = Resources()
    parser.feed(html)
    return [url for url in parser.loaded if REMOTE.match(url)]


def test_the_checker_finds_what_a_page_would_fetch_from_outside():
    page = """<link rel="stylesheet" href="https://fonts.example.org/css"><link rel="canonical" href="https://x.org/">
    <script src="//cdn.example.org/mathjax.js"></script><script src="assets/local.js"></script>
    <img src="http://example.org/a.png"><a href="https://example.org/paper">a link is fine</a>
    <style>@font-face { src: url('https://fonts.example.org/f.woff2') }</style>"""
    assert remote_resources(page) == ["https://fonts.example.org/css", "//cdn.example.org/mathjax.js",
                                      "http://example.org/a.png", "https://fonts.example.org/f.woff2"]  # fmt: skip


def test_no_page_of_the_site_loads_anything_from_outside():
    site = _site()
    pages = sorted(site.rglob("*.html"))
    assert len(pages) >= 20
    found = {str(p.relative_to(site)): urls for p in pages if (urls := remote_resources(p.read_text(errors="replace")))}
    for css in site.rglob("*.css"):
        if urls := CSS_URL.findall(css.read_text(errors="replace")):
            found[str(css.relative_to(site))] = urls
    assert found == {}
    assert (site / "javascripts" / "mathjax" / "tex-chtml-full.js").exists()  # the math, served by the site


def _draws(source: str) -> bool:
    """Whether a code cell makes a figure: matplotlib's show, a plot helper, or an image shown."""
    return bool(re.search(r"plt\.show\(|\.plot(_along_rail)?\(|\bImage\(|\bfig\b\s*$", source, re.MULTILINE))


def _code_cells(html: str) -> list[str]:
    """The HTML of each executed code cell of a page made by mkdocs-jupyter, in order: from its
    input prompt ``In [k]:`` to the next one (its outputs lie between)."""
    starts = [m.start() for m in re.finditer(r"In(?:&nbsp;|\s)\[\d+\]:", html)]
    return [html[a:b] for a, b in zip(starts, [*starts[1:], len(html)], strict=True)]


def missing_figures(notebook: str, page: str) -> tuple[list[int], list[int]]:
    """The code cells of a tutorial that draw, and those of them whose built output has no image."""
    cells = [c for c in json.loads((ROOT / "docs" / "tutorials" / f"{notebook}.ipynb").read_text())["cells"]
             if c["cell_type"] == "code"]  # fmt: skip
    built = _code_cells(page)
    assert len(built) == len(cells), "a cell did not run"
    drawing = [k for k, c in enumerate(cells) if _draws("".join(c["source"]))]
    return drawing, [k for k in drawing if 'src="data:image/png;base64,' not in built[k]]


@pytest.mark.parametrize("notebook", sorted(p.stem for p in (ROOT / "docs" / "tutorials").glob("*.ipynb")))
def test_every_tutorial_cell_that_draws_shows_its_figure_and_no_taichi_log_line(notebook):
    page = (_site() / "tutorials" / notebook / "index.html").read_text()
    _, missing = missing_figures(notebook, page)
    assert missing == [], f"{notebook}: code cells {missing} draw but show no image"
    assert "[Taichi]" not in page


def test_the_figure_check_fails_a_tutorial_whose_figures_are_gone():
    page = (_site() / "tutorials" / "01-one-instance" / "index.html").read_text()
    drawing, missing = missing_figures("01-one-instance", page.replace('src="data:image/png;base64,', 'src="'))
    assert len(drawing) >= 2 and missing == drawing
