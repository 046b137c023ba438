"""A report as Markdown: ``report.md`` and its PNGs in ``report_files/`` beside it.

Tables are pipe tables (the text of each cell as in the HTML page), figures are image
links relative to the Markdown file, so the folder can be moved as a whole.
"""

import os
import pathlib
import re
from urllib.parse import quote

__all__ = ["figure_folder", "render_markdown", "write_markdown", "write_whole"]


def figure_folder(path):
    """The folder of the PNGs of the Markdown file ``path``: ``<stem>_files`` beside it."""
    path = pathlib.Path(path)
    return path.with_name(f"{path.stem}_files")


def _cell(text):
    return text.replace("|", "\\|").replace("\n", " ")


def _alt(text):
    return text.replace("\\", "\\\\").replace("[", "\\[").replace("]", "\\]").replace("\n", " ")


def _table(table):
    lines = [f"### {table.title}", "", "| " + " | ".join(_cell(h) for h in table.header) + " |",
             "|" + "---|" + "---:|" * (len(table.header) - 1)]
    for row in table.rows:
        lines.append("| " + " | ".join(_cell(c.text) for c in row) + " |")
    if table.note:
        lines += ["", table.note]
    return lines + [""]


def render_markdown(report, folder_name):
    """The Markdown text of ``report``; images are linked as ``folder_name/<id>.png``
    (percent-encoded, so that a folder name with spaces or parentheses still links)."""
    lines = [f"# {report.title}", "",
             f"Made by {report.generated} from {len(report.runs)} MCAP log(s); baseline (without "
             f"control): {report.baseline.label}. Definitions: docs/report.md and docs/metrics.md.", ""]
    run_notes = [f"{r.label}: {n}" for r in report.runs for n in r.notes]
    if run_notes:
        lines += ["## Notes", ""] + [f"- {n}" for n in run_notes] + [""]
    lines += ["## Tables", ""]
    for table in report.tables:
        lines += _table(table)
    for section in report.sections:
        lines += [f"## {section.title}", ""]
        lines += [f"- {n}" for n in section.notes] + ([""] if section.notes else [])
        for figure in section.figures:
            # (percent-encoded: a space or parenthesis in the folder's name ends a link)
            lines += [f"![{_alt(figure.title)}]({quote(folder_name)}/{quote(figure.id)}.png)", "",
                      f"*{figure.title}.* {figure.caption}", ""]
    return "\n".join(lines)


#: The PNGs a report writes into its folder (``<kind>-<number>.png``).
_FIGURE_FILE = re.compile(r"(vibration|spectrum|sweep|timeline|prediction)-[0-9]+\.png")


def write_markdown(report, path):
    """Write ``path`` and the PNGs of its figures; return ``path``.

    The folder loses the figures of an earlier report that this one does not have (a
    report of fewer runs written over one of more), so that it holds only this report's;
    other files in it stay.
    """
    path = pathlib.Path(path)
    folder = figure_folder(path)
    folder.mkdir(parents=True, exist_ok=True)
    wanted = {f"{figure.id}.png" for figure in report.figures}
    for old in folder.iterdir():
        if old.name not in wanted and _FIGURE_FILE.fullmatch(old.name) and old.is_file():
            old.unlink()
    for figure in report.figures:
        (folder / f"{figure.id}.png").write_bytes(figure.png)
    write_whole(path, render_markdown(report, folder.name))
    return path


def write_whole(path, text):
    """Write ``text`` to ``path`` whole or not at all: into a temporary file beside it, then
    renamed over it, so that a failed write (a full disk) leaves the earlier file as it was
    and no half page."""
    path = pathlib.Path(path)
    partial = path.with_name(f".{path.name}.partial")
    try:
        partial.write_text(text, encoding="utf-8")
        os.replace(partial, path)
    except BaseException:
        partial.unlink(missing_ok=True)
        raise
