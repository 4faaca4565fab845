"""The report as one Markdown document, rendered to HTML by a CommonMark parser.

``REPORT.md`` and ``index.html`` come from the same text: the Markdown is built
with :func:`markdown_table` and plain lines, and :func:`render_html` parses it
with ``markdown-it-py`` (CommonMark plus GitHub tables), so tables, bold, code
and links render in the page exactly as they read in the Markdown. The page is
self-contained: no script, no style sheet or font from the network.
"""

from __future__ import annotations

import html
from collections.abc import Sequence
from typing import Any

from markdown_it import MarkdownIt

__all__ = ["fmt", "markdown_table", "render_html"]

_STYLE = (
    "body{font-family:sans-serif;max-width:1150px;margin:auto;padding:0 1em;line-height:1.4}"
    "table{border-collapse:collapse;margin:0.5em 0 1em}"
    "td,th{border:1px solid #ccc;padding:3px 6px;text-align:left;vertical-align:top}"
    "th{background:#f3f3f3}code{background:#f3f3f3;padding:0 2px}img{max-width:100%}"
    "dt{font-weight:bold}"
)


def fmt(v: Any, digits: int = 3) -> str:
    """A table cell: floats to ``digits`` decimals, NaN and None as an en dash."""
    if v is None:
        return "–"
    if isinstance(v, float):
        return "–" if v != v else f"{v:.{digits}f}"
    return str(v)


def _cell(v: Any) -> str:
    return fmt(v).replace("|", "\\|").replace("\n", " ")


def markdown_table(header: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    """A GitHub Markdown table (pipes in cells are escaped); a note instead if it has no row."""
    if not rows:
        return "*(none in this run)*"
    lines = ["| " + " | ".join(_cell(h) for h in header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(_cell(c) for c in r) + " |" for r in rows]
    return "\n".join(lines)


def render_html(markdown: str, title: str = "NASFM report") -> str:
    """The HTML page of a Markdown document (raw HTML in the source is escaped, not passed)."""
    parser = MarkdownIt("commonmark", {"html": False}).enable("table")
    body = parser.render(markdown)
    return (
        "<!doctype html><html lang='en'><head><meta charset='utf-8'>"
        f"<title>{html.escape(title)}</title><style>{_STYLE}</style></head>"
        f"<body>{body}</body></html>"
    )
