"""The report as a document: its sections, tables and figures, written as Markdown and HTML.

A report is a headline (what the study asks, its answers with intervals, the run's facts),
then sections of Markdown text, tables and figures with captions. :func:`write` renders it
through two Jinja2 templates, ``templates/report.md.j2`` and ``templates/report.html.j2``: the
page's whole structure and its small embedded stylesheet (``templates/report.css``) live there,
to be read and restyled in one place. The Markdown of each section becomes HTML through
markdown-it-py (CommonMark with tables). The HTML page is self-contained and offline: its
figures are embedded as PNG data, it loads no font, script or style from anywhere, and it
prints to PDF from a browser (tables wrap or scroll on screen and shrink in print, figures
stay whole on a page).
"""

from __future__ import annotations

import base64
import re
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import jinja2
import markupsafe
import numpy as np
import pandas as pd
from markdown_it import MarkdownIt

TEMPLATES = Path(__file__).with_name("templates")


@dataclass
class Figure:
    """A figure of the report: its file stem (PNG and PDF beside the report) and its caption,
    which says what it shows and how to read it (Markdown)."""

    stem: str
    caption: str


@dataclass
class Section:
    """One section: a title, Markdown text and figures (shown after the text)."""

    title: str
    text: str = ""
    figures: list[Figure] = field(default_factory=list)

    @property
    def anchor(self) -> str:
        """The section's id in the HTML page (the contents list links to it)."""
        return re.sub(r"[^a-z0-9]+", "-", self.title.lower()).strip("-")


@dataclass
class Document:
    """The report being written: its title, headline (Markdown), notes a reader must see first
    (an unfinished run), and sections."""

    title: str
    headline: str = ""
    warnings: list[str] = field(default_factory=list)
    sections: list[Section] = field(default_factory=list)


def cell(value, floatfmt: str = ".4g") -> str:
    """A table cell: floats to ``floatfmt``, NaN as an en dash (no value), the rest as text."""
    if isinstance(value, float | np.floating):
        return "–" if not np.isfinite(value) else format(float(value), floatfmt)
    if value is None or (isinstance(value, str) and value == ""):
        return ""
    return str(value).replace("|", "\\|").replace("\n", " ")


def table(out: Path, df: pd.DataFrame, name: str | None, headers: dict[str, str] | None = None,
          floatfmt: str = ".4g", csv: pd.DataFrame | None = None) -> str:  # fmt: skip
    """``df`` as a Markdown table, its columns headed by ``headers`` (default: the column names);
    with a ``name``, the table (or ``csv``, the fuller one behind it) is also written to
    ``out/name.csv`` and linked under the table."""
    headers = headers or {}
    cols = list(df.columns)
    align = ["---:" if pd.api.types.is_numeric_dtype(df[c]) and not pd.api.types.is_bool_dtype(df[c]) else ":---"
             for c in cols]  # numbers to the right, words to the left  # fmt: skip
    rows = ["| " + " | ".join(headers.get(c, str(c)) for c in cols) + " |", "|" + "|".join(align) + "|"]
    rows += ["| " + " | ".join(cell(v, floatfmt) for v in r) + " |" for r in df.itertuples(index=False)]
    text = "\n".join(rows)
    if name is not None:
        (df if csv is None else csv).to_csv(out / f"{name}.csv", index=False)
        text += f"\n\nAll values: [`{name}.csv`]({name}.csv)."
    return text


@lru_cache(maxsize=1)
def _environment() -> jinja2.Environment:
    env = jinja2.Environment(loader=jinja2.FileSystemLoader(TEMPLATES), autoescape=jinja2.select_autoescape(["html"]),
                             undefined=jinja2.StrictUndefined, keep_trailing_newline=True)  # fmt: skip
    env.filters["markdown"] = lambda text: markupsafe.Markup(_markdown().render(text))
    return env


@lru_cache(maxsize=1)
def _markdown() -> MarkdownIt:
    md = MarkdownIt("commonmark", {"html": False, "typographer": False}).enable("table")
    md.add_render_rule("table_open", lambda self, tokens, idx, options, env: '<div class="table-wrap"><table>\n')
    md.add_render_rule("table_close", lambda self, tokens, idx, options, env: "</table></div>\n")
    return md


def _image(out: Path, stem: str) -> str:
    return base64.b64encode((out / f"{stem}.png").read_bytes()).decode()


def write(doc: Document, out: Path) -> Path:
    """Write ``report.md`` and ``report.html`` of ``doc`` into ``out``; returns the HTML's path."""
    env = _environment()
    (out / "report.md").write_text(env.get_template("report.md.j2").render(doc=doc))
    figures = {f.stem: _image(out, f.stem) for s in doc.sections for f in s.figures}
    css = (TEMPLATES / "report.css").read_text()
    page = env.get_template("report.html.j2").render(doc=doc, images=figures, css=css)
    path = out / "report.html"
    path.write_text(page)
    return path
