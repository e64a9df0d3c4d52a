"""`report.html` beside `report.md`: the same report as one self-contained page (every figure
embedded as a data URI, the style inline), for a person who would rather open a file in a
browser than read Markdown. Rendered by markdown-it-py (CommonMark with tables); raw HTML in
the Markdown is not passed through."""

from __future__ import annotations

import base64
import html
import mimetypes
from pathlib import Path

from markdown_it import MarkdownIt
from markdown_it.token import Token

_STYLE = """
body { font: 15px/1.5 system-ui, sans-serif; max-width: 72rem; margin: 2rem auto;
       padding: 0 1rem; color: #1b1f24; }
h1, h2, h3 { line-height: 1.25; margin-top: 2rem; }
table { border-collapse: collapse; margin: 1rem 0; font-size: 13px; }
th, td { border: 1px solid #d0d7de; padding: 0.3rem 0.6rem; text-align: left; }
th { background: #f6f8fa; }
tr:nth-child(even) td { background: #fafbfc; }
td:not(:first-child) { font-variant-numeric: tabular-nums; }
img { max-width: 100%; height: auto; display: block; margin: 0.5rem 0; }
code { background: #f6f8fa; padding: 0.1rem 0.3rem; border-radius: 3px; }
blockquote { color: #57606a; border-left: 3px solid #d0d7de; margin: 0.5rem 0;
             padding-left: 1rem; }
"""


def write_html(markdown_path: Path) -> Path:
    """Writes `report.html` (the same stem) beside `markdown_path`; returns its path. A figure
    the Markdown names but that is missing stays a link, with its alt text."""
    md = MarkdownIt("commonmark", {"html": False}).enable("table")
    tokens = md.parse(markdown_path.read_text(encoding="utf-8"))
    base = markdown_path.parent
    for token in tokens:
        for child in token.children or ():
            if child.type == "image":
                _embed(child, base)
    title = next(
        (tokens[i + 1].content for i, t in enumerate(tokens) if t.type == "heading_open"),
        markdown_path.stem,
    )
    body = md.renderer.render(tokens, md.options, {})
    page = (
        '<!doctype html>\n<html lang="en"><head><meta charset="utf-8">'
        f"<title>{html.escape(title)}</title><style>{_STYLE}</style></head>\n"
        f"<body>\n{body}</body></html>\n"
    )
    out = markdown_path.with_suffix(".html")
    out.write_text(page, encoding="utf-8")
    return out


def _embed(image: Token, base: Path) -> None:
    """The image's `src` as a data URI of the file it names (relative to the report)."""
    src = str(image.attrGet("src") or "")
    path = base / src
    if "://" in src or not path.is_file():
        return
    kind = mimetypes.guess_type(path.name)[0] or "application/octet-stream"
    data = base64.b64encode(path.read_bytes()).decode("ascii")
    image.attrSet("src", f"data:{kind};base64,{data}")
