"""The report's layout: a list of *blocks* (headings, paragraphs, tables, images, lists), rendered to Markdown
(``report.md``) and to a self-contained HTML page (``report.html``) from the same blocks, so the two never
disagree; and the formatting of the numbers in their cells."""

from __future__ import annotations

import html
import math
from typing import Sequence

from kgtool.evaluate.metrics import Metric, Summary

Block = tuple  # ("h1"|"h2"|"h3", text) | ("p", text) | ("table", headers, rows) | ("img", path, alt) | ("ul", items)


def render_markdown(blocks: Sequence[Block]) -> str:
    """The blocks as Markdown."""
    out: list[str] = []
    for b in blocks:
        kind = b[0]
        if kind in ("h1", "h2", "h3"):
            out.append("#" * int(kind[1]) + " " + b[1])
        elif kind == "p":
            out.append(b[1])
        elif kind == "ul":
            out.append("\n".join(f"- {item}" for item in b[1]))
        elif kind == "table":
            headers, rows = b[1], b[2]
            lines = ["| " + " | ".join(headers) + " |", "|" + "|".join("---" for _ in headers) + "|"]
            lines += ["| " + " | ".join(str(c).replace("|", "\\|") for c in r) + " |" for r in rows]
            out.append("\n".join(lines))
        elif kind == "img":
            out.append(f"![{b[2]}]({b[1]})")
        else:  # pragma: no cover - programming error
            raise ValueError(kind)
    return "\n\n".join(out) + "\n"


def _inline_html(text: str) -> str:
    """Escape, then the two Markdown inlines the report uses: **bold** and `code`."""
    t = html.escape(text)
    parts = t.split("**")
    t = "".join(f"<b>{p}</b>" if i % 2 else p for i, p in enumerate(parts))
    parts = t.split("*")
    t = "".join(f"<i>{p}</i>" if i % 2 else p for i, p in enumerate(parts))
    parts = t.split("`")
    return "".join(f"<code>{p}</code>" if i % 2 else p for i, p in enumerate(parts))


def render_html(blocks: Sequence[Block], title: str) -> str:
    """The blocks as one self-contained HTML page titled ``title``."""
    body: list[str] = []
    for b in blocks:
        kind = b[0]
        if kind in ("h1", "h2", "h3"):
            body.append(f"<{kind}>{_inline_html(b[1])}</{kind}>")
        elif kind == "p":
            body.append(f"<p>{_inline_html(b[1])}</p>")
        elif kind == "ul":
            body.append("<ul>" + "".join(f"<li>{_inline_html(i)}</li>" for i in b[1]) + "</ul>")
        elif kind == "table":
            head = "".join(f"<th>{_inline_html(str(h))}</th>" for h in b[1])
            rows = "".join("<tr>" + "".join(f"<td>{_inline_html(str(c))}</td>" for c in r) + "</tr>" for r in b[2])
            body.append(f"<table><thead><tr>{head}</tr></thead><tbody>{rows}</tbody></table>")
        elif kind == "img":
            body.append(f'<figure><img src="{html.escape(b[1])}" alt="{html.escape(b[2])}">'
                        f"<figcaption>{html.escape(b[2])}</figcaption></figure>")
    style = ("body{font-family:sans-serif;max-width:70em;margin:2em auto;padding:0 1em}"
             "table{border-collapse:collapse;margin:1em 0}td,th{border:1px solid #bbb;padding:.25em .6em;"
             "text-align:left}th{background:#eee}img{max-width:100%}code{background:#f4f4f4}")
    return (f"<!DOCTYPE html>\n<html><head><meta charset=\"utf-8\"><title>{html.escape(title)}</title>"
            f"<style>{style}</style></head><body>\n" + "\n".join(body) + "\n</body></html>\n")


def fmt(m: Metric, with_ci: bool = True) -> str:
    """``"65.3 [62.3, 68.2]"`` (percent), ``"± sd"`` added over several seeds, ``"—"`` when undefined."""
    if m.value is None or math.isnan(m.value):
        return "—"
    text = f"{100 * m.value:.1f}"
    if with_ci:
        text += f" [{100 * m.ci_low:.1f}, {100 * m.ci_high:.1f}]"
    if len(m.per_seed) > 1:
        text += f" ±{100 * m.seed_std:.1f}"
    return text


def pair(s: Summary) -> str:
    """``"SR / SPL"`` of a summary (``"—"`` when it has no episodes)."""
    return f"{fmt(s.sr)} / {fmt(s.spl)}" if s.n else "—"


def paper_pair(v: tuple[float, float] | None) -> str:
    """A published ``(SR, SPL)`` pair as ``"SR / SPL"`` (``"—"`` when the paper has none)."""
    return "—" if v is None else f"{v[0]} / {v[1]}"


def room_title(room: str) -> str:
    """``living_room`` -> ``Living room``."""
    return room.replace("_", " ").capitalize()
