"""A report as Markdown: ``report.md`` and its PNGs in ``report.md_files/`` beside it.

Tables are pipe tables (the text of each cell as in the HTML page), figures are image
links relative to the Markdown file, so the folder can be moved as a whole.
"""

import os
import pathlib
import re
import stat
from urllib.parse import quote

from cmmvib.cosim.errors import DataError

__all__ = ["STREAM_REFUSED", "figure_folder", "render_markdown", "write_markdown", "write_whole"]

#: Why a Markdown report is not written into a stream.
STREAM_REFUSED = ("no regular file (a FIFO, a terminal or /dev/stdout): a Markdown report links its "
                  "figures in a folder beside its file, which a stream has not; write it to a file, "
                  "or use --format html (one self-contained page)")


def figure_folder(path):
    """The folder of the PNGs of the Markdown file ``path``: ``<name>_files`` beside it.

    Named after the whole file name, suffix included (``x.md`` -> ``x.md_files``), so that
    two reports in one folder never share one: ``x.md`` and ``x.markdown`` (or ``x.MD``, or
    ``--format md -o x``) each have their own, and writing one leaves the other's figures
    as they are.
    """
    path = pathlib.Path(path)
    return path.with_name(f"{path.name}_files")


#: Characters that mean something inline in CommonMark / GFM wherever they stand: a
#: backslash, code, emphasis, HTML and entities, strikethrough, the table's pipe.
_INLINE = r"[\\`*<>&|~]"
#: ``_`` opens or closes emphasis unless it stands between two letters or digits
#: (``adaptive_paper`` stays as it is; ``_x_`` is escaped). A ``]`` makes a link (or, at
#: a line's start, a link definition) only before ``(``, ``[`` or ``:``: elsewhere
#: brackets stay as they are, so that units read ``[V]``, not ``\[V\]``.
_ESCAPED = re.compile(_INLINE + r"|(?<![^\W_])_|_(?![^\W_])|\](?=[(\[:])")
#: In an image's alternative text every bracket is escaped (they must balance there).
_ESCAPED_ALT = re.compile(_INLINE + r"|(?<![^\W_])_|_(?![^\W_])|[\[\]]")
#: Written as character references rather than backslash escapes: renderers that are not
#: CommonMark (Python-Markdown) show ``\<`` with its backslash, every one decodes ``&lt;``.
_ENTITIES = {"<": "&lt;", ">": "&gt;", "&": "&amp;", "~": "&#126;"}


def _text(text, line_start=False, pattern=_ESCAPED):
    r"""Plain ``text`` as Markdown inline content that shows as itself.

    Every character with an inline meaning is escaped: ``<``, ``>``, ``&`` and ``~`` as
    character references, the others with a backslash (CommonMark: a backslash before
    ASCII punctuation is that character; ``pattern`` says which, :data:`_ESCAPED_ALT` for
    an image's text). So ``<b>`` stays text, not HTML, ``*x*`` is not
    emphasis, and a backslash of the text is written ``\\``, so that it never escapes
    what follows (the text ``x\|`` was written ``x\\|``: an escaped backslash, then a live
    pipe that split the table row). Line breaks become spaces. With ``line_start`` (a
    paragraph, list item or heading) a leading block marker (``#``, ``-``, ``+``, ``1.``)
    is escaped too, and a trailing ``#`` (a heading's closing sequence).

    Every backslash escape is of a character that Python-Markdown escapes too (with its
    tables extension, ``|``): it shows any other, ``\=`` say, with its backslash. So a
    text that could underline a setext heading (``===``; ``=-=`` in Python-Markdown) has
    its leading ``=`` written ``&#61;``, and only such a text (``=x`` is no underline).
    A leading ``[`` is escaped: Python-Markdown takes ``[x\]: y`` at a line's start for a
    link definition (its pattern does not see the escape) and drops the line.
    """
    text = " ".join(str(text).splitlines())
    text = pattern.sub(lambda match: _ENTITIES.get(match.group(0), "\\" + match.group(0)), text)
    if line_start:
        text = text.lstrip()
        text = re.sub(r"^([#+\[-])", r"\\\1", text)
        text = re.sub(r"^=(?=[=-]*[ \t]*$)", "&#61;", text)
        text = re.sub(r"^([0-9]+)([.)])", r"\1\\\2", text)
        text = re.sub(r"#$", r"\\#", text)
    return text


def _table(table):
    lines = [f"### {_text(table.title, True)}", "",
             "| " + " | ".join(_text(h) for h in table.header) + " |",
             "|" + "---|" + "---:|" * (len(table.header) - 1)]
    for row in table.rows:
        lines.append("| " + " | ".join(_text(c.text) for c in row) + " |")
    if table.note:
        lines += ["", _text(table.note, True)]
    return lines + [""]


def render_markdown(report, folder_name):
    r"""The Markdown text of ``report``; images are linked as ``folder_name/<id>.png``
    (percent-encoded, so that a folder name with spaces or parentheses still links).

    Every text of the report (labels, cells, notes, titles, captions) is escaped so that
    it shows as written: a ``|``, ``\``, ``<`` or ``*`` in a run label, a parameter or an
    error message neither breaks a table row nor turns into HTML or emphasis.
    """
    lines = [f"# {_text(report.title, True)}", "",
             f"Made by {_text(report.generated)} from {len(report.runs)} MCAP log(s); baseline "
             f"(without control): {_text(report.baseline.label)}. Definitions: docs/report.md and "
             "docs/metrics.md.", ""]
    run_notes = [f"{r.label}: {n}" for r in report.runs for n in r.notes]
    if run_notes:
        lines += ["## Notes", ""] + [f"- {_text(n, True)}" for n in run_notes] + [""]
    lines += ["## Tables", ""]
    for table in report.tables:
        lines += _table(table)
    for section in report.sections:
        lines += [f"## {_text(section.title, True)}", ""]
        lines += [f"- {_text(n, True)}" for n in section.notes] + ([""] if section.notes else [])
        for figure in section.figures:
            # (percent-encoded: a space or parenthesis in the folder's name ends a link)
            lines += [f"![{_text(figure.title, pattern=_ESCAPED_ALT)}]({quote(folder_name)}/{quote(figure.id)}.png)", "",
                      f"*{_text(figure.title)}.* {_text(figure.caption)}", ""]
    return "\n".join(lines)


#: The PNGs a report writes into its folder (``<kind>-<number>.png``).
_FIGURE_FILE = re.compile(r"(vibration|spectrum|sweep|timeline|prediction)-[0-9]+\.png")


def write_markdown(report, path):
    """Write ``path`` and the PNGs of its figures; return ``path``.

    The folder loses the figures of an earlier report that this one does not have (a
    report of fewer runs written over one of more), so that it holds only this report's;
    other files in it stay. Every file is written to a temporary name first and renamed
    into place only when all are written: a write that fails (a full disk) leaves an
    earlier report, its Markdown file and its figures, as it was. Through a symbolic
    link, the files go beside the file it names (the link stays).

    Raises
    ------
    DataError
        ``path`` is no regular file (a FIFO, a terminal, ``/dev/stdout``): the text, read
        from the stream and kept anywhere, could not link figures in a folder beside it
        (they went to ``/dev/stdout_files/``).
    """
    target, in_place = _destination(path)
    if in_place:
        raise DataError(STREAM_REFUSED, file=path)
    folder = figure_folder(target)
    made = not folder.exists()
    folder.mkdir(parents=True, exist_ok=True)
    staged = [(folder / f".{figure.id}.png.partial", folder / f"{figure.id}.png", figure.png)
              for figure in report.figures]
    try:
        for partial, final, png in staged:
            partial.write_bytes(png)
            _keep_mode(partial, final)
        write_whole(target, render_markdown(report, folder.name))
    except BaseException:
        for partial, _, _ in staged:
            partial.unlink(missing_ok=True)
        if made:
            try:
                folder.rmdir()
            except OSError:
                pass
        raise
    for partial, final, _ in staged:  # (renames: no space needed)
        os.replace(partial, final)
    wanted = {final.name for _, final, _ in staged}
    for old in folder.iterdir():
        if old.name not in wanted and _FIGURE_FILE.fullmatch(old.name) and old.is_file():
            old.unlink()
    return path


def _keep_mode(partial, final):
    """Give ``partial`` the permissions of the file it will replace (a report kept private,
    0600, stays so; a new file has the umask's)."""
    try:
        mode = stat.S_IMODE(final.stat().st_mode)
    except FileNotFoundError:
        return
    os.chmod(partial, mode)


def _destination(path):
    """``(file to write, in place)``: the file a symbolic link names, or, for a file that is
    neither a regular file nor a folder (a FIFO, a terminal, ``/dev/stdout``), the file
    itself, to be written in place."""
    path = pathlib.Path(path)
    if path.exists() and not path.is_file() and not path.is_dir():
        return path, True
    return (path.resolve() if path.is_symlink() else path), False


def write_whole(path, text):
    """Write ``text`` to ``path`` whole or not at all: into a temporary file beside it, then
    renamed over it, so that a failed write (a full disk) leaves the earlier file as it was
    and no half page.

    Through a symbolic link the file it names is replaced (the link stays); a file that is
    no regular file (a FIFO, ``/dev/stdout``: a stream, which cannot be replaced) is
    written in place.
    """
    target, in_place = _destination(path)
    if in_place:
        with open(target, "w", encoding="utf-8") as stream:
            stream.write(text)
        return
    partial = target.with_name(f".{target.name}.partial")
    try:
        partial.write_text(text, encoding="utf-8")
        _keep_mode(partial, target)
        os.replace(partial, target)
    except BaseException:
        partial.unlink(missing_ok=True)
        raise
