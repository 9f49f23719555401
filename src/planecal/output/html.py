"""HTML building blocks shared by the calibration report and the paper page.

Pure string functions: escaping, numbers, tables in horizontal-scroll wrappers, embedded
PNGs, JSON safe inside ``<script>``, and the page frame (viewport meta tag, the style
sheet). Nothing here fetches anything: pages made from these blocks work offline.
"""

from __future__ import annotations

import base64
import html
import json
import math
from typing import Any

CSS = """
*{box-sizing:border-box}
html{-webkit-text-size-adjust:100%;text-size-adjust:100%}
body{font-family:DejaVu Sans,Helvetica,Arial,sans-serif;margin:0 auto;max-width:1100px;
padding:10px 16px 40px;color:#222;line-height:1.4}
p,li,h1,h2,h3,dd,dt,figcaption,summary{overflow-wrap:break-word}
h1{font-size:1.45em;margin:.3em 0 .1em}
h2{font-size:1.15em;border-bottom:1px solid #bbb;margin-top:1.6em}
h3{font-size:1em;margin:1.1em 0 .3em}
.scroll{overflow-x:auto;max-width:100%;-webkit-overflow-scrolling:touch}
table{border-collapse:collapse;font-size:.88em;margin:.4em 0}
th,td{border:1px solid #ccc;padding:2px 8px;text-align:right;vertical-align:top;
white-space:nowrap}
th{background:#eee}
td.l,th.l{text-align:left;white-space:normal;min-width:6em}
td.t{text-align:left;white-space:normal;min-width:12em;max-width:40em}
table.kv th{text-align:left;white-space:normal;font-weight:normal;background:#f4f4f4;
width:38%;min-width:9em}
table.kv td{text-align:left;white-space:normal}
code{font-size:.92em;overflow-wrap:anywhere}
pre{background:#f5f5f5;padding:8px;white-space:pre-wrap;word-break:break-all;font-size:.85em}
.ok{color:#176117;font-weight:bold}.bad{color:#a01010;font-weight:bold}
.neutral{color:#5a4a00;font-weight:bold}
.warn{background:#fff4d6;border-left:4px solid #e0a000;padding:4px 8px;margin:4px 0}
img{max-width:100%;height:auto;border:1px solid #ddd;margin:4px 0}
.figs{display:flex;flex-wrap:wrap;gap:12px;align-items:flex-start}
.figs img{max-width:min(100%,520px)}
.muted{color:#666;font-size:.85em}
.mark{display:inline-block;padding:0 4px;border-radius:3px;font-size:.85em;
background:#eef;color:#224}
.mark.nd{background:#fde8d8;color:#7a2a00}
section#verdict{border:2px solid #888;border-radius:6px;padding:2px 14px 8px;
margin:12px 0 8px}
section#verdict h2{border:0;margin-top:.5em}
section#verdict.v-ok{border-color:#2a7a2a;background:#f3faf3}
section#verdict.v-warn{border-color:#c08a00;background:#fffaf0}
section#verdict.v-bad{border-color:#a01010;background:#fdf3f3}
.decision{font-size:1.35em;font-weight:bold;margin:.2em 0}
canvas{display:block;border:1px solid #ddd;cursor:grab;touch-action:pan-y;width:100%;
max-width:100%}
canvas:focus{outline:2px solid #4a7fd4}
.panels{display:flex;flex-wrap:wrap;gap:10px}
.panels figure{margin:0;flex:1 1 160px;max-width:340px}
.panels canvas{cursor:default;touch-action:auto}
.colorbar{height:12px;max-width:260px;border:1px solid #ccc;
background:linear-gradient(to right,#0000ff,#ffffff,#ff0000)}
.cb{display:flex;flex-wrap:wrap;align-items:center;gap:4px 10px;font-size:.85em;
margin:4px 0}
.cb .colorbar{flex:0 1 220px;width:220px}
figcaption{font-size:.85em;color:#444}
@media (max-width:560px){body{padding:8px 10px 30px}
table.kv,table.kv tbody,table.kv tr,table.kv th,table.kv td{display:block;width:auto}
table.kv th{border-bottom:0;min-width:0}table.kv tr{margin-bottom:4px}
.decision{font-size:1.2em}}
"""
"""The style sheet: fits a 400 px wide screen without sideways scrolling (tables scroll
inside their own wrapper, figures keep their aspect ratio)."""


def esc(x: object) -> str:
    """``x`` as escaped HTML text."""
    return html.escape(str(x))


def num(v: Any, fmt: str = ".4f") -> str:
    """A RESULT.json number as text: an en dash for None or non-finite, never -0.0000."""
    if isinstance(v, bool):
        return esc(v)
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "&ndash;"
    try:
        text = format(float(v), fmt)
    except (TypeError, ValueError):
        return esc(v)
    try:
        zero = float(text.rstrip("%")) == 0
    except ValueError:
        zero = False
    return text[1:] if text.startswith("-") and zero else text


def finite(v: Any) -> bool:
    """Is ``v`` a finite number (not a bool)?"""
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


def table(items: list[list[str]], header: list[str] | None = None, cls: str = "",
          left: int = 1) -> str:
    """An HTML table in a horizontal-scroll wrapper; cells are HTML already. The first
    ``left`` columns are left-aligned text."""
    def cell(tag: str, i: int, c: str) -> str:
        return f'<{tag} class="{"l" if i < left else ""}">{c}</{tag}>'

    head = ("<tr>" + "".join(cell("th", i, h) for i, h in enumerate(header)) + "</tr>"
            if header else "")
    body = "".join("<tr>" + "".join(cell("td", i, c) for i, c in enumerate(r)) + "</tr>"
                   for r in items)
    attr = f' class="{cls}"' if cls else ""
    return f'<div class="scroll"><table{attr}>{head}{body}</table></div>'


def kv_table(items: list[tuple[str, str]]) -> str:
    """A two-column key / value table (keys and values are HTML)."""
    body = "".join(f"<tr><th>{k}</th><td>{v}</td></tr>" for k, v in items)
    return f'<div class="scroll"><table class="kv">{body}</table></div>'


def png(images: dict[str, bytes], name: str, alt: str) -> str:
    """The PNG ``images[name]`` embedded as a data URI, or a note that it is missing."""
    data = images.get(name)
    if data is None:
        return f'<p class="muted">({esc(alt)}: not available in this result)</p>'
    b64 = base64.b64encode(data).decode("ascii")
    return f'<img alt="{esc(alt)}" src="data:image/png;base64,{b64}">'


def json_script(obj: object) -> str:
    """JSON safe inside a <script> element (no '<', '>' or '&' left to end it)."""
    text = json.dumps(obj, allow_nan=False, default=str)
    return text.replace("<", "\\u003c").replace(">", "\\u003e").replace("&", "\\u0026")


def page(title: str, body: list[str], css: str = "") -> str:
    """A whole HTML document: UTF-8, the viewport meta tag, the style sheet, ``body``."""
    return "\n".join([
        "<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>",
        "<meta name='viewport' content='width=device-width, initial-scale=1'>",
        f"<title>{esc(title)}</title><style>{CSS}{css}</style>",
        "</head><body>", *body, "</body></html>\n"])
