"""report.html: the Markdown report as one self-contained HTML file (the figures embedded), for
a browser or a mail, with no other file needed. Handles the subset the reports use: headings,
paragraphs, pipe tables, images, code spans."""

from __future__ import annotations

import base64
import html
import re
from pathlib import Path

from cosim_core.results import write_text

STYLE = ("body{font-family:system-ui,sans-serif;max-width:1100px;margin:2em auto;padding:0 1em;color:#222}"
         "table{border-collapse:collapse;margin:1em 0;font-size:0.9em}td,th{border:1px solid #ccc;padding:3px 8px}"
         "th{background:#f3f3f3}img{max-width:100%;margin:0.5em 0}code{background:#f3f3f3;padding:0 3px}")


def _inline(text: str, base: Path) -> str:
    out = html.escape(text)
    out = re.sub(r"`([^`]+)`", r"<code>\1</code>", out)
    return out


def _image(alt: str, src: str, base: Path) -> str:
    p = (base / src) if not Path(src).is_absolute() else Path(src)
    try:
        data = base64.b64encode(p.read_bytes()).decode()
    except OSError:
        return f"<p>(figure {html.escape(src)} missing)</p>"
    return f'<figure><img alt="{html.escape(alt)}" src="data:image/png;base64,{data}"></figure>'


def markdown_to_html(md: str, base: Path, title: str) -> str:
    body, table, para = [], [], []

    def flush():
        if para:
            body.append(f"<p>{_inline(' '.join(para), base)}</p>")
            para.clear()
        if table:
            rows = [r for r in table if not re.fullmatch(r"\|(\s*-+\s*\|)+", r.replace(":", "-"))]
            cells = [[c.strip() for c in r.strip().strip("|").split("|")] for r in rows]
            head = "".join(f"<th>{_inline(c, base)}</th>" for c in cells[0])
            rest = "".join("<tr>" + "".join(f"<td>{_inline(c, base)}</td>" for c in r) + "</tr>" for r in cells[1:])
            body.append(f"<table><thead><tr>{head}</tr></thead><tbody>{rest}</tbody></table>")
            table.clear()

    for line in md.splitlines():
        img = re.fullmatch(r"!\[([^\]]*)\]\(([^)]+)\)", line.strip())
        if line.startswith("#"):
            flush()
            level = len(line) - len(line.lstrip("#"))
            body.append(f"<h{level}>{_inline(line[level:].strip(), base)}</h{level}>")
        elif line.strip().startswith("|"):
            if para:
                flush()
            table.append(line.strip())
        elif img:
            flush()
            body.append(_image(img.group(1), img.group(2), base))
        elif not line.strip():
            flush()
        else:
            if table:
                flush()
            para.append(line.strip())
    flush()
    return (f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>{html.escape(title)}</title>"
            f"<style>{STYLE}</style></head><body>{''.join(body)}</body></html>\n")


def write_html(md_path) -> Path:
    md_path = Path(md_path)
    text = md_path.read_text()
    title = next((ln.lstrip("# ").strip() for ln in text.splitlines() if ln.startswith("# ")), "report")
    out = md_path.with_suffix(".html")
    write_text(out, markdown_to_html(text, md_path.parent, title))
    return out
