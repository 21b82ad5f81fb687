"""Every exit code means one thing: a script must be able to tell a bad mission from a run that
printed with errors, and the README's table must say what each code is."""

from __future__ import annotations

import importlib
import pkgutil
import re
from pathlib import Path

import groundstation
from groundstation.errors import UserError
from groundstation.fleet.run.outcome import EXIT_CODES

README = Path(__file__).resolve().parents[1] / "README.md"


def _all_subclasses(cls: type) -> set[type]:
    found = set()
    for sub in cls.__subclasses__():
        found |= {sub} | _all_subclasses(sub)
    return found


def _own_codes() -> dict[int, list[str]]:
    """Exit codes set by a class itself (a subclass that keeps its parent's code means the same)."""
    for info in pkgutil.walk_packages(groundstation.__path__, "groundstation."):
        if ".tui" not in info.name and not info.name.endswith("__main__"):
            importlib.import_module(info.name)
    codes: dict[int, list[str]] = {}
    for cls in _all_subclasses(UserError) | {UserError}:
        if "exit_code" in vars(cls):
            codes.setdefault(cls.exit_code, []).append(cls.__qualname__)
    return codes


def test_no_two_errors_share_an_exit_code() -> None:
    codes = _own_codes()
    shared = {code: names for code, names in codes.items() if len(names) > 1}
    assert not shared, shared
    clash = set(codes) & set(EXIT_CODES.values())
    assert not clash, f"error codes also used for run outcomes: {sorted(clash)}"


def test_the_readme_names_every_exit_code() -> None:
    table = set(map(int, re.findall(r"^\| (\d+) \|", README.read_text(), flags=re.M)))
    used = (set(_own_codes()) - {1}) | set(EXIT_CODES.values())
    assert used <= table, sorted(used - table)
