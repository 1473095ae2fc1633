"""The site's page shell and tables: inline CSS and one inline script (column sorting), nothing fetched.

A table whose header cells carry ``data-sort`` sorts by that column when the header is clicked
(again: the other way); a cell's ``data-value`` is the number it sorts by (the text shows it rounded,
with its confidence interval), cells without one sort as text, ``nan`` last.
"""

from __future__ import annotations

import html
import math
from collections.abc import Sequence

__all__ = ["page", "table", "esc", "num_cell", "interval_cell", "link"]

_CSS = """
body{font:14px/1.45 system-ui,-apple-system,"Segoe UI",sans-serif;margin:0 auto;max-width:1180px;padding:0 18px 40px;color:#222}
header{border-bottom:1px solid #ccc;margin-bottom:14px;padding:10px 0}header a{margin-right:14px}
h1{font-size:22px}h2{font-size:17px;margin-top:26px}table{border-collapse:collapse;margin:8px 0;font-size:13px}
th,td{border-bottom:1px solid #e2e2e2;padding:3px 8px;text-align:right;white-space:nowrap}
th:first-child,td:first-child,td.t,th.t{text-align:left}th{background:#f4f4f4;position:sticky;top:0}
th[data-sort]{cursor:pointer}th[data-sort]:after{content:" \\2195";color:#999}
th.asc:after{content:" \\2191";color:#000}th.desc:after{content:" \\2193";color:#000}
.ci{color:#777;font-size:11px}.sw{display:inline-block;width:10px;height:10px;border-radius:2px;margin-right:5px}
img{max-width:100%;border:1px solid #eee}code{background:#f4f4f4;padding:0 3px}.note{color:#555}
"""

_JS = """
document.querySelectorAll("table").forEach(function(tb){
  tb.querySelectorAll("th[data-sort]").forEach(function(th, _){
    th.addEventListener("click", function(){
      var col = Array.prototype.indexOf.call(th.parentNode.children, th);
      var asc = !th.classList.contains("asc");
      tb.querySelectorAll("th").forEach(function(h){h.classList.remove("asc","desc");});
      th.classList.add(asc ? "asc" : "desc");
      var body = tb.tBodies[0], rows = Array.prototype.slice.call(body.rows);
      function key(r){var c = r.cells[col], v = c.getAttribute("data-value");
        if (v === null) return c.textContent.trim().toLowerCase();
        var x = parseFloat(v); return isNaN(x) ? null : x;}
      rows.sort(function(a, b){var x = key(a), y = key(b);
        if (x === null) return 1; if (y === null) return -1;
        var o = (x < y) ? -1 : (x > y) ? 1 : 0; return asc ? o : -o;});
      rows.forEach(function(r){body.appendChild(r);});
    });
  });
});
"""


def esc(x: object) -> str:
    return html.escape(str(x), quote=True)


def link(href: str, text: str) -> str:
    return f'<a href="{esc(href)}">{esc(text)}</a>'


def num_cell(x: float, fmt: str = ".3g", ci: float | None = None) -> str:
    """A numeric cell that sorts by ``x``; ``ci`` the half-width of its 95 % interval, shown beside it."""
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return '<td data-value="nan">—</td>'
    text = "∞" if math.isinf(x) else format(x, fmt)
    extra = f' <span class="ci">± {format(ci, fmt)}</span>' if ci is not None and math.isfinite(ci) else ""
    return f'<td data-value="{x!r}">{esc(text)}{extra}</td>'


def interval_cell(x: float, low: float, high: float, fmt: str = ".3f") -> str:
    """A numeric cell that sorts by ``x``, with its 95 % interval ``[low, high]`` beside it."""
    if x is None or not math.isfinite(x):
        return num_cell(math.nan)
    extra = (f' <span class="ci">[{format(low, fmt)}, {format(high, fmt)}]</span>'
             if math.isfinite(low) and math.isfinite(high) else "")
    return f'<td data-value="{x!r}">{esc(format(x, fmt))}{extra}</td>'


def table(head: Sequence[str], rows: Sequence[Sequence[str]], table_id: str = "", sortable: bool = True) -> str:
    """A table; ``rows`` hold ready cells (``<td>...</td>``)."""
    attr = ' data-sort="1"' if sortable else ""
    ths = "".join(f'<th{attr}>{esc(h)}</th>' for h in head)
    body = "".join("<tr>" + "".join(r) + "</tr>" for r in rows)
    ident = f' id="{esc(table_id)}"' if table_id else ""
    return f"<table{ident}><thead><tr>{ths}</tr></thead><tbody>{body}</tbody></table>"


def page(title: str, body: str, root: str = "") -> str:
    """A whole HTML page; ``root`` the relative path to the site's top (``""`` or ``"../"``)."""
    nav = (f'<header><a href="{root}index.html">leaderboard</a><a href="{root}controllers.html">controllers</a>'
           f'<a href="{root}scenarios.html">scenarios</a></header>')
    return (f'<!doctype html><html lang="en"><head><meta charset="utf-8"><title>{esc(title)}</title>'
            f'<meta name="viewport" content="width=device-width, initial-scale=1">'
            f'<link rel="icon" href="data:,"><style>{_CSS}</style></head>'
            f'<body>{nav}<h1>{esc(title)}</h1>{body}<script>{_JS}</script></body></html>')
