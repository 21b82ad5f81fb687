"""Strict lockstep between the emulator and the ground station (sitl_emulator/lockstep.py).

* The gate: the clock may not pass an awaited sample's time plus the latency before it is
  answered; an answered setpoint waits until exactly that time; a hello awaits the next sample.
* Over real MAVLink with a scripted client (pymavlink): the clock stands still until the hello,
  never passes an unanswered sample by more than the latency however slowly the client answers,
  the setpoint is applied at the sample's time plus the latency, and a client that stops
  answering is reported (STATUSTEXT) and given up on after the timeout, so the vehicle's own
  offboard-loss failsafe acts.
"""

from __future__ import annotations

import math
import socket
import time

import pytest
from pymavlink.dialects.v20 import common as mavlink

from sitl_emulator import EmulatedFleet, fleet_of
from sitl_emulator.lockstep import BYE, HELLO, SETPOINT, TICK, LockstepGate
from sitl_emulator.ports import free_udp_port_block


def test_gate_blocks_until_the_awaited_sample_is_answered() -> None:
    gate = LockstepGate(latency=0.02)
    gate.on_sample_sent(0.10, 0.105)
    assert not gate.blocks(0.2)  # not engaged: the wall clock paces it
    gate.on_answer(HELLO, 0.0, 0.0, None)
    gate.on_sample_sent(0.11, 0.115)  # the first sample after the hello is the awaited one
    assert gate.awaited == pytest.approx(0.11)
    assert not gate.blocks(0.13)
    assert gate.blocks(0.134)
    gate.on_answer(SETPOINT, 0.11, 0.16, ("att", None, 0.5))
    assert not gate.blocks(1.0)  # the next promised sample (0.16) has not gone out yet
    assert gate.due(0.129) == [] and gate.due(0.13) == [("att", None, 0.5)]
    gate.on_sample_sent(0.15, 0.155)  # before the promise: not awaited
    assert gate.awaited is None
    gate.on_sample_sent(0.16, 0.165)
    assert gate.blocks(0.1804) and not gate.blocks(0.18)
    gate.on_answer(TICK, 0.16, 0.21, None)  # no setpoint this time: nothing to apply
    assert gate.pending == type(gate.pending)() and not gate.blocks(5.0)
    gate.on_sample_sent(0.21, 0.215)
    gate.on_answer(BYE, 0.0, 0.0, None)
    assert not gate.engaged and not gate.blocks(5.0)


def test_a_promised_sample_already_sent_is_awaited_at_once() -> None:
    gate = LockstepGate(latency=0.05)
    gate.on_answer(HELLO, 0.0, 0.0, None)
    gate.on_sample_sent(1.00, 1.005)
    gate.on_sample_sent(1.01, 1.015)
    gate.on_sample_sent(1.02, 1.025)  # the client is slow: these went out meanwhile
    gate.on_answer(SETPOINT, 1.00, 1.02, None)
    assert gate.awaited == pytest.approx(1.02) and gate.blocks(1.0704)


class Client:
    """A minimal ground station: pymavlink over UDP, answering lockstep by hand."""

    def __init__(self, port: int) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", port))
        self.sock.settimeout(0.05)
        self.mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
        self.parser = mavlink.MAVLink(None)
        self.remote: tuple[str, int] | None = None
        self.odometry: list[float] = []
        self.texts: list[str] = []

    def pump(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            try:
                data, self.remote = self.sock.recvfrom(65535)
            except TimeoutError:
                continue
            for msg in self.parser.parse_buffer(data) or []:
                if msg.get_type() == "ODOMETRY":
                    self.odometry.append(msg.time_usec * 1e-6)
                elif msg.get_type() == "STATUSTEXT":
                    self.texts.append(msg.text)

    def send(self, msg: object) -> None:
        assert self.remote is not None
        self.sock.sendto(msg.pack(self.mav), self.remote)

    def answer(self, kind: int, stamp: float, next_in: float) -> None:
        self.send(mavlink.MAVLink_debug_vect_message(b"LOCKSTEP", int(round(stamp * 1e6)),
                                                     next_in, float(kind), 0.0))

    def attitude(self, thrust: float) -> None:
        self.send(mavlink.MAVLink_set_attitude_target_message(
            0, 1, 1, 0b111, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, thrust))

    def close(self) -> None:
        self.sock.close()


@pytest.fixture
def strict_fleet():
    port = free_udp_port_block(1)
    fleet = EmulatedFleet(fleet_of(1, base_port=port, speed=20.0, lockstep=True,
                                   lockstep_latency=0.02, lockstep_timeout=1.0))
    client = Client(port)
    fleet.start()
    try:
        yield fleet, client
    finally:
        fleet.stop()
        client.close()


def test_the_clock_waits_for_every_answer_and_applies_setpoints_at_their_time(strict_fleet):
    fleet, client = strict_fleet
    client.pump(0.6)  # heartbeats come by the wall clock while the clock stands still
    assert client.remote is not None and fleet.time == 0.0 and not client.odometry
    client.answer(HELLO, 0.0, 0.0)
    client.pump(0.3)
    first = client.odometry[0]
    # the first sample after the hello is awaited: the clock stops at its time + latency
    assert fleet.time <= first + 0.02 + 1e-9, (fleet.time, first)
    held_at = fleet.time
    client.pump(0.3)  # a slow ground station: the clock waits for it
    assert fleet.time == held_at
    client.attitude(0.8)
    client.answer(SETPOINT, first, 0.05)
    client.pump(0.3)
    ap = fleet.vehicles[0].autopilot
    assert ap.offboard is not None and ap.offboard.thrust == pytest.approx(0.8)
    # applied when the clock reached sample time + latency, not when it arrived
    assert ap.offboard.time == pytest.approx(first + 0.02, abs=1.5 * fleet.dt)
    nxt = next(t for t in client.odometry if t >= first + 0.05 - 1e-6)
    assert fleet.time <= nxt + 0.02 + 1e-9


def test_a_silent_ground_station_is_reported_and_given_up_on(strict_fleet):
    fleet, client = strict_fleet
    client.pump(0.3)
    client.answer(HELLO, 0.0, 0.0)
    client.pump(0.3)
    stuck = fleet.time
    client.pump(1.6)  # longer than lockstep_timeout (1 s of wall time)
    assert fleet.time > stuck + 0.5  # running on without us
    assert fleet.lockstep_releases == 1
    assert any("Lockstep: no answer" in t for t in client.texts), client.texts
    assert any("Lockstep: no answer" in text for _, _, text in fleet.vehicles[0].autopilot.log)
    assert math.isfinite(fleet.time)


def test_after_a_release_the_clock_waits_again_only_once_the_client_has_caught_up() -> None:
    gate = LockstepGate(latency=0.02)
    gate.on_answer(HELLO, 0.0, 0.0, None)
    gate.on_sample_sent(1.00, 1.005)
    gate.release()
    for k in range(1, 6):  # the clock ran on: samples up to 1.05 went out unanswered
        gate.on_sample_sent(1.00 + 0.01 * k, 1.005 + 0.01 * k)
    gate.on_answer(SETPOINT, 1.00, 1.05, None)  # an old answer: stays released
    assert not gate.engaged and gate.released and not gate.blocks(9.0)
    gate.on_answer(SETPOINT, 1.05, 1.10, None)  # the newest sample: engaged again
    assert gate.engaged and not gate.released and gate.promise == pytest.approx(1.10)
