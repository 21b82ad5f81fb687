"""Finding and running external slicer programs, with messages that say what to install."""

from __future__ import annotations

import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import trimesh

from ..errors import SlicingError

M_TO_MM = 1000.0


def find_program(name: str, package: str, setting: str) -> str:
    """The executable for ``name`` (a bare name on PATH or a path); SlicingError if missing."""
    path = Path(name).expanduser()
    if path.parent != Path(".") and path.is_file() and os.access(path, os.X_OK):
        return str(path)
    found = shutil.which(name)
    if found:
        return found
    raise SlicingError(f"{name} not found: install Debian's package '{package}' "
                       f"(apt-get install {package}) or set slicer.{setting} to its path")


def write_mesh_mm(mesh: trimesh.Trimesh, folder: Path, name: str = "chunk.stl") -> Path:
    """The mesh scaled from metres to millimetres, world coordinates kept, as binary STL."""
    scaled = mesh.copy()
    scaled.apply_scale(M_TO_MM)
    path = folder / name
    scaled.export(path, file_type="stl")
    return path


def run_program(cmd: list[str], timeout: float, what: str, cwd: Path
                ) -> subprocess.CompletedProcess:
    """Run a slicer; failures and time-outs become SlicingError with the tail of its output."""
    try:
        done = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, timeout=timeout,
                              check=False)
    except subprocess.TimeoutExpired as exc:
        raise SlicingError(f"{what} did not finish within {timeout:g} s") from exc
    except OSError as exc:
        raise SlicingError(f"{what} could not be started: {exc}") from exc
    if done.returncode != 0:
        tail = "\n".join((done.stderr or done.stdout or "").strip().splitlines()[-8:])
        raise SlicingError(f"{what} failed (exit code {done.returncode}):\n{tail}")
    return done


def scratch_dir() -> tempfile.TemporaryDirectory:
    """A temporary folder for a slicer run, removed afterwards."""
    return tempfile.TemporaryDirectory(prefix="aerial-print-slice-")
