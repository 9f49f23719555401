"""HTML of the Markdown that planecal writes itself (the paper reproduction's index.md).

Not a general Markdown parser: the subset ``paper_report.render`` produces, i.e. ``#`` and
``##`` headings, paragraphs, ``- `` lists, pipe tables with a ``|---|`` rule, images
``![alt](file.png)`` alone on a line, and inline ``**bold**`` and `` `code` ``. Text is
escaped first; images are embedded from ``images`` (file name -> PNG bytes), so the page
needs no other file. Each ``##`` heading opens a ``<section>``.
"""

from __future__ import annotations

import re

from planecal.output.html import esc, png, table

_IMAGE = re.compile(r"^!\[(?P<alt>[^\]]*)\]\((?P<src>[^)\s]+)\)$")


def _inline(text: str) -> str:
    out = esc(text)
    out = re.sub(r"\*\*(.+?)\*\*", r"<b>\1</b>", out)
    return re.sub(r"`([^`]+)`", r"<code>\1</code>", out)


def _slug(text: str) -> str:
    return re.sub(r"[^a-z0-9]+", "-", text.lower()).strip("-")[:48] or "section"


def _cells(line: str) -> list[str]:
    return [c.strip() for c in line.strip().strip("|").split("|")]


def markdown_html(text: str, images: dict[str, bytes]) -> str:
    """The HTML body of ``text`` (the Markdown subset above)."""
    blocks = re.split(r"\n\s*\n", text.strip())
    out: list[str] = []
    open_section = False
    for block in blocks:
        lines = block.strip().splitlines()
        first = lines[0]
        if first.startswith("## "):
            if open_section:
                out.append("</section>")
            title = first[3:].strip()
            out.append(f'<section id="{_slug(title)}"><h2>{_inline(title)}</h2>')
            open_section = True
            lines = lines[1:]
        elif first.startswith("# "):
            out.append(f"<h1>{_inline(first[2:].strip())}</h1>")
            lines = lines[1:]
        if not lines:
            continue
        if all(ln.startswith("|") for ln in lines) and len(lines) >= 2 and set(
                lines[1].replace("|", "").strip()) <= set("-: "):
            head = [_inline(c) for c in _cells(lines[0])]
            rows = [[_inline(c) for c in _cells(ln)] for ln in lines[2:]]
            out.append(table(rows, head))
        elif all(ln.startswith("- ") for ln in lines):
            out.append("<ul>" + "".join(f"<li>{_inline(ln[2:])}</li>" for ln in lines)
                       + "</ul>")
        elif len(lines) == 1 and _IMAGE.match(lines[0].strip()):
            m = _IMAGE.match(lines[0].strip())
            assert m is not None
            out.append(png(images, m.group("src").removesuffix(".png"), m.group("alt")))
        else:
            out.append(f"<p>{_inline(' '.join(ln.strip() for ln in lines))}</p>")
    if open_section:
        out.append("</section>")
    return "\n".join(out)
