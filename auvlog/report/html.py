"""Render a :class:`~auvlog.report.document.Report` as one self-contained HTML page (or a PDF).

The page has no external reference of any kind: the time-series figures are interactive
Bokeh plots whose JavaScript (BokehJS, about 1 MB) and data are inline
(:mod:`auvlog.report.interactive`), the other figures PNG embedded as base64 ``data:`` URIs,
the CSS is inline, fonts are the reader's system fonts. Links are in-page anchors only
(``#section``). It opens in any browser with no network; the PDF has the static figures.
"""

from __future__ import annotations

import base64
import html
import io
import textwrap
from pathlib import Path

from matplotlib.backends.backend_pdf import PdfPages
from matplotlib.figure import Figure

from auvlog.io import atomic_path
from auvlog.report.document import Notice, Report, Section, Table
from auvlog.report.figures import style
from auvlog.report.interactive import embed

PNG_DPI = 100

CSS = """
:root { --ink:#1d2329; --muted:#5f6b76; --line:#d9dee3; --bg:#f5f7f9; --card:#fff;
  --warn:#b3261e; --warnbg:#fdecea; --miss:#8a5a00; --missbg:#fff4db; --info:#24527a;
  --infobg:#e8f1fa; --ok:#1e7d4f; }
* { box-sizing: border-box; }
body { margin:0; background:var(--bg); color:var(--ink);
  font: 15px/1.45 system-ui, -apple-system, "Segoe UI", Roboto, "DejaVu Sans", sans-serif; }
main { max-width: 1080px; margin: 0 auto; padding: 20px 20px 60px; }
header h1 { font-size: 24px; margin: 6px 0 2px; }
header .sub { color: var(--muted); font-size: 13px; }
nav { display:flex; flex-wrap:wrap; gap:6px; margin:14px 0 4px; }
nav a { text-decoration:none; color:var(--ink); background:var(--card); border:1px solid var(--line);
  border-radius:14px; padding:3px 10px 3px 8px; font-size:13px; }
.dot { display:inline-block; width:9px; height:9px; border-radius:50%; margin-right:5px; }
.dot.ok { background: var(--ok); } .dot.partial { background:#d9a400; }
.dot.missing { background: var(--warn); }
.warns { display:inline-block; color:#fff; background:var(--warn); border-radius:8px;
  font-size:11px; font-weight:600; padding:0 6px; margin-left:6px; vertical-align:middle; }
section { background:var(--card); border:1px solid var(--line); border-radius:8px;
  padding: 14px 18px 16px; margin: 16px 0; }
section h2 { font-size: 19px; margin: 2px 0 8px; }
.notices { margin: 10px 0; }
.notice { border-left: 5px solid; border-radius: 4px; padding: 6px 10px; margin: 5px 0;
  font-size: 14px; }
.notice.warning { border-color: var(--warn); background: var(--warnbg); }
.notice.missing { border-color: #d9a400; background: var(--missbg); }
.notice.info { border-color: var(--info); background: var(--infobg); }
.notice b { text-transform: uppercase; font-size: 11px; letter-spacing: .05em; margin-right: 6px; }
#top-warnings { background: var(--card); border:2px solid var(--warn); border-radius: 8px;
  padding: 10px 16px; margin-top: 14px; }
#top-warnings.clean { border-color: var(--ok); }
#top-warnings h2 { font-size: 17px; margin: 2px 0 6px; }
figure { margin: 12px 0 6px; }
figure img { max-width: 100%; height: auto; display: block; border:1px solid var(--line);
  border-radius: 4px; }
figcaption { color: var(--muted); font-size: 13px; margin-top: 3px; }
table { border-collapse: collapse; margin: 8px 0 12px; font-size: 13.5px;
  font-variant-numeric: tabular-nums; }
caption { caption-side: top; text-align: left; color: var(--muted); font-size: 13px;
  padding-bottom: 3px; }
th, td { border-bottom: 1px solid var(--line); padding: 3px 10px; text-align: left;
  vertical-align: top; }
th { background: #eef1f4; font-weight: 600; }
td.num { text-align: right; }
td.best { font-weight: 700; background: #e6f4ee; }
.kv td:first-child { color: var(--muted); white-space: nowrap; }
.row { display: flex; gap: 18px; flex-wrap: wrap; align-items: flex-start; }
.row > div { flex: 1 1 420px; min-width: 0; }
p { margin: 6px 0; }
footer { color: var(--muted); font-size: 12px; margin-top: 20px; }
details > summary { cursor: pointer; color: var(--muted); font-size: 13px; margin: 6px 0; }
.plot { margin: 12px 0 6px; min-height: 120px; }
"""


def figure_png(fig: Figure, dpi: int = PNG_DPI) -> bytes:
    """PNG bytes of a figure (no software/URL metadata chunk)."""
    buf = io.BytesIO()
    with style():
        fig.savefig(buf, format="png", dpi=dpi, metadata={"Software": None})
    return buf.getvalue()


def _e(s: object) -> str:
    return html.escape(str(s), quote=True)


def _is_num(cell: str) -> bool:
    c = cell.replace(",", "").replace("%", "").replace("–", "").strip()
    try:
        float(c)
    except ValueError:
        return False
    return True


def render_table(t: Table) -> str:
    """One table; key-value tables (two columns, empty header) get the compact style; a
    ``collapsed`` one is folded under its caption (``<details>``, no script)."""
    kv = len(t.columns) == 2 and not any(t.columns)
    out = [f'<table class="{"kv" if kv else "grid"}">']
    if t.collapsed:
        out.insert(0, f"<details><summary>{_e(t.caption)} ({len(t.rows):,} rows)</summary>")
    elif t.caption:
        out.append(f"<caption>{_e(t.caption)}</caption>")
    if not kv:
        out.append("<thead><tr>" + "".join(f"<th>{_e(c)}</th>" for c in t.columns)
                   + "</tr></thead>")
    out.append("<tbody>")
    for r, row in enumerate(t.rows):
        cells = []
        for c, cell in enumerate(row):
            cls = []
            if c > 0 and _is_num(cell):
                cls.append("num")
            if (r, c) in t.highlight:
                cls.append("best")
            attr = f' class="{" ".join(cls)}"' if cls else ""
            cells.append(f"<td{attr}>{_e(cell)}</td>")
        out.append("<tr>" + "".join(cells) + "</tr>")
    out.append("</tbody></table>" + ("</details>" if t.collapsed else ""))
    return "".join(out)


def render_notice(n: Notice) -> str:
    label = {"warning": "warning", "missing": "not available", "info": "note"}[n.level]
    return f'<div class="notice {n.level}"><b>{label}</b>{_e(n.message)}</div>'


def _warning_badge(s: Section) -> str:
    """The count of the section's warnings beside its title (a complete section can have
    some: its dot says what it had, the badge what to read), or nothing."""
    n = sum(note.level == "warning" for note in s.notes)
    return f'<span class="warns" title="{n} warning(s)">{n}</span>' if n else ""


def render_section(s: Section, plots: dict[int, str] | None = None) -> str:
    """One section; ``plots`` maps ``id(figure.interactive)`` to its embedded ``<div>``,
    shown instead of the PNG."""
    out = [f'<section id="{_e(s.key)}"><h2><span class="dot {s.status}"></span>{_e(s.title)}'
           f"{_warning_badge(s)}</h2>"]
    if s.notes:
        out.append('<div class="notices">' + "".join(render_notice(n) for n in s.notes)
                   + "</div>")
    out += [f"<p>{_e(p)}</p>" for p in s.text]
    figs_html = []
    for f in s.figures:
        if plots and id(f.interactive) in plots:
            figs_html.append(f'<figure class="plot">{plots[id(f.interactive)]}'
                             f"<figcaption>{_e(f.caption)} Wheel: zoom; drag: pan; legend: "
                             "hide a line.</figcaption></figure>")
            continue
        data = base64.b64encode(figure_png(f.figure)).decode("ascii")
        figs_html.append(f'<figure><img alt="{_e(f.caption)}" src="data:image/png;base64,'
                         f'{data}"><figcaption>{_e(f.caption)}</figcaption></figure>')
    tables_html = [render_table(t) for t in s.tables]
    if s.key == "summary" and figs_html:
        # The track beside the mission table, the rest below.
        out.append(f'<div class="row"><div>{tables_html[0] if tables_html else ""}</div>'
                   f'<div>{figs_html[0]}</div></div>')
        out += tables_html[1:] + figs_html[1:]
    else:
        out += figs_html + tables_html
    out.append("</section>")
    return "\n".join(out)


def render_html(report: Report) -> str:
    """The whole page as a string."""
    warnings = [n for n in report.warnings if n.level == "warning"]
    missing = [n for n in report.warnings if n.level == "missing"]
    if warnings or missing:
        top = (f'<div id="top-warnings"><h2>{len(warnings)} warning(s), {len(missing)} '
               "input(s) missing</h2>" + "".join(render_notice(n) for n in warnings + missing)
               + "</div>")
    else:
        top = ('<div id="top-warnings" class="clean"><h2>No warnings</h2>'
               "<p>Every section had what it needed.</p></div>")
    nav = "".join(f'<a href="#{_e(s.key)}"><span class="dot {s.status}"></span>{_e(s.title)}'
                  f"{_warning_badge(s)}</a>" for s in report.sections)
    meta = report.metadata
    sub = (f"generated {_e(report.generated_utc)} by auvlog {_e(meta.get('auvlog_version', ''))}"
           f" · vehicle {_e(meta.get('vehicle', ''))}"
           + (f" · estimates: {_e(meta['estimates'])}" if meta.get("estimates") else ""))
    interactive = [f.interactive for s in report.sections for f in s.figures
                   if f.interactive is not None]
    script, divs = embed(interactive)
    plots = {id(p): d for p, d in zip(interactive, divs, strict=True)}
    body = "\n".join(render_section(s, plots) for s in report.sections)
    head = "\n".join([
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        '<meta name="viewport" content="width=device-width, initial-scale=1">',
        f'<meta name="generator" content="auvlog {_e(meta.get("auvlog_version", ""))}">',
        f"<title>{_e(report.title)}</title>",
        f"<style>{CSS}</style></head>",
        "<body><main>",
        f'<header><h1>{_e(report.title)}</h1><div class="sub">{sub}</div></header>',
        top,
        f"<nav>{nav}</nav>",
    ])
    return head + "\n" + body + (
        "\n<footer>Green dot: section complete; amber: some inputs missing; red: not "
        "available; a red number: the section's warnings. Times in s since the log start; "
        "SI units, angles in degrees.</footer>"
        "\n</main>\n" + script + "\n</body></html>\n")


def _text_page(title: str, lines: list[str]) -> Figure:
    fig = Figure(figsize=(8.27, 11.69))
    fig.text(0.07, 0.95, title, fontsize=15, fontweight="bold", va="top")
    wrapped: list[str] = []
    for line in lines:
        wrapped += textwrap.wrap(line, 100) or [""]
    fig.text(0.07, 0.91, "\n".join(wrapped[:90]), fontsize=7.5, va="top", family="monospace")
    return fig


def _table_lines(t: Table) -> list[str]:
    widths = [max(len(str(c)), *(len(r[j]) for r in t.rows)) if t.rows else len(str(c))
              for j, c in enumerate(t.columns)]
    lines = [t.caption] if t.caption else []
    if any(t.columns):
        lines.append("  ".join(str(c).ljust(w) for c, w in zip(t.columns, widths, strict=True)))
    for r in t.rows:
        lines.append("  ".join(c.ljust(w) for c, w in zip(r, widths, strict=False)))
    return [*lines, ""]


def write_pdf(report: Report, path: str | Path) -> None:
    """A PDF: a page of warnings, then per section a text page and its figures."""
    label = {"warning": "WARNING", "missing": "NOT AVAILABLE", "info": "note"}
    with style(), PdfPages(path) as pdf:
        first = [f"{label[n.level]}: {n.message}" for n in report.warnings] or ["No warnings."]
        pdf.savefig(_text_page(report.title, [f"generated {report.generated_utc}", "", *first]))
        for s in report.sections:
            lines = [f"[{label[n.level]}] {n.message}" for n in s.notes] + [""] + s.text + [""]
            for t in s.tables:
                lines += _table_lines(t)
            pdf.savefig(_text_page(s.title, lines))
            for f in s.figures:
                pdf.savefig(f.figure)


def write_report(report: Report, out: str | Path, format: str = "html") -> Path:
    """Write ``report`` to ``out`` atomically as ``"html"`` (one self-contained page) or
    ``"pdf"`` (matplotlib, one page per figure after a text page per section)."""
    out = Path(out)
    if format == "html":
        text = render_html(report)
        with atomic_path(out) as tmp:
            tmp.write_text(text, encoding="utf-8")
        return out
    if format == "pdf":
        with atomic_path(out) as tmp:
            write_pdf(report, tmp)
        return out
    raise ValueError(f"unknown report format {format!r}: expected 'html' or 'pdf'")
