"""`report.html`: a run's report on one self-contained page, to open offline and send to a colleague.

The page holds every table and section of `results.md` (its Markdown as the report writes it:
`##` headings, pipe tables, paragraphs) and every picture of the folder, of its `figures/` and of
the reports in its sub-folders (a demo's further geometries), embedded as data URIs, so the file
stands alone. It is written beside the report by `reinead demo`
and `reinead evaluate`.
"""

from __future__ import annotations

import base64
import html
from pathlib import Path

from reinead.io import write_atomically

STYLE = """body { font-family: sans-serif; margin: 2em auto; max-width: 75em; color: #222; }
table { border-collapse: collapse; margin: 1em 0; font-size: 0.9em; }
th, td { border: 1px solid #bbb; padding: 0.25em 0.6em; text-align: right; }
th:first-child, td:first-child { text-align: left; }
th { background: #eee; }
figure { display: inline-block; margin: 1em; vertical-align: top; }
img { max-width: 36em; border: 1px solid #ddd; }"""


def _cells(line: str) -> list[str]:
    return [cell.strip() for cell in line.strip().strip("|").split("|")]


def markdown_html(text: str) -> str:
    """The report's Markdown as HTML: headings, pipe tables (the line after the header row is the
    rule) and paragraphs, every text escaped."""
    parts: list[str] = []
    lines = text.splitlines()
    index = 0
    while index < len(lines):
        line = lines[index]
        if line.startswith("#"):
            level = min(len(line) - len(line.lstrip("#")), 6)
            parts.append(f"<h{level}>{html.escape(line.lstrip('#').strip())}</h{level}>")
            index += 1
        elif line.startswith("|"):
            block = []
            while index < len(lines) and lines[index].startswith("|"):
                block.append(lines[index])
                index += 1
            header = "".join(f"<th>{html.escape(cell)}</th>" for cell in _cells(block[0]))
            rows = "".join("<tr>" + "".join(f"<td>{html.escape(cell)}</td>" for cell in _cells(row)) + "</tr>"
                           for row in block[2:])
            parts.append(f"<table><thead><tr>{header}</tr></thead><tbody>{rows}</tbody></table>")
        elif line.strip():
            paragraph = []
            while index < len(lines) and lines[index].strip() and not lines[index].startswith(("#", "|")):
                paragraph.append(lines[index])
                index += 1
            parts.append(f"<p>{html.escape(' '.join(paragraph))}</p>")
        else:
            index += 1
    return "\n".join(parts)


def pictures(folder: Path) -> dict[str, Path]:
    """The report's pictures by caption: its PNGs and its figures' by name, then those of every
    sub-folder holding a report of its own (a `results.md`: a demo's further geometry), by the
    sub-folder and name (`visible/episode`)."""
    own = {path.stem: path for path in [*sorted(folder.glob("*.png")), *sorted((folder / "figures").glob("*.png"))]}
    nested = {f"{sub.name}/{caption}": path for sub in sorted(folder.iterdir())
              if sub.is_dir() and (sub / "results.md").is_file() for caption, path in pictures(sub).items()}
    return {**own, **nested}


def write_html_report(folder: Path, title: str) -> Path:
    """`folder/report.html` from `folder/results.md` and the folder's pictures."""
    body = markdown_html((folder / "results.md").read_text())
    figures = "\n".join(
        f'<figure><img alt="{html.escape(caption)}" src="data:image/png;base64,'
        f'{base64.b64encode(path.read_bytes()).decode()}"><figcaption>{html.escape(caption)}</figcaption></figure>'
        for caption, path in pictures(folder).items())
    page = (f"<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>{html.escape(title)}</title>"
            f"<style>{STYLE}</style></head>\n<body><h1>{html.escape(title)}</h1>\n{body}\n<h2>Pictures</h2>\n"
            f"{figures}\n</body></html>\n")
    return write_atomically(folder / "report.html", lambda target: target.write_text(page))
