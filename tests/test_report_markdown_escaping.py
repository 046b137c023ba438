"""Markdown output: every text of the report shows as written (CommonMark / GFM escaping);
and the HTML page of the same texts.

The review's finding: cells escaped only ``|``, so a backslash before a pipe in a label,
a parameter or an error message (``x\\|y`` written ``x\\\\|y``: an escaped backslash, then a
live pipe) split the table row (Python-Markdown shifted the cells, mistune dropped the
table), ``<b>`` in a label went into the rendered page as HTML, and ``*x*`` became
emphasis. The check reads the Markdown as CommonMark does: a backslash before ASCII
punctuation, or a character reference, is that character; nothing else is an escape.
A backslash escape must also be one Python-Markdown knows (``\\=`` was not: it showed
the backslash), and the page goes through Python-Markdown and markdown-it-py (the test extras).
"""

import re
import string
import types

import markdown  # (the test extras: the two renderers a reader's tools use)
import markdown_it

import pytest

from cmmvib.report.document import Report, Section
from cmmvib.report.figures import ReportFigure
from cmmvib.report.markdown import _text, render_markdown
from cmmvib.report.tables import Cell, Table

#: Texts a user can put into a report: run labels, folder paths, --set values, errors.
NASTY = ["a\\|b", "trail\\", "<b>bold</b> & <script>", "*star* and **two**", "_under_ x__y",
         "`tick`", "[link](x) ![img](y)", "~~gone~~", "C:\\runs\\", "plain adaptive_paper -3.5"]
#: What has an inline meaning when not escaped (``_`` only next to a non-alphanumeric,
#: ``]`` only before ``(``, ``[`` or ``:``, but anywhere in an image's text).
SPECIAL = set("\\`*<>&|~")


#: The character references the output may use, and the characters they stand for.
ENTITIES = {"&lt;": "<", "&gt;": ">", "&amp;": "&", "&#126;": "~", "&#61;": "="}
#: What a backslash may escape: what CommonMark and Python-Markdown both take as escaped
#: (Python-Markdown's ESCAPED_CHARS, and ``|`` with its tables extension); before any other
#: character Python-Markdown shows the backslash (``\=`` as ``\=``).
ESCAPABLE = set("\\`*_{}[]()>#+-.!|")


def _tokens(markdown_text):
    """``(character, escaped, source)`` of the text as CommonMark reads it: a backslash
    before ASCII punctuation, or a character reference, is that character, escaped."""
    out, i = [], 0
    while i < len(markdown_text):
        entity = next((e for e in ENTITIES if markdown_text.startswith(e, i)), None)
        if entity:
            out.append((ENTITIES[entity], True, entity))
            i += len(entity)
        elif (markdown_text[i] == "\\" and i + 1 < len(markdown_text)
                and markdown_text[i + 1] in string.punctuation):
            out.append((markdown_text[i + 1], True, markdown_text[i:i + 2]))
            i += 2
        else:
            out.append((markdown_text[i], False, markdown_text[i]))
            i += 1
    return out


def _decode(markdown_text, alt=False):
    """The text shown, asserting that no character with an inline meaning is left bare."""
    tokens = _tokens(markdown_text)
    for k, (char, escaped, source) in enumerate(tokens):
        if escaped:
            assert not source.startswith("\\") or char in ESCAPABLE, (markdown_text, k)
            continue
        assert char not in SPECIAL, (markdown_text, k)
        if alt:
            assert char not in "[]", (markdown_text, k)
        if char == "]" and k + 1 < len(tokens):
            assert tokens[k + 1][0] not in "([:", (markdown_text, k)
        if char == "_":  # bare only between two letters or digits
            assert 0 < k < len(tokens) - 1 and tokens[k - 1][0].isalnum() and tokens[k + 1][0].isalnum(), \
                (markdown_text, k)
    return "".join(char for char, _, _ in tokens)


def _cells(row):
    """The cells of a pipe-table row, split at the pipes CommonMark leaves bare."""
    assert row.startswith("| ") and row.endswith(" |"), row
    cells, current = [], ""
    for char, escaped, source in _tokens(row[2:-2]):
        if char == "|" and not escaped:
            cells.append(current)
            current = ""
        else:
            current += source
    return [c.strip() for c in cells + [current]]


def _report():
    runs = [types.SimpleNamespace(label=text, notes=[f"note {text}"]) for text in NASTY]
    table = Table("runs", "Runs <of> *this*", ["run", "status | what", "log\\"],
                  [[Cell(text), Cell(f"failed: {text}"), Cell(text + "\\")] for text in NASTY],
                  note="1. a note *with* <html>")
    figure = ReportFigure("prediction-1", "Prediction: a\\|b <i> [x]", "Run: *x* | <y> \\", b"")
    section = Section("Run a\\|b: command #", [figure], ["- no figure for <b>x</b>"])
    return Report("cmmvib report: <b>s</b> #", "cmmvib 0.1.0, 2026-01-01 00:00 UTC", runs, 0,
                  [table], [section])


def test_table_rows_keep_their_cells_and_show_the_text_as_written():
    report = _report()
    lines = render_markdown(report, "report_files").splitlines()
    header = next(i for i, line in enumerate(lines) if line.startswith("| run | "))
    for row, text in zip(lines[header + 2:header + 2 + len(NASTY)], NASTY):
        assert len(_cells(row)) == 3, row  # the row keeps its cells
        assert [_decode(c) for c in _cells(row)] == [text, f"failed: {text}", text + "\\"], row
    assert [_decode(c) for c in _cells(lines[header])] == ["run", "status | what", "log\\"]
    assert _decode(lines[header - 2][4:]) == "Runs <of> *this*"


def test_headings_notes_and_captions_show_the_text_as_written():
    text = render_markdown(_report(), "report_files")
    lines = text.splitlines()
    assert _decode(lines[0][2:]) == "cmmvib report: <b>s</b> #"
    assert lines[0].endswith("\\#")  # not an ATX heading's closing sequence
    notes = [line[2:] for line in lines if line.startswith("- ") and ": note " in line]
    assert [_decode(n) for n in notes] == [f"{t}: note {t}" for t in NASTY]
    assert _decode(next(line for line in lines if line.startswith("## Run"))[3:]) == "Run a\\|b: command #"
    section_note = next(line for line in lines if line.startswith("- ") and "no figure" in line)
    assert section_note.startswith("- \\-") and _decode(section_note[2:]) == "- no figure for <b>x</b>"
    table_note = next(line for line in lines if "a note" in line)
    assert table_note.startswith("1\\.") and _decode(table_note) == "1. a note *with* <html>"
    caption = next(line for line in lines if line.startswith("*Prediction"))
    title, rest = caption[1:].split(".* ", 1)
    assert _decode(title) == "Prediction: a\\|b <i> [x]" and _decode(rest) == "Run: *x* | <y> \\"
    alt = next(line for line in lines if line.startswith("!["))
    assert _decode(alt[2:alt.index("](")], alt=True) == "Prediction: a\\|b <i> [x]"


#: Texts that begin with ``=``: only those that could underline a setext heading (a line
#: of ``=``, or in Python-Markdown of ``=`` and ``-``) need anything.
EQUALS = ["=x", "= 5 V", "=== a rule", "===", "=-=", "==  ", "=\\|"]


def test_a_leading_equals_sign_shows_without_a_backslash_and_underlines_nothing():
    # A text beginning with '=' was written '\=...': CommonMark shows '=', Python-Markdown
    # (for which '=' is not escapable) '\=' with its backslash.
    for text in EQUALS:
        written = _text(text, line_start=True)
        assert "\\=" not in written and _decode(written) == text, (text, written)
        assert not re.fullmatch(r"[ ]{0,3}[=-]+[ \t]*", written), (text, written)  # no underline
    assert [_text(t, line_start=True) for t in ("=x", "= 5 V", "===", "=-=")] == [
        "=x", "= 5 V", "&#61;==", "&#61;-="]  # (a reference only where one is needed)
    report = Report("===", "cmmvib 0.1.0", [types.SimpleNamespace(label="a", notes=[])], 0,
                    [Table("t", "=x", ["run"], [[Cell("=")]], note="=== after the table")],
                    [Section("= y", [], EQUALS)])
    lines = render_markdown(report, "r.md_files").splitlines()
    assert lines[0] == "# &#61;==" and "### =x" in lines and "| = |" in lines
    assert "&#61;== after the table" not in lines and "=== after the table" in lines
    assert [_decode(line[2:]) for line in lines if line.startswith("- ")] == EQUALS


def test_a_note_that_begins_like_a_link_definition_is_kept():
    # A note or list item '[v2]: 3.5' was written '[v2\\]: 3.5', which Python-Markdown took
    # for the definition of a link '[v2\\]' (its pattern does not see the escape): the line
    # was left out of the page. (CommonMark keeps it: '\\]' closes no label.)
    # Python-Markdown's pattern of a link definition (blockprocessors.ReferenceProcessor):
    definition = re.compile(r'^[ ]{0,3}\[([^\[\]]*)\]:[ ]*(?:\n[ ]*)?([^\s]+)[ ]*(?:\n[ ]*)?'
                            r'((["\'])(.*)\4[ ]*|\((.*)\)[ ]*)?$')
    for text in ("[v2]: 3.5", "[x]:y", "[V]: volts (SI)", "[a] [b]: c", "[x]: a 'b c'"):
        written = _text(text, line_start=True)
        assert not definition.match(written) and _decode(written) == text, (text, written)
    assert _text("[V] and [x]: y") == "[V] and [x\\]: y"  # (inside a line, as before)


def _python_markdown(text):
    return markdown.markdown(text, extensions=["tables"])


def _commonmark(text):  # (markdown-it-py: CommonMark, with GFM's tables)
    return markdown_it.MarkdownIt("commonmark").enable("table").render(text)


@pytest.mark.parametrize("render", [_python_markdown, _commonmark])
def test_a_renderer_shows_every_text_as_written(render):
    """The same texts through Python-Markdown (with its tables extension) and a CommonMark
    renderer, where installed: headings, list items and table cells show as written, the
    rows keep their cells."""
    from html.parser import HTMLParser

    class Texts(HTMLParser):
        def __init__(self):
            super().__init__(convert_charrefs=True)
            self.found, self.open = [], None

        def handle_starttag(self, tag, attrs):
            if tag in ("h1", "h2", "h3", "li", "th", "td"):
                self.open = [tag, ""]
            elif self.open is not None:
                self.open[1] += f"<{tag}>"  # (markup inside: the text did not show as written)

        def handle_data(self, data):
            if self.open is not None:
                self.open[1] += data

        def handle_endtag(self, tag):
            if self.open is not None and tag == self.open[0]:  # (ends' spaces do not show)
                self.found.append((tag, self.open[1].strip()))
                self.open = None

    report = _report()
    report.runs.append(types.SimpleNamespace(label="[v2]", notes=["3.5"]))
    report.sections.append(Section("=== sec", [], EQUALS))
    parser = Texts()
    parser.feed(render(render_markdown(report, "r.md_files")))
    found = parser.found
    assert ("h1", report.title) in found and ("h3", report.tables[0].title) in found
    items = [text for tag, text in found if tag == "li"]
    assert items == ([f"{t}: note {t}" for t in NASTY] + ["[v2]: 3.5"] + report.sections[0].notes
                     + [t.strip() for t in EQUALS])
    assert [text for tag, text in found if tag == "h2"][-2:] == [report.sections[0].title, "=== sec"]
    cells = [text for tag, text in found if tag in ("th", "td")]
    assert cells == report.tables[0].header + [c.text for row in report.tables[0].rows for c in row]


def test_the_html_page_of_texts_with_control_characters_is_well_formed_and_shows_their_codes():
    # (review: a label, path or error with a control character went into the page as it
    # was, which XML 1.0 cannot hold even as a character reference: not well-formed)
    import xml.etree.ElementTree as ElementTree

    from cmmvib.report.html import render_html

    report = _report()
    report.runs[0].label = "bell\x07run"
    report.tables[0].rows[0][1] = Cell("failed: stop\x1b[0m and \ufffe")
    text = render_html(report)
    root = ElementTree.fromstring(text.split("\n", 1)[1])  # after <!DOCTYPE html>
    shown = "".join(root.itertext())
    assert "failed: stop\\x1b[0m and \\ufffe" in shown and "bell\\x07run" in shown
    assert not any(0 < ord(c) < 0x20 and c not in "\t\n\r" for c in text)
