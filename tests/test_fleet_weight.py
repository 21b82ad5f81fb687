"""The fleet-aware search term: its pieces on hand-made chunks, and the search with it on/off."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from groundstation.mission import load_mission
from groundstation.planning import plan_mission
from groundstation.planning.fleet_weight import (
    FleetWeight,
    footprint_conflicts,
    greedy_clique,
    heaviest_chain,
    makespan_bound,
    parallel_share,
    print_time_estimate,
)

ROOT = Path(__file__).resolve().parents[1]


def test_heaviest_chain_follows_the_dependency_graph():
    # 0 carries 1 and 2, both carry 3: the heavy way is 0 -> 2 -> 3
    assert heaviest_chain([1.0, 2.0, 5.0, 1.0], {1: (0,), 2: (0,), 3: (1, 2)}) == 7.0
    assert heaviest_chain([1.0, 2.0], {}) == 2.0


def test_footprints_conflict_within_the_clearance_only():
    lo = np.array([[0, 0, 0], [1.5, 0, 0], [5, 0, 0]], dtype=float)
    hi = np.array([[1, 1, 1], [2.5, 1, 1], [6, 1, 1]], dtype=float)
    near = footprint_conflicts(lo, hi, 1.0)
    assert near[0, 1] and near[1, 0]  # 0.5 m apart
    assert not near[0, 2] and not near[1, 2]  # 2.5 m and more
    assert not near.diagonal().any()
    assert greedy_clique(np.array([3.0, 4.0, 10.0]), near) == 10.0  # 2 alone beats 0 + 1
    assert greedy_clique(np.array([3.0, 4.0, 5.0]), near) == 7.0


def test_share_rewards_short_chains_and_spread_chunks():
    lo = np.array([[10.0 * i, 0, 0] for i in range(4)])
    hi = lo + 1.0
    weight = FleetWeight(1.0, uavs=4, clearance=1.6)
    spread = parallel_share([1, 1, 1, 1], {}, lo, hi, weight)
    stacked = parallel_share([1, 1, 1, 1], {1: (0,), 2: (1,), 3: (2,)}, lo, hi, weight)
    crowded = parallel_share([1, 1, 1, 1], {}, np.zeros((4, 3)), np.ones((4, 3)), weight)
    assert spread == pytest.approx(0.25)  # four UAVs, nothing in the way
    assert stacked == pytest.approx(1.0)  # one chain: a fleet cannot help
    assert crowded == pytest.approx(1.0)  # all within the clearance of each other
    bound = makespan_bound([100, 50], {1: (0,)}, lo[:2], hi[:2], weight)
    assert bound["parallel_bound_s"] == pytest.approx(150.0)
    assert bound["sequential_s"] == pytest.approx(150.0)


def test_print_time_estimate_counts_beads_and_layer_changes():
    slicer = load_mission(ROOT / "missions/paper_rectangle.toml").slicer
    # 0.01 m^3 of 0.1 m x 0.02 m beads at 0.1 m/s is 50 s; 0.2 m is 10 layers of 1 s hover
    expected = 0.01 / (slicer.bead_width * slicer.layer_height * slicer.print_speed) \
        + 10 * slicer.layer_hover
    assert print_time_estimate(0.01, 0.2, slicer) == pytest.approx(expected)


@pytest.fixture(scope="module")
def fleet_mission():
    return load_mission(ROOT / "missions/fleet_parallel.toml")


def test_weight_off_is_the_papers_search(fleet_mission):
    assert fleet_mission.search.g_fleet == 0.0
    paper = plan_mission(fleet_mission)
    assert paper.search.best.fleet_share == 0.0  # not even computed
    assert len(paper.plan.chunks) == 18  # the paper's plan (5 planes, 18 chunks)
    assert len(paper.plan.planes) == 5


def test_weight_on_lowers_the_parallel_share(fleet_mission, tmp_path):
    paper = plan_mission(fleet_mission)
    weighted = plan_mission(dataclasses.replace(
        fleet_mission, search=dataclasses.replace(fleet_mission.search, g_fleet=1000.0)))
    assert weighted.search.best.fleet_share > 0
    assert weighted.plan.settings_hash != paper.plan.settings_hash
    ours = weighted.plan.fleet
    theirs = paper.plan.fleet
    assert max(ours["parallel_bound_s"], ours["clique_s"]) / ours["sequential_s"] < \
        max(theirs["parallel_bound_s"], theirs["clique_s"]) / theirs["sequential_s"]


def test_plan_json_keeps_print_times_and_the_fleet_bound(fleet_mission, tmp_path):
    from groundstation.planning import write_plan_outputs

    plan = write_plan_outputs(plan_mission(fleet_mission), tmp_path)
    assert plan.fleet["uavs"] == 4
    assert plan.fleet["parallel_bound_s"] >= plan.fleet["sequential_s"] / 4
    assert all(c.print_time_s and c.print_time_s > 0 for c in plan.chunks)
    assert sum(c.print_time_s for c in plan.chunks) == pytest.approx(
        plan.fleet["sequential_s"], rel=1e-3)
