"""The plan of record kept beside the cached plan, so that the next run of the same mission
flies the schedule already solved instead of solving it again.

Solving and forecasting both ways takes about a minute at start-up for the pavilion with eight
UAVs, and CP-SAT on two workers need not find the same schedule twice: a stored choice makes
a second run (the operator's retry, a benchmark repeated) start at once and follow the same
plan. The key covers everything the choice is made from: the mission's settings and every
chunk's id, order, supports, load and sliced path (bytes), so a changed setting, a resumed run's
smaller set of chunks or a re-sliced path solves again. A missing, unreadable or stale file is
simply solved again; a file that cannot be written only costs the next run the solve.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .optimised_plan import MissionLike, PlanChoice, SchedulableChunk
from .schedule_model import OptimisedSchedule, PlannedSortie

STORE_FORMAT = 1  # bump when the stored fields or their meaning change
STORE_FILE = "plan_of_record.json"
# mission sections that never change the schedule (and change from run to run); ``source``,
# the mission file's own path: a copy of the same mission elsewhere flies the same plan (the
# mesh path in it is already absolute)
_IGNORED = ("name", "description", "logging", "security", "faults", "source")


def choice_key(mission: object, chunks: Iterable[SchedulableChunk]) -> str:
    """A digest of what :func:`.optimised_plan.plan_of_record` decides from."""
    digest = hashlib.sha256()
    settings = (dataclasses.asdict(mission) if dataclasses.is_dataclass(mission)
                and not isinstance(mission, type) else {"repr": repr(mission)})
    for name in _IGNORED:
        settings.pop(name, None)
    digest.update(json.dumps({"format": STORE_FORMAT, "mission": settings}, sort_keys=True,
                             default=str).encode())
    for c in sorted(chunks, key=lambda c: c.chunk_id):
        digest.update(json.dumps([c.chunk_id, c.order, sorted(c.depends_on),
                                  c.material_m3]).encode())
        digest.update(np.ascontiguousarray(getattr(c.path, "p", ()), dtype=float).tobytes())
    return digest.hexdigest()


def save_choice(path: Path, key: str, choice: PlanChoice) -> str | None:
    """Store ``choice`` (its record, the solver's schedule and the note; the forecast is not
    needed to fly) under ``key``. Returns None, or why it could not be written."""
    data: dict[str, Any] = {
        "format": STORE_FORMAT, "key": key, "note": choice.note,
        "record": None if choice.record is None else
        {str(c): [uav, start] for c, (uav, start) in sorted(choice.record.items())},
        "optimised": None if choice.optimised is None else dataclasses.asdict(choice.optimised),
    }
    staged = path.with_name(path.name + ".tmp")
    try:
        staged.write_text(json.dumps(data, indent=1))
        os.replace(staged, path)
    except OSError as exc:
        return f"the plan of record could not be stored in {path} ({exc.strerror or exc})"
    return None


def load_choice(path: Path, key: str | None) -> PlanChoice | None:
    """The choice stored under ``key``, or None (no file, another key or format, unreadable).
    ``key`` None takes the choice under whatever key it was stored: a run folder's own copy,
    the plan that run flew, read back to measure the flight against."""
    try:
        data = json.loads(path.read_text())
        if data.get("format") != STORE_FORMAT or (key is not None and data.get("key") != key):
            return None
        record = data["record"]
        optimised = data["optimised"]
        result = None
        if optimised is not None:
            sorties = [PlannedSortie(**s) for s in optimised.pop("sorties")]
            result = OptimisedSchedule(sorties=sorties, **optimised)
        return PlanChoice(None if record is None else
                          {int(c): (str(u), float(t)) for c, (u, t) in record.items()},
                          result, None, data.get("note"))
    except (OSError, ValueError, TypeError, KeyError, AttributeError):
        return None


def stored_plan_of_record(mission: MissionLike, chunks: Sequence[SchedulableChunk],
                          path: Path | None) -> PlanChoice:
    """:func:`.optimised_plan.plan_of_record`, read from ``path`` when a choice for the same
    mission and chunks is stored there, else made and stored; ``source`` says which, for the
    log (None when there was nothing to solve)."""
    from .optimised_plan import plan_of_record, solves_a_plan

    if path is None or not solves_a_plan(mission.run) or not chunks:
        return plan_of_record(mission, chunks)
    key = choice_key(mission, chunks)
    stored = load_choice(path, key)
    if stored is not None:
        stored.source = (f"plan of record: the schedule solved for this plan and fleet before, "
                         f"read from {path} (delete the file to solve again)")
        return stored
    choice = plan_of_record(mission, chunks)
    failed = save_choice(path, key, choice)
    choice.source = failed or f"plan of record: solved and stored in {path}"
    return choice
