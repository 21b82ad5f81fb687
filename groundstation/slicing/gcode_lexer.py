"""Split G-code lines into words, tolerant of every common slicer's habits.

Why our own: no PyPI parser handles the mix we meet (``( )`` and ``;`` comments, ``N`` line
numbers with ``*`` checksums, lower case, words written without spaces such as ``G1X90Y30E2``).
Exponent notation is deliberately *not* read: in G-code ``X1E3`` means X=1 and E=3.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from ..errors import GcodeError

_NUMBER = r"[+-]?(?:\d+\.?\d*|\.\d+)"
_WORD = re.compile(rf"\s*([A-Za-z])\s*({_NUMBER})\s*")
_CHECKSUM = re.compile(r"\*\s*(\d+)\s*$")
_PAREN = re.compile(r"\([^()]*\)")


@dataclass(frozen=True)
class GcodeLine:
    """One line after lexing: its words in order, its comment text, its 1-based line number."""

    number: int
    words: tuple[tuple[str, float], ...]
    comment: str
    raw: str


def checksum(text: str) -> int:
    """The RepRap checksum: XOR of every byte before the ``*``."""
    value = 0
    for byte in text.encode("ascii", errors="replace"):
        value ^= byte
    return value


def lex_line(raw: str, number: int, source: str = "<gcode>") -> GcodeLine:
    """Lex one line; raise :class:`GcodeError` naming ``source:number`` when it is malformed."""
    text = raw.rstrip("\r\n")
    comment_parts: list[str] = []
    semi = text.find(";")
    if semi >= 0:
        comment_parts.append(text[semi + 1:].strip())
        text = text[:semi]
    if "(" in text or ")" in text:
        comment_parts.extend(m[1:-1].strip() for m in _PAREN.findall(text))
        text = _PAREN.sub(" ", text)
        if "(" in text or ")" in text:
            raise GcodeError(f"{source}:{number}: unbalanced parenthesis comment: {raw.strip()!r}")
    match = _CHECKSUM.search(text)
    if match:
        body = text[:match.start()]
        if checksum(body.strip()) != int(match.group(1)) and checksum(body) != int(match.group(1)):
            raise GcodeError(f"{source}:{number}: checksum mismatch (*{match.group(1)}, "
                             f"computed *{checksum(body.strip())}): {raw.strip()!r}")
        text = body
    words: list[tuple[str, float]] = []
    pos = 0
    stripped = text.strip()
    while pos < len(stripped):
        m = _WORD.match(stripped, pos)
        if not m:
            rest = stripped[pos:].strip()
            raise GcodeError(f"{source}:{number}: cannot read {rest!r} in {raw.strip()!r} "
                             "(expected a letter followed by a number)")
        words.append((m.group(1).upper(), float(m.group(2))))
        pos = m.end()
    if words and words[0][0] == "N":
        words = words[1:]
    return GcodeLine(number, tuple(words), " ".join(p for p in comment_parts if p), raw)
