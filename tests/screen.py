"""What a Textual app shows, as plain text, through its public SVG export (no private API).

Rich writes each run of same-styled characters as one ``<text>`` element at ``x = column *
12.2`` (its character width), leaving blank runs out; placing the runs back on a grid of
columns gives the terminal's rows, spaces included.
"""

from __future__ import annotations

import html
import re

CHAR_WIDTH = 12.2  # rich's export_svg: 0.61 x its 20 px font
_TEXT = re.compile(r'<text class="[^"]*" x="([^"]*)" y="([^"]*)"[^>]*>([^<]*)</text>')


def screen_text(app: object) -> str:
    """The rendered screen of ``app`` (a running Textual app) as rows of text."""
    svg = app.export_screenshot()
    rows: dict[float, dict[int, str]] = {}
    for x, y, text in _TEXT.findall(svg):
        rows.setdefault(float(y), {})[round(float(x) / CHAR_WIDTH)] = (
            html.unescape(text).replace("\xa0", " "))
    lines = []
    for y in sorted(rows):
        line = ""
        for col, text in sorted(rows[y].items()):
            line = line.ljust(col) + text
        lines.append(line.rstrip())
    return "\n".join(lines)
