"""Mesh decomposition: BSP tree of planar cuts chosen by beam search, and the print order.

Public API: :func:`plan_mission` and :func:`write_plan_outputs` (the whole planner),
:func:`load_mesh` (checked mesh loading), and the ``plan.json`` contract
(:class:`Plan`, :class:`PlanChunk`, :class:`PlanPlane`, :func:`read_plan`, :func:`write_plan`).
"""

from .beam_search import SearchProgress
from .mesh_io import load_mesh
from .plan_file import Plan, PlanChunk, PlanPlane, read_plan, write_plan
from .planner import (
                      PlanResult,
                      load_cached_plan,
                      plan_mission,
                      plan_settings_hash,
                      write_plan_outputs,
)

__all__ = [
    "Plan", "PlanChunk", "PlanPlane", "PlanResult", "SearchProgress", "load_cached_plan",
    "load_mesh", "plan_mission", "plan_settings_hash", "read_plan", "write_plan",
    "write_plan_outputs",
]
