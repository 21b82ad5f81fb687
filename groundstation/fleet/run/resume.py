"""Where an interrupted run stopped, read back from its log, so a new run can carry on.

``groundstation run MISSION --resume RUN_DIR`` must not reprint what is already there. The log
says it: ``/chunks/lifecycle`` has every chunk that was finished (``done``) and every sortie that
ended early (``interrupted`` at a layer). A run killed outright (``kill -9``) leaves neither an
``interrupted`` event nor a summary for the chunk it was printing; its last flushed reference
messages tell which layer was being printed, and that layer is printed again from its start
(a half-printed layer is finished by reprinting it, never skipped).

The new run must use the same plan and the same slicing, or layer numbers mean something else:
the plan's settings hash and the ``[slicer]`` section of the mission attached to the old log
are compared with the current mission.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from ...errors import MissionError
from ...mission import Mission
from ...planning import plan_settings_hash, read_plan
from ...recording import read_log


@dataclass(frozen=True)
class ResumePoint:
    """What the earlier run finished, and where each started chunk goes on."""

    source: Path  # the earlier run's folder
    done: frozenset[int]
    next_layer: dict[int, int] = field(default_factory=dict)  # chunk -> first layer to print
    log_note: str = ""  # what the log reader recovered (complete, or what was lost)


def resume_point(run_dir: Path, mission: Mission) -> ResumePoint:
    """Read ``run_dir``'s log and plan; MissionError when it cannot be resumed with ``mission``."""
    run_dir = Path(run_dir)
    log_path = run_dir / "run.mcap"
    plan_path = run_dir / "plan" / "plan.json"
    if not log_path.is_file():
        raise MissionError(["no run.mcap there (not a run folder?)"], source=f"--resume {run_dir}")
    if not plan_path.is_file():
        raise MissionError(["no plan/plan.json there (not a run folder?)"],
                           source=f"--resume {run_dir}")
    plan = read_plan(plan_path)
    if plan.settings_hash != plan_settings_hash(mission):
        raise MissionError(["that run was planned from another mesh or other planning "
                            "settings; resume it with the mission it was flown with"],
                           source=f"--resume {run_dir}")
    log = read_log(log_path)
    _check_slicing(log.attachments, mission, run_dir)
    done: set[int] = set()
    interrupted: dict[int, int] = {}
    started: set[int] = set()
    for m in log.on("/chunks/lifecycle"):
        p = m.payload
        chunk, event = int(p["chunk"]), p["event"]
        if event == "done":
            done.add(chunk)
        elif event == "started":
            started.add(chunk)
        elif event == "interrupted" and int(p.get("layer", -1)) >= 0:
            interrupted[chunk] = max(interrupted.get(chunk, 0), int(p["layer"]))
    # a chunk in progress when the writer died: the last layer its reference was printing
    printing: dict[int, int] = {}
    for topic in log.topics():
        if topic.startswith("/uav/") and topic.endswith("/reference"):
            for m in log.on(topic):
                p = m.payload
                chunk = int(p.get("chunk", -1))
                if chunk >= 0 and p.get("leg") == "print" and int(p.get("layer", -1)) >= 0:
                    printing[chunk] = max(printing.get(chunk, 0), int(p["layer"]))
    next_layer = {}
    for chunk in (started | set(interrupted)) - done:
        layer = max(interrupted.get(chunk, 0), printing.get(chunk, 0))
        if layer > 0:
            next_layer[chunk] = layer
    return ResumePoint(run_dir, frozenset(done), next_layer, log.loss_note())


def _check_slicing(attachments: dict[str, bytes], mission: Mission, run_dir: Path) -> None:
    """The old run's [slicer] section must be the current one (layers are numbered by it)."""
    if mission.source is None:
        return
    old = attachments.get(mission.source.name)
    if old is None:
        return  # a mission file of another name: the plan hash check has to do
    try:
        old_slicer = tomllib.loads(old.decode()).get("slicer", {})
        new_slicer = tomllib.loads(mission.source.read_text()).get("slicer", {})
    except (UnicodeDecodeError, tomllib.TOMLDecodeError, OSError):
        return
    if old_slicer != new_slicer:
        raise MissionError(["the [slicer] section changed since that run; layers would "
                            "not match"], source=f"--resume {run_dir}")
