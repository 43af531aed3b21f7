"""``reports/index.html``: the report's front page as one page a browser reads offline.

:func:`engage.report.index.build_index` writes ``reports/index.md`` and then, from the same text,
``reports/index.html`` (:func:`write_index_html`): the Markdown rendered by mistune (the renderer
nbconvert itself uses) with its tables, the figures as ``<img>`` of the PNG files beside it, the
links to every notebook's ipynb and HTML, and a stylesheet inline. It names no network resource
-- no script, font or stylesheet from a CDN -- so it reads the same with the network off; a
test loads it in headless Chromium and checks that every image loads, every link resolves and no
request leaves the machine.

Example:
    >>> page = render_index_html(chr(10).join(["# Title", "", "| a | b |", "|---|---|",
    ...                                         "| 1 | < 2 |"]))
    >>> "<table>" in page, "&lt; 2" in page, "http" in page
    (True, True, False)
"""

from __future__ import annotations

import html
import re
from pathlib import Path

import mistune

from engage.system.files import atomic_write

__all__ = ["external_references", "render_index_html", "write_index_html"]

_STYLE = """
body { font-family: system-ui, -apple-system, "Segoe UI", sans-serif; margin: 2rem auto;
       max-width: 75rem; padding: 0 1rem; line-height: 1.45; color: #1a1a1a; }
h1, h2, h3 { line-height: 1.2; }
h2 { margin-top: 2.2rem; border-bottom: 1px solid #ddd; padding-bottom: 0.2rem; }
table { border-collapse: collapse; display: block; overflow-x: auto; font-size: 0.85rem;
        margin: 1rem 0; }
th, td { border: 1px solid #ccc; padding: 0.25rem 0.5rem; vertical-align: top; }
th { background: #f3f3f3; text-align: left; }
tr:nth-child(even) td { background: #fafafa; }
img { max-width: 100%; height: auto; border: 1px solid #eee; }
code { background: #f3f3f3; padding: 0 0.2rem; }
"""

_PAGE = """<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>{title}</title>
<style>{style}</style>
</head>
<body>
{body}
</body>
</html>
"""

#: ``src``/``href`` values that would make a browser leave the machine (or run script).
_EXTERNAL = re.compile(r"""(?:src|href)\s*=\s*["']?\s*(?:[a-z][a-z0-9+.-]*:|//)""", re.I)


def render_index_html(markdown_text: str, title: str = "engage report") -> str:
    """The front page's Markdown as a standalone HTML page.

    Raw HTML in the Markdown is escaped (a cell reading ``< 30 days`` stays text), tables are
    rendered, relative links and images stay relative to the page.

    Args:
        markdown_text: ``reports/index.md``'s text.
        title: The page's ``<title>``.

    Returns:
        The page (UTF-8 text), with no reference outside its folder.
    """
    render = mistune.create_markdown(escape=True, plugins=["table"])
    body = render(markdown_text)
    return _PAGE.format(title=html.escape(title), style=_STYLE, body=body)


def external_references(page: str) -> list[str]:
    """Every ``src=`` or ``href=`` of ``page`` that would leave the report's folder.

    That is one naming a scheme (``http:``, ``data:``, ``javascript:``...) or a
    protocol-relative ``//host``.

    Example:
        >>> external_references('<img src="figures/a.png"><a href="https://x.org">x</a>')
        ['href="https:']
    """
    return [m.group(0) for m in _EXTERNAL.finditer(page)]


def write_index_html(root: str | Path) -> Path:
    """Write ``root / "index.html"`` from ``root / "index.md"``; returns its path.

    Raises:
        FileNotFoundError: ``index.md`` is missing.
        ValueError: The page would reference something outside its folder (a scheme such as
            ``https:``); nothing is written.
    """
    root = Path(root)
    page = render_index_html((root / "index.md").read_text(encoding="utf-8"))
    leaks = external_references(page)
    if leaks:
        raise ValueError(f"{root / 'index.html'}: would load from outside the report: {leaks}")
    path = root / "index.html"
    atomic_write(path, page.encode("utf-8"))
    return path
