"""Where an interrupted run stopped, read back from its log, so a new run can carry on.

``groundstation run MISSION --resume RUN_DIR`` must not reprint what is already there. The log
says it: ``/chunks/lifecycle`` has every chunk that was finished (``done``) and every sortie that
ended early (``interrupted`` at a layer). A run killed outright (``kill -9``) leaves neither an
``interrupted`` event nor a summary for the chunk it was printing; its last flushed reference
messages tell which layer was being printed, and that layer is printed again from its start
(a half-printed layer is finished by reprinting it, never skipped).

The new run must use the same plan and the same slicing, or layer numbers mean something else:
the plan's settings hash and the resolved ``[slicer]`` settings recorded in the old log are
compared with the current mission's. A resumed run logs the chunks it inherited (``done``, or
``interrupted`` at their layer), so a resume of a resume knows them too. A run still flying is
never resumed.
"""

from __future__ import annotations

import dataclasses
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from ...errors import MissionError
from ...mission import Mission
from ...planning import plan_settings_hash, read_plan
from ...recording import read_log
from ...recording.reader import LogContents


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
    _refuse_if_flying(run_dir)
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
    _check_slicing(log, mission, run_dir)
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


def slicer_record(mission: Mission) -> dict[str, str]:
    """The resolved ``[slicer]`` settings as the log keeps them (metadata ``slicer``): every
    value, defaults included, so that a renamed mission file or a value spelled out where it
    was defaulted before does not matter, and any changed value does."""
    return {k: repr(v) for k, v in sorted(dataclasses.asdict(mission.slicer).items())}


def _check_slicing(log: LogContents, mission: Mission, run_dir: Path) -> None:
    """The old run's slicer settings must be the current ones (layers are numbered by them).

    Compared value by value: from the log's ``slicer`` metadata, or, for a log written before
    that record existed, from the ``[slicer]`` table of the mission file attached to it
    (whatever its name)."""
    where = f"--resume {run_dir}"
    new = slicer_record(mission)
    old = log.metadata.get("slicer")
    if old is None:
        old = _attached_slicer(log.attachments, run_dir)
    if old is None:
        raise MissionError(["that run's log does not say which [slicer] settings it used, so "
                            "its layers cannot be matched"], source=where)
    changed = sorted(k for k in set(old) | set(new) if old.get(k) != new.get(k))
    if changed:
        raise MissionError([f"the [slicer] settings changed since that run ({', '.join(changed)}"
                            "); layers would not match"], source=where)


def _attached_slicer(attachments: dict[str, bytes], run_dir: Path) -> dict[str, str] | None:
    """The resolved [slicer] settings of the mission file attached to an older log."""
    from ...mission.schema import SlicerSettings
    from ...mission.typed_toml import read_typed

    for name, data in attachments.items():
        if not name.endswith(".toml"):
            continue
        try:
            raw = tomllib.loads(data.decode())
        except (UnicodeDecodeError, tomllib.TOMLDecodeError):
            continue
        slicer, problems = read_typed(SlicerSettings, raw.get("slicer", {}), run_dir)
        if slicer is not None and not problems:
            return {k: repr(v) for k, v in sorted(dataclasses.asdict(slicer).items())}
    return None


def _refuse_if_flying(run_dir: Path) -> None:
    """A run whose ground station still runs (live.json, its process alive) is not resumed:
    two ground stations would print the same chunks at once."""
    from ..link.estop_marker import NoLiveRunError, read_live

    try:
        live = read_live(run_dir)
    except NoLiveRunError:
        return
    if live.alive():
        raise MissionError([f"that run is still flying (ground station pid {live.pid}); stop "
                            "it first (Ctrl-C there, or `groundstation estop`), then resume"],
                           source=f"--resume {run_dir}")
