"""``report.html``: the study's ``report.md`` as one self-contained page for a browser.

The page is made from the same lines as ``report.md`` (the markdown the report
writes: headings, paragraphs, lists, tables, images, ``code`` and **bold**), so
the two never disagree. Figures are embedded (base64 PNG), tables sort on a
click of their header, a synthetic study carries a banner at the top, the
sections are listed under the title with links, and the CSV files are links to
the files beside the page. No network, no external script.
"""

from __future__ import annotations

import base64
import html
import re
from pathlib import Path

_STYLE = """
body { font: 15px/1.45 system-ui, sans-serif; max-width: 70rem; margin: 2rem auto; padding: 0 1rem; color: #222; }
h1 { font-size: 1.7rem; } h2 { font-size: 1.3rem; margin-top: 2.2rem; border-bottom: 1px solid #ccc; }
table { border-collapse: collapse; margin: 1rem 0; font-size: 13px; }
th, td { border: 1px solid #ccc; padding: 3px 8px; text-align: left; }
th { background: #f0f0f0; cursor: pointer; user-select: none; }
th:after { content: " \\2195"; color: #999; }
tr:nth-child(even) td { background: #fafafa; }
img { max-width: 100%; border: 1px solid #ddd; }
code { background: #f3f3f3; padding: 0 3px; }
.synthetic { background: #b00020; color: white; font-size: 1.2rem; padding: 1rem; margin: 1rem 0; }
nav.contents { background: #f7f7f7; border: 1px solid #ddd; padding: 0.5rem 1rem; margin: 1rem 0; }
nav.contents ul { columns: 2; margin: 0.3rem 0; } nav.contents li { break-inside: avoid; }
"""

# Click a header: sort the rows by that column, numbers as numbers, "n/a" last; again: reversed.
_SORT = """
document.querySelectorAll("table").forEach(function (table) {
  table.querySelectorAll("th").forEach(function (th, column) {
    th.addEventListener("click", function () {
      var body = table.tBodies[0], rows = Array.from(body.rows);
      var up = th.dataset.order !== "up"; th.dataset.order = up ? "up" : "down";
      function key(row) { var t = row.cells[column].textContent.trim(), x = parseFloat(t);
                          return isNaN(x) ? [1, t] : [0, x]; }
      rows.sort(function (a, b) { var p = key(a), q = key(b);
        var c = p[0] - q[0] || (p[1] < q[1] ? -1 : p[1] > q[1] ? 1 : 0); return up ? c : -c; });
      rows.forEach(function (r) { body.appendChild(r); });
    });
  });
});
"""


def report_html(lines, folder, *, synthetic: bool, files=(), title: str = "carpalspec population study") -> str:
    """The HTML page of ``lines`` (the report's markdown). Only the figures the study wrote, the
    ``files`` named, are embedded, and only from inside ``folder`` (a regular file there, not a link):
    an image line that came in with a name from the data embeds nothing."""
    folder = Path(folder)
    figures = {f for f in files if f.endswith(".png")}
    lines = [line for chunk in lines for line in chunk.split("\n")]  # a table may come as one chunk
    body, paragraph, items, table, sections = [], [], [], [], []

    def flush():
        if paragraph:
            body.append("<p>" + _inline(" ".join(paragraph), folder) + "</p>")
            paragraph.clear()
        if items:
            body.append("<ul>" + "".join(f"<li>{_inline(i, folder)}</li>" for i in items) + "</ul>")
            items.clear()
        if table:
            body.append(_table(table, folder))
            table.clear()

    if synthetic:
        body.append(
            '<div class="synthetic"><strong>SYNTHETIC DATA</strong>: every mesh of this study is a '
            "generated phantom, not a bone.</div>"
        )
    for line in lines:
        image = re.fullmatch(r"!\[([^\]]*)\]\(([^)]+)\)", line.strip())
        if line.startswith("|"):
            if paragraph or items:
                flush()
            table.append(line)
            continue
        if table:
            flush()
        if not line.strip():
            flush()
        elif line.startswith("#"):
            flush()
            level = len(line) - len(line.lstrip("#"))
            text, anchor = _inline(line[level:].strip(), folder), ""
            if level == 2:  # a section: listed in the contents
                sections.append((f"section-{len(sections) + 1}", text))
                anchor = f' id="{sections[-1][0]}"'
            body.append(f"<h{level}{anchor}>{text}</h{level}>")
        elif image:
            flush()
            body.append(_figure(folder, image.group(2), image.group(1), figures))
        elif line.startswith("- "):
            if paragraph:
                flush()
            items.append(line[2:])
        else:
            paragraph.append(line)
    flush()
    if sections:  # after the title: a long page (13,000 px for the main job) is read by its sections
        links = "".join(f'<li><a href="#{anchor}">{text}</a></li>' for anchor, text in sections)
        first = next((i + 1 for i, part in enumerate(body) if part.startswith("<h1")), 0)
        body.insert(first, f'<nav class="contents"><strong>Contents</strong><ul>{links}</ul></nav>')
    return (
        '<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
        f"<title>{html.escape(title)}</title><style>{_STYLE}</style></head>\n<body>\n"
        + "\n".join(body)
        + f"\n<script>{_SORT}</script>\n</body></html>\n"
    )


def _inline(text: str, folder: Path) -> str:
    """Escape, then `code` (a link when it names a file beside the report) and **bold**."""
    text = html.escape(text, quote=False)

    def code(match):
        name = match.group(1)
        target = folder / name.rstrip("/")
        inside = not any(part.startswith(".") for part in name.split("/"))  # no ../, no hidden file
        if re.fullmatch(r"[\w./-]+\.(csv|md|json|png)|[\w-]+/", name) and inside and target.exists():
            return f'<a href="{html.escape(name, quote=True)}"><code>{name}</code></a>'
        return f"<code>{name}</code>"

    text = re.sub(r"(?<!\\)`([^`]+)`", code, text)
    text = re.sub(r"(?<!\\)\*\*(.+?)(?<!\\)\*\*", r"<strong>\1</strong>", text)
    return _UNESCAPE.sub(r"\1", text)  # the Markdown escapes of names (report_sections.md), shown as the characters


# A backslash before a character that Markdown reads as markup (after html.escape: &lt; &gt;).
_UNESCAPE = re.compile(r"\\(&lt;|[\\`*\[\]!|])")


def _cells(line: str) -> list[str]:
    inner = line.strip()[1:-1] if line.strip().endswith("|") else line.strip()[1:]
    return [c.strip() for c in re.split(r"(?<!\\)\|", inner)]  # an escaped \| is a character of the cell


def _table(lines, folder: Path) -> str:
    header, rows = _cells(lines[0]), [_cells(ln) for ln in lines[1:] if not re.fullmatch(r"[|\s:-]+", ln)]
    head = "".join(f"<th>{_inline(c, folder)}</th>" for c in header)
    body = "".join("<tr>" + "".join(f"<td>{_inline(c, folder)}</td>" for c in r) + "</tr>" for r in rows)
    return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


def _figure(folder: Path, name: str, alt: str, figures) -> str:
    path = folder / name
    # beside the report or in its local/ folder, through no link
    inside = path.resolve().parent in (folder.resolve(), (folder / "local").resolve()) and not any(
        p.is_symlink() for p in (path, path.parent)
    )
    if name not in figures or not inside or not path.is_file():
        return f"<p>(figure {html.escape(name)} was not written)</p>"
    data = base64.b64encode(path.read_bytes()).decode("ascii")
    return (
        f'<figure><img alt="{html.escape(alt, quote=True)}" src="data:image/png;base64,{data}">'
        f'<figcaption>{html.escape(alt)} (<a href="{html.escape(name, quote=True)}">'
        f"{html.escape(name)}</a>)</figcaption></figure>"
    )
