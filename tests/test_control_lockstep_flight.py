"""The closed loop flown for minutes on one simulated clock: emulated vehicle, observer, NMPC.

Why: a slow instability (a limit cycle between the NMPC, the disturbance observer and the
vehicle's true attitude loop, mass falling as material is deposited, gusts) only shows after
minutes of flight, and a flight over MAVLink at 10x depends on the machine's load. Here nothing
depends on the wall clock (tests/test_lockstep_flight_support.py), and the bound holds over the
whole flight, window by window, not only at its end.
"""

from __future__ import annotations

import numpy as np
import pytest
from test_lockstep_flight_support import FlightRecord, PaperVehicle, fly

SETTLE = 5.0  # s: the estimate starts at zero with the vehicle 10 % heavier than nominal
WINDOW = 10.0  # s
BOUND = 0.05  # m per axis: the paper's few-centimetre tracking (markers within 5 cm)


class LayeredPerimeter:
    """A print-like reference: a rectangle's perimeter at 0.1 m/s, 0.02 m up each lap."""

    def __init__(self, size: tuple[float, float] = (1.0, 0.6), z0: float = 1.0,
                 speed: float = 0.1, layer: float = 0.02, laps: int = 4) -> None:
        w, h = size
        corners = np.array([[0.0, 0.0], [w, 0.0], [w, h], [0.0, h], [0.0, 0.0]])
        lap = 2.0 * (w + h)
        self.duration = laps * lap / speed
        self.t = np.arange(0.0, self.duration + 1e-9, 0.02)
        s = (self.t * speed) % lap
        edge = np.cumsum([0.0, w, h, w, h])
        k = np.clip(np.searchsorted(edge, s, side="right") - 1, 0, 3)
        a = (s - edge[k]) / np.diff(edge)[k]
        xy = corners[k] + (corners[k + 1] - corners[k]) * a[:, None]
        lap_index = np.floor(self.t * speed / lap)
        # the layer change climbs over the first 0.5 s of a lap (the slicer's z hop is gentle)
        climb = np.clip((s / speed) / 0.5, 0.0, 1.0)
        z = z0 + layer * (np.maximum(lap_index - 1 + climb, 0.0))
        self.p = np.column_stack([xy, z])
        self.v = np.gradient(self.p, self.t, axis=0)

    def sample(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        tq = np.atleast_1d(np.asarray(t, dtype=float))
        p = np.column_stack([np.interp(tq, self.t, self.p[:, i]) for i in range(3)])
        v = np.column_stack([np.interp(tq, self.t, self.v[:, i]) for i in range(3)])
        return p, v


def window_errors(rec: FlightRecord) -> np.ndarray:
    """Largest |error| per axis in each WINDOW after SETTLE, (windows, 3)."""
    t = np.asarray(rec.t)
    e = np.abs(rec.error())
    starts = np.arange(SETTLE, t[-1] - 1.0, WINDOW)
    return np.array([e[(t >= a) & (t < a + WINDOW)].max(axis=0) for a in starts])


# material deposited three times faster than printing does, so that the fall of the mass
# (and the rise of the thrust gain) of a whole 250 s sortie happens within this flight
FAST_DEPLETION = PaperVehicle(flow_m3_s=3 * 0.1 * 0.02 * 0.1)


@pytest.fixture(scope="module")
def path() -> LayeredPerimeter:
    return LayeredPerimeter()


def test_a_long_print_stays_within_a_few_centimetres_all_along(path: LayeredPerimeter) -> None:
    """128 s extruding until the load is gone (mass down by a third), gusts, a 0.05 s setpoint
    latency: every 10 s window within the bound, and the last no worse than the first."""
    rec = fly(path, path.duration, vehicle=FAST_DEPLETION, delay=0.05,
              extrude=lambda t: True)
    w = window_errors(rec)
    assert len(w) >= 12
    assert np.all(w <= BOUND), w.round(3)
    assert w[-3:].max() <= max(2.0 * w[:3].max(), 0.02), w.round(3)  # no slow growth
    inputs = np.asarray(rec.inputs)
    assert inputs[-1, 0] < inputs[len(inputs) // 10, 0] - 0.8  # the mass did fall
    # offset-free: the estimate follows the true unmodelled acceleration
    est, res = np.asarray(rec.estimate), np.asarray(rec.residual)
    late = np.asarray(rec.t) > 60.0
    assert abs(est[late, 2].mean() - res[late, 2].mean()) < 0.05


def test_late_lost_and_reordered_odometry_do_not_destabilise_it(path: LayeredPerimeter) -> None:
    """Bursts of lost samples (0.3 s every 7 s), one in 25 samples overtaken by its successor,
    a jittered latency: the observer skips what it cannot use and the bound still holds."""
    def network(t: float) -> str:
        k = int(round(t * 100))
        if (t % 7.0) > 6.7:
            return "drop"
        return "late" if k % 25 == 0 else ""

    rec = fly(path, 60.0, vehicle=FAST_DEPLETION, delay=0.03, delay_jitter=0.05,
              extrude=lambda t: True, sample_filter=network, seed=3)
    w = window_errors(rec)
    assert np.all(w <= BOUND), w.round(3)


def test_a_starved_control_loop_is_caught_by_the_same_bound(path: LayeredPerimeter) -> None:
    """The mechanism of issue 21: the NMPC (steps of 0.05 s, rate limit per step) stepped only
    every 0.2 s, as it was when odometry backed up behind a loaded ground station. The roll
    input slews at a quarter of its design rate and each input is held four times longer than
    predicted: the loop diverges to decimetres within seconds; the bound above sees it."""
    rec = fly(path, 40.0, vehicle=FAST_DEPLETION, delay=0.05, extrude=lambda t: True,
              control_period=0.2)
    w = window_errors(rec)
    assert w.max() > 4 * BOUND, w.round(3)
