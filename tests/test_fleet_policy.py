"""The fleet policy shared by the forecast and the runner: live rule, deadlocks, models."""

from __future__ import annotations

import numpy as np
import pytest

from groundstation.fleet.flight.legs import PolylinePath
from groundstation.fleet.scheduling.allocation import Allocator, Job, UavRecord, UavState
from groundstation.fleet.scheduling.deconfliction import (
    LiveUav,
    UavShape,
    live_actions,
    uav_distance,
)
from groundstation.fleet.scheduling.policy import (
    BACK_OFF_AFTER,
    STEP_ASIDE_AFTER,
    FleetPolicy,
    TransitModel,
    battery_drain_per_s,
    endurance_s,
    live_priority,
    print_started,
    shape_from_mission,
    stretch,
    vertical_motion,
)
from groundstation.mission import load_mission

POLICY = FleetPolicy(allocation="parallel", separation=1.0, shape=UavShape())


def line(a, b, n: int = 6) -> np.ndarray:
    return np.linspace(np.asarray(a, float), np.asarray(b, float), n)


def test_a_uav_whose_way_is_clear_goes_and_one_that_would_come_too_close_holds() -> None:
    first = LiveUav("a", np.array([0.0, 0, 3]), line([0, 0, 3], [1, 0, 3]), 10.0)
    # b would fly to 0.2 m beside a's stretch: it holds, a goes
    second = LiveUav("b", np.array([3.0, 0, 3]), line([3, 0, 3], [1.2, 0, 3]), 1.0)
    far = LiveUav("c", np.array([20.0, 0, 3]), line([20, 0, 3], [21, 0, 3]), 0.0)
    acts = POLICY.decide_live([first, second, far])
    assert acts == {"a": "go", "b": "hold", "c": "go"}


def test_two_uavs_side_by_side_both_blocked_one_is_let_go() -> None:
    # two UAVs 1.02 m apart (less than separation + margin) flying parallel: each one's stretch
    # stays as close to where the other stands, so the plain rule holds both for ever (the
    # kind of wait the paper mission's forecast died of); moving parallel does not reduce the
    # clearance, so the deadlock rule lets the first by priority go
    a = LiveUav("a", np.array([0.0, 0, 3]), line([0, 0, 3], [0, 1, 3]), 5.0)
    b = LiveUav("b", np.array([1.62, 0, 3]), line([1.62, 0, 3], [1.62, 1, 3]), 1.0)
    clearance = float(uav_distance(a.position, b.position, POLICY.shape)[0])
    assert POLICY.separation < clearance < POLICY.separation + POLICY.live_margin
    plain = live_actions([a, b], POLICY.separation, POLICY.shape, POLICY.live_margin,
                         back_off="in_way")
    assert plain == {"a": "hold", "b": "hold"}  # the rule alone: nobody moves again
    assert POLICY.decide_live([a, b]) == {"a": "go", "b": "hold"}


def test_one_uav_above_another_moving_towards_it_the_lower_priority_backs_off() -> None:
    # b climbs out of a chunk straight below a, which descends towards it: neither may move
    # on, neither move keeps the clearance; the lower priority one backs off the way it came
    a = LiveUav("a", np.array([0.0, 0, 4.0]), line([0, 0, 4.0], [0, 0, 3.0]), 5.0,
                behind=line([0, 0, 4.0], [0, 0, 4.3], 3))
    b = LiveUav("b", np.array([0.0, 0, 1.9]), line([0, 0, 1.9], [0, 0, 2.9]), 1.0,
                behind=line([0, 0, 1.9], [0, 0, 1.6], 3))
    acts = POLICY.decide_live([a, b])
    assert acts["b"] == "back" and acts["a"] == "hold"
    # the other way round in priority: the other one yields
    acts = POLICY.decide_live([LiveUav("a", a.position, a.ahead, 0.5, a.behind), b])
    assert acts["a"] == "back" and acts["b"] == "hold"


def test_a_uav_that_cannot_move_either_way_is_reported_as_held_not_moved() -> None:
    # no way back and no safe way on: the rule does not invent a move that closes the gap
    a = LiveUav("a", np.array([0.0, 0, 4.0]), line([0, 0, 4.0], [0, 0, 3.0]), 5.0)
    b = LiveUav("b", np.array([0.0, 0, 1.9]), line([0, 0, 1.9], [0, 0, 2.9]), 1.0)
    assert POLICY.decide_live([a, b]) == {"a": "hold", "b": "hold"}


def test_live_priority_tiers() -> None:
    printing = live_priority("print", 10.0, False, 0.0)
    staged = live_priority("stage", 100.0, True, 0.0)
    high = live_priority("transit", 100.0, True, 0.0)
    column = live_priority("transit", 100.0, False, 0.0)
    leaving = live_priority("home", None, False, 0.0)
    assert printing > staged and printing > high > column
    assert leaving > column  # leaving the structure frees the way of those coming
    assert live_priority("transit", 100.0, True, BACK_OFF_AFTER) < column  # gives way to all
    assert live_priority("print", 1.0, False, BACK_OFF_AFTER) == live_priority("print", 1.0,
                                                                               False, 0.0)


def test_live_rule_only_in_parallel_with_two_uavs_flying() -> None:
    assert POLICY.live_rule_applies(2)
    assert not POLICY.live_rule_applies(1)
    assert not FleetPolicy(allocation="sequential").live_rule_applies(3)


def test_battery_model_from_the_battery_energy() -> None:
    assert endurance_s(100.0) == pytest.approx(1440.0)  # 100 Wh at 250 W
    assert battery_drain_per_s(50.0) == pytest.approx(1.0 / 720.0)


def test_transit_altitudes_are_stacked_a_full_uav_and_the_separation_apart() -> None:
    top = 1.5
    alts = [POLICY.transit_altitude(i, top) for i in range(3)]
    step = POLICY.altitude_step
    assert alts[0] == pytest.approx(top + step)
    assert np.diff(alts) == pytest.approx([step, step])
    # two UAVs at neighbouring altitudes, one straight above the other, keep the separation
    gap = uav_distance([0, 0, alts[0]], [0, 0, alts[1]], POLICY.shape)[0]
    assert gap >= POLICY.separation
    pts = POLICY.corridor_points(np.array([0, 0, 0.0]), np.array([3, 0, 1.0]), alts[0])
    assert pts[1][2] == pts[2][2] == pytest.approx(alts[0])


def test_shape_follows_the_mission(demo_mission_path) -> None:
    mission = load_mission(demo_mission_path)
    shape = shape_from_mission(mission)
    assert shape.body_radius == mission.run.body_radius
    assert shape.extruder_length == mission.extruder.length
    policy = FleetPolicy.from_mission(mission)
    assert policy.separation == mission.run.separation
    assert policy.allocation == mission.run.allocation


def test_service_rule_skips_a_uav_as_good_as_fresh_and_services_a_spent_one() -> None:
    jobs = {0: Job(0, 0, (), 0.5, 100.0, 4), 1: Job(1, 1, (), 0.5, 100.0, 4)}
    alloc = Allocator(jobs, policy="parallel")
    fresh = UavRecord("a", material_m3=0.98, material_capacity_m3=1.0, battery_fraction=0.97)
    spent = UavRecord("a", material_m3=0.1, material_capacity_m3=1.0, battery_fraction=0.4)
    other = UavRecord("b", material_m3=1.0, material_capacity_m3=1.0, state=UavState.IDLE)
    assert not POLICY.needs_service(alloc, fresh, [other])
    # the spent UAV cannot carry a chunk: it is serviced even though jobs are waiting
    assert POLICY.needs_service(alloc, spent, [other])


def fly_live_rule(legs: dict[str, tuple[str, PolylinePath, float, float, float]],
                  steps: int = 300, dt: float = 0.5) -> tuple[dict[str, float], float]:
    """Fly UAVs along their legs under the live rule, as the runner does (one leg per UAV,
    the clock stops on "hold" and runs back on "back"). ``legs[name] = (kind, path, s,
    chain, altitude)``. Returns each UAV's progress at the end and the smallest clearance."""
    s = {n: leg[2] for n, leg in legs.items()}
    held = dict.fromkeys(legs, 0.0)
    closest = np.inf
    for _ in range(steps):
        views = []
        for n, (kind, path, _, chain, altitude) in legs.items():
            here = path.sample(np.array([s[n]]))[0][0]
            ahead, behind = stretch(path, s[n], path.duration, POLICY.lookahead, dt)
            views.append(LiveUav(n, here, ahead, live_priority(
                kind, chain, here[2] >= altitude - 1e-3, held[n],
                vertical_motion(here, ahead)), behind))
        a, b = views
        closest = min(closest, float(uav_distance(a.position, b.position, POLICY.shape)[0]))
        acts = POLICY.decide_live(views)
        for n, act in acts.items():
            held[n] = 0.0 if act == "go" else held[n] + dt
            step = dt if act == "go" else -dt if act == "back" else 0.0
            s[n] = min(max(0.0, s[n] + step), legs[n][1].duration)
        if all(s[n] >= legs[n][1].duration for n in legs):
            break
    return s, closest


def test_a_uav_climbing_out_beside_the_column_another_comes_down_is_let_out() -> None:
    # the pavilion's livelock: "dep" leaves the chunk it printed, climbing to its altitude
    # (6 m) 1.26 m beside where "arr" waits at its own altitude (4.27 m) to come down. Ranked
    # by altitude alone, "arr" went first at the top of its column, ranked below "dep" one
    # step down, backed up, went first again... and "dep" never got out
    transit = TransitModel()
    arr_path = PolylinePath(POLICY.corridor_points([-3.0, 2.94, 2.0], [1.17, 2.94, 1.2], 4.27),
                            transit.speed, transit.accel)
    at_stage = transit.time(4.27 - 2.0) + transit.time(4.17)  # climbed, crossed: above its chunk
    dep_path = PolylinePath(POLICY.corridor_points([2.43, 2.94, 2.25], [6.0, 6.0, 0.5], 6.0),
                            transit.speed, transit.accel)
    end, closest = fly_live_rule({"arr": ("transit", arr_path, at_stage, 39.0, 4.27),
                                  "dep": ("home", dep_path, 0.0, None, 6.0)})
    assert end == {"arr": arr_path.duration, "dep": dep_path.duration}
    assert closest >= POLICY.separation


def test_climbing_out_ranks_above_crossing_and_coming_down_keeps_its_tier() -> None:
    climbing = live_priority("home", None, False, 0.0, "up")
    crossing = live_priority("transit", 100.0, True, 0.0, "level")
    top_of_descent = live_priority("transit", 100.0, True, 0.0, "down")
    one_step_down = live_priority("transit", 100.0, False, 0.0, "down")
    assert live_priority("print", 1.0, False, 0.0) > climbing > crossing > top_of_descent
    assert top_of_descent == one_step_down  # backing up its descent does not flip its rank
    # held for long, a climbing UAV keeps its rank (an arrival it let pass would block it)
    assert live_priority("home", None, False, BACK_OFF_AFTER, "up") == climbing
    assert vertical_motion(np.zeros(3), line([0, 0, 0], [0, 0, 1])) == "up"
    assert vertical_motion(np.zeros(3), line([0, 0, 0], [1, 0, -1])) == "down"
    assert vertical_motion(np.zeros(3), np.zeros((0, 3))) == "level"


def test_a_printer_stalled_in_another_printers_way_steps_aside_the_lower_first() -> None:
    # "low" has just come down at the start of its chunk, beside where "high" prints on
    # towards it: neither can go on, and "low" has no way back along its own path
    high_path = line([-1.5, 0.0, 1.0], [-0.2, 0.0, 1.0])
    low_here = np.array([0.9, 0.0, 1.0])

    def views(stalled: float, printing: bool = True) -> list[LiveUav]:
        return [LiveUav("high", high_path[0], high_path, live_priority("print", 90.0, False, 0.0),
                        line(high_path[0], [-1.6, 0.0, 1.0], 3), may_step_aside=printing,
                        stalled_s=stalled),
                LiveUav("low", low_here, line(low_here, [-0.4, 0.0, 1.0]),
                        live_priority("print", 30.0, False, 0.0), None,
                        may_step_aside=printing, stalled_s=stalled)]

    assert "aside" not in POLICY.decide_live(views(STEP_ASIDE_AFTER - 1.0)).values()
    acts = POLICY.decide_live(views(STEP_ASIDE_AFTER))
    assert acts["low"] == "aside" and acts["high"] != "aside"
    # only printers step aside (a transit has its own way back and the hold rules)
    assert "aside" not in POLICY.decide_live(views(100.0, printing=False)).values()
    # one at a time: none while another is on its way up
    climbing = LiveUav("up", np.array([5.0, 5.0, 2.0]), line([5.0, 5.0, 2.0], [5.0, 5.0, 3.0]),
                       live_priority("transit", 10.0, False, 0.0, "up"), stepping_aside=True)
    assert "aside" not in POLICY.decide_live([*views(100.0), climbing]).values()


def test_a_printer_beside_a_held_climb_out_steps_aside_itself() -> None:
    # the pavilion, 4 UAVs: uav3 stepped aside and climbs straight up from 0.7 m, and uav4
    # prints 1.4 m beside it at 1.93 m. The live rule holds the climb and backs uav4 off and
    # holds it by turns, so neither gains ground; with uav3 "on its way up" uav4 could not
    # step aside either, and the two waited for each other 1100 s
    up = LiveUav("uav3", np.array([1.28, -2.95, 0.7]),
                 line([1.28, -2.95, 0.7], [1.28, -2.95, 1.2])[1:],
                 live_priority("transit", 10.0, False, 0.0, "up"), stepping_aside=True)
    printer = LiveUav("uav4", np.array([-0.09, -2.94, 1.93]),
                      line([-0.09, -2.94, 1.93], [0.1, -2.94, 1.93])[1:],
                      live_priority("print", 90.0, False, 0.0),
                      line([-0.09, -2.94, 1.93], [-0.3, -2.94, 1.93], 4)[1:],
                      may_step_aside=True, stalled_s=STEP_ASIDE_AFTER)
    acts = POLICY.decide_live([up, printer])
    assert acts == {"uav3": "hold", "uav4": "aside"}


def test_the_way_aside_goes_up_over_its_pad_then_back_over_and_down_to_the_run_up() -> None:
    up, back = POLICY.step_aside_points([1.0, 2.0, 1.5], [1.2, 2.0, 1.5], 6.0, [4.0, 5.0])
    assert np.allclose(up[0], [1.0, 2.0, 1.5]) and np.allclose(up[1], [1.0, 2.0, 6.0])
    assert np.allclose(up[-1], [4.0, 5.0, 6.0])  # over its pad, at its altitude
    assert up[1:, 2].min() >= 6.0 - 1e-9  # no sideways move below its altitude
    assert np.allclose(back[0], up[-1]) and np.allclose(back[-1], [1.2, 2.0, 1.5])
    assert back[:, 2].min() >= 1.5 - 1e-9


def test_a_printer_aside_comes_back_only_once_its_neighbour_has_left() -> None:
    # the rest of its sortie: 20 s back down to x = 0 and printing there; the neighbour prints
    # 1.2 m away for another 60 s, then climbs out and flies off
    t = np.arange(0.0, 80.0, 0.5)
    mine = (t, np.column_stack([np.zeros_like(t), np.zeros_like(t),
                                np.clip(6.0 - 0.3 * t, 1.0, None)]))
    theirs_t = np.arange(0.0, 90.0, 0.5)
    x = np.where(theirs_t < 60.0, 1.2, 1.2 + 0.6 * (theirs_t - 60.0))
    theirs = (theirs_t, np.column_stack([x, np.zeros_like(x), np.ones_like(x)]))
    assert not POLICY.rejoin_clear(mine, [theirs])
    later = (theirs_t - 75.0, theirs[1])  # the same, 75 s on: it has gone
    assert POLICY.rejoin_clear(mine, [later])
    assert POLICY.rejoin_clear(mine, [])


def test_of_two_printers_waiting_aside_the_first_to_step_aside_goes_back_first() -> None:
    first, second = (100.0, "uav3"), (140.0, "uav1")
    assert POLICY.rejoin_yields_to(first, None)  # anyone not waiting counts
    assert POLICY.rejoin_yields_to(second, first)  # the later one waits for the first
    assert not POLICY.rejoin_yields_to(first, second)  # the first does not wait for it
    tie_a, tie_b = (100.0, "uav1"), (100.0, "uav2")  # the same instant: by name, one way only
    assert POLICY.rejoin_yields_to(tie_b, tie_a) != POLICY.rejoin_yields_to(tie_a, tie_b)


def test_a_print_still_coming_down_to_its_first_bead_ranks_as_a_descent() -> None:
    """Found on the paper ring's plan of record with 8 UAVs (benchmarks/fleet.py): a printer
    stepping aside straight up below one coming down to the start of its chunk; both ranked
    as printing, the one above went a step down and a step back for ever and the one below
    never got out. Before its first bead a print can still go back up: it yields."""
    from types import SimpleNamespace

    path = SimpleNamespace(extrude_intervals=np.array([[4.0, 6.0]]))  # first bead at 4 s
    assert not print_started(path, 1.0) and print_started(path, 4.0)
    assert print_started(SimpleNamespace(extrude_intervals=np.zeros((0, 2))), 0.0)
    coming_down = live_priority("print", 500.0, False, 0.0, "down", started=False)
    climbing_aside = live_priority("transit", 10.0, False, 0.0, "up")
    assert coming_down < climbing_aside < live_priority("print", 10.0, False, 0.0, "down")
    assert coming_down == live_priority("transit", 500.0, False, 0.0, "down")


def test_a_printer_stepping_aside_beside_a_higher_way_is_let_climb_out() -> None:
    # the pavilion's plan of record with four UAVs: uav3 printing along a wall towards uav2,
    # which has stepped aside and climbs straight up 1.8 m away. uav2 stands in uav3's way
    # (uav3 holds), and uav3's way rises 5 cm above uav2's body, so uav2's climb passes a
    # millimetre closer to it on its way out. Counted as coming deeper into the way, that held
    # uav2 for 420 s, and no other printer may step aside while one is on its way up; the
    # deadlock rule of the whole fleet never came: the other two printed on elsewhere.
    far = LiveUav("uav1", np.array([20.0, 0, 0.9]), line([20, 0, 0.9], [20, 0.2, 0.9]), 3.5)
    printer = LiveUav("uav3", np.array([0.0, 0.0, 0.9]),
                      line([0.0, 0.0, 0.9], [0.01, 0.27, 0.97], 10)[1:], 3.0)
    aside = LiveUav("uav2", np.array([-0.02, 1.8, 0.92]),
                    line([-0.02, 1.8, 0.92], [-0.02, 1.8, 1.67], 16)[1:], 2.0,
                    stepping_aside=True)
    top = np.array([[-0.02, 1.8, 1.67]])
    way_end = np.array([[0.01, 0.27, 0.97]])
    here = float(uav_distance(aside.position, way_end[0], POLICY.shape)[0])
    assert float(uav_distance(top, way_end, POLICY.shape)[0]) > here  # out of it at the top
    # the live rule itself lets it out (the group deadlock rule below would too, a step later)
    acts = live_actions([far, printer, aside], POLICY.separation, POLICY.shape,
                        POLICY.live_margin, back_off="in_way")
    assert acts == {"uav1": "go", "uav3": "hold", "uav2": "go"}
    assert POLICY.decide_live([far, printer, aside]) == acts


def test_a_pair_that_holds_each_other_up_is_let_go_while_others_fly_on() -> None:
    # the side-by-side pair of the test above, with a third UAV printing 20 m away: the fleet
    # as a whole never holds, but the pair does, and the deadlock rule is the pair's
    a = LiveUav("a", np.array([0.0, 0, 3]), line([0, 0, 3], [0, 1, 3]), 5.0)
    b = LiveUav("b", np.array([1.62, 0, 3]), line([1.62, 0, 3], [1.62, 1, 3]), 1.0)
    far = LiveUav("c", np.array([20.0, 0, 3]), line([20, 0, 3], [20, 1, 3]), 9.0)
    assert [sorted(u.name for u in g) for g in POLICY.held_groups(
        [a, b, far], {"a": "hold", "b": "hold", "c": "go"})] == [["a", "b"]]
    assert POLICY.decide_live([a, b, far]) == {"a": "go", "b": "hold", "c": "go"}
    # a UAV that could reach the pair this step belongs to its group: one that goes keeps
    # the pair from counting as stuck (the live rule already moves one of them)
    near = LiveUav("c", np.array([3.5, 0, 3]), line([3.5, 0, 3], [3.5, 1, 3]), 9.0)
    assert POLICY.held_groups([a, b, near], {"a": "hold", "b": "hold", "c": "go"}) == []
