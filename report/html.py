"""One self-contained HTML page of a report: inline CSS, figures as base64 PNG data URIs.

The page references nothing outside itself (no scripts, fonts, style sheets or image
files; links are to anchors in the page), so it opens offline and can be mailed. It is also well-formed XML (every tag
closed, text escaped), so ``xml.etree`` parses it as well as a browser does. Numeric
table cells carry their exact value and meaning as ``data-value``, ``data-metric``,
``data-label``, ``data-run`` and ``data-event`` attributes.
"""

import base64
import html
import re

__all__ = ["CSS", "render_html"]

#: What XML 1.0 (and HTML as text) does not allow even as a character reference: the C0
#: controls but tab, line feed and carriage return, the surrogates and U+FFFE / U+FFFF.
_NOT_XML = re.compile("[\x00-\x08\x0b\x0c\x0e-\x1f\ud800-\udfff\ufffe\uffff]")


def escape(text):
    """`text` escaped for the page; a character XML cannot hold is shown as its code
    (``\\x07``), so that a label or an error that holds one still gives a well-formed page."""
    return html.escape(_NOT_XML.sub(lambda m: f"\\x{ord(m.group()):02x}" if ord(m.group()) < 0x100
                                    else f"\\u{ord(m.group()):04x}", str(text)))


#: The page's style sheet (inline).
CSS = """
body { font-family: system-ui, -apple-system, "Segoe UI", Roboto, sans-serif; margin: 1.5em auto;
       max-width: 1200px; padding: 0 1em; color: #222; }
h1 { font-size: 1.5em; } h2 { font-size: 1.2em; margin-top: 1.8em; border-bottom: 1px solid #ccc; }
h3 { font-size: 1.05em; }
table { border-collapse: collapse; margin: 0.6em 0; font-size: 0.85em; }
th, td { border: 1px solid #ccc; padding: 0.2em 0.5em; }
th { background: #f0f0f0; } td.num { text-align: right; font-variant-numeric: tabular-nums; }
tr.baseline td { background: #f7f7e8; }
.scroll { overflow-x: auto; }
p.note { font-size: 0.85em; color: #555; margin-top: 0.2em; }
.notes { background: #fff6e0; border: 1px solid #e8c66a; padding: 0.4em 1em; }
figure { margin: 1em 0; } figure img { max-width: 100%; height: auto; border: 1px solid #eee; }
figcaption { font-size: 0.85em; color: #444; }
nav { font-size: 0.85em; line-height: 1.6; }
"""


def _table(table, baseline_label):
    out = [f'<h3 id="{escape(table.id)}">{escape(table.title)}</h3>', '<div class="scroll">',
           f'<table id="table-{escape(table.id)}">', "<thead><tr>"]
    out += [f"<th>{escape(h)}</th>" for h in table.header]
    out.append("</tr></thead><tbody>")
    for row in table.rows:
        # (the runs table names the baseline "<label> (baseline)"; a label may hold " (")
        is_baseline = bool(row) and row[0].text in (baseline_label, f"{baseline_label} (baseline)")
        out.append('<tr class="baseline">' if is_baseline else "<tr>")
        for k, cell in enumerate(row):
            if k == 0:
                out.append(f"<th>{escape(cell.text)}</th>")
                continue
            attrs = ""
            if cell.metric:
                attrs = (f' class="num" data-metric="{escape(cell.metric)}" data-label="{escape(cell.label)}"'
                         f' data-run="{escape(cell.run)}"')
                if cell.event is not None:
                    attrs += f' data-event="{cell.event}"'
                if cell.value is not None:
                    attrs += f' data-value="{float(cell.value)!r}"'
            out.append(f"<td{attrs}>{escape(cell.text)}</td>")
        out.append("</tr>")
    out.append("</tbody></table></div>")
    if table.note:
        out.append(f'<p class="note">{escape(table.note)}</p>')
    return out


def _figure(figure):
    data = base64.b64encode(figure.png).decode("ascii")
    return [f'<figure id="{escape(figure.id)}">',
            f'<img src="data:image/png;base64,{data}" alt="{escape(figure.title)}"/>',
            f"<figcaption><b>{escape(figure.title)}.</b> {escape(figure.caption)}</figcaption>",
            "</figure>"]


def _notes(items):
    if not items:
        return []
    return ['<div class="notes"><ul>'] + [f"<li>{escape(n)}</li>" for n in items] + ["</ul></div>"]


def _contents(report):
    out = ['<nav><b>Contents:</b> <a href="#tables">Tables</a> (']
    out.append(", ".join(f'<a href="#{escape(t.id)}">{escape(t.title)}</a>' for t in report.tables))
    out.append(")")
    for number, section in enumerate(report.sections, start=1):
        out.append(f' · <a href="#section-{number}">{escape(section.title)}</a>')
    return out + ["</nav>"]


def render_html(report):
    """The page of ``report`` (:class:`cmmvib.report.document.Report`) as a string."""
    out = ["<!DOCTYPE html>", '<html lang="en">', "<head>", '<meta charset="utf-8"/>',
           f"<title>{escape(report.title)}</title>", f"<style>{CSS}</style>", "</head>", "<body>",
           f"<h1>{escape(report.title)}</h1>",
           f'<p class="note">Made by {escape(report.generated)} from {len(report.runs)} MCAP log(s); '
           f"baseline (without control): {escape(report.baseline.label)}. Definitions: "
           "docs/report.md and docs/metrics.md.</p>"]
    run_notes = [f"{r.label}: {n}" for r in report.runs for n in r.notes]
    if run_notes:
        out.append("<h2>Notes</h2>")
        out += _notes(run_notes)
    out += _contents(report)
    out.append('<h2 id="tables">Tables</h2>')
    for table in report.tables:
        out += _table(table, report.baseline.label)
    for number, section in enumerate(report.sections, start=1):
        out.append(f'<h2 id="section-{number}">{escape(section.title)}</h2>')
        out += _notes(section.notes)
        for figure in section.figures:
            out += _figure(figure)
    out += ["</body>", "</html>", ""]
    return "\n".join(out)
