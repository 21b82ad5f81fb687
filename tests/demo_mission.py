"""Variants of ``missions/quick_demo.toml`` for the tests that fly or check it: one place
rewrites the bundled mission, so every variant points at the same mesh and flies at the same
test pace.

The tests fly at ``TEST_SPEED`` (10x, against the demo's 5x for a watching operator). In strict
lockstep, the default, the speed only sets the pace: the emulator's clock waits for every
control step, so the print is the same and a loaded machine only slows it down. Here the quick
demo is CPU-bound near 10x: 38 s of wall time against 72 s at 5x, and about the same at 20x.
"""

from __future__ import annotations

from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DEMO = ROOT / "missions" / "quick_demo.toml"
RING = DEMO.parent / "meshes" / "small_ring.stl"
TEST_SPEED = 10.0
_DEMO_SPEED = "speed = 5.0"


def demo_text(*, speed: float | None = TEST_SPEED, one_uav: bool = False,
              mesh: Path | None = None) -> str:
    """The quick demo's text: its mesh by absolute path (``mesh`` instead when given), at
    ``speed`` (None: the demo's own 5x), with uav1 alone when ``one_uav``."""
    text = DEMO.read_text()
    assert _DEMO_SPEED in text and '"meshes/small_ring.stl"' in text, "quick_demo.toml changed"
    text = text.replace('"meshes/small_ring.stl"', f'"{mesh or RING}"')
    if one_uav:
        head, uav2 = text.split('[[fleet.uavs]]\nname = "uav2"')
        text = head + uav2[uav2.index("[search]"):]
    if speed is not None:
        text = text.replace(_DEMO_SPEED, f"speed = {speed}")
    return text


def write_demo(folder: Path, extra: str = "", *, run_extra: str = "",
               name: str = "mission.toml", **variant) -> Path:
    """The quick demo written to ``folder/name`` with ``extra`` TOML appended and, when given,
    ``run_extra`` lines in a ``[run]`` section; ``variant`` goes to :func:`demo_text`."""
    text = demo_text(**variant)
    if run_extra:
        text += "\n[run]\n" + run_extra
    path = folder / name
    path.write_text(text + ("\n" + extra if extra else ""))
    return path
