"""Fault injection in the emulator, each fault measured from the outside over UDP."""

from __future__ import annotations

import statistics

import pytest
from pymavlink.dialects.v20 import common as mavlink
from test_faults_support import HOLD, start, stop

from sitl_emulator import SitlConfigError, VehicleConfig
from sitl_emulator.config import (
    DisturbanceConfig,
    FaultConfig,
    MocapConfig,
    config_from_dict,
)


@pytest.fixture
def fleets():
    started = []

    def make(*args, **kwargs):
        fleet, gcs = start(*args, **kwargs)
        started.append((fleet, gcs))
        return fleet, gcs

    yield make
    for fleet, gcs in started:
        stop(fleet, gcs)


def _seq_span_received(msgs) -> tuple[int, int]:
    """(messages received, messages sent) judged from the 8-bit sequence numbers."""
    sent, last = 1, msgs[0].get_seq()
    for m in msgs[1:]:
        sent += (m.get_seq() - last) % 256
        last = m.get_seq()
    return len(msgs), sent


def test_fault_keys_default_to_nothing_and_are_validated():
    config = config_from_dict({})
    assert config.faults == FaultConfig()
    assert config.faults.loss_to_vehicle_percent == 0 and config.faults.jitter == 0
    assert config.vehicles[0].link_drop_duration == 0 and config.vehicles[0].reboot_at == 0
    with pytest.raises(SitlConfigError) as err:
        config_from_dict({"faults": {"loss_to_vehicle_percent": 120, "jitter": -1,
                                     "wind_factr": 2},
                          "vehicles": [{"motor_factor": 0.1, "battery_drain_factor": "x"}]})
    text = str(err.value)
    for key in ("faults.loss_to_vehicle_percent", "faults.jitter", "faults.wind_factr",
                "vehicles[0].motor_factor", "vehicles[0].battery_drain_factor"):
        assert key in text


def test_packet_loss_from_the_vehicle_shows_as_sequence_gaps(fleets):
    fleet, (g,) = fleets(speed=4.0, faults=FaultConfig(loss_from_vehicle_percent=30.0))
    g.read(2.0)
    received, sent = _seq_span_received([h.msg for h in g.heard])
    assert sent > 500
    assert 0.6 < received / sent < 0.8
    counters = fleet.endpoints[0].link.counters
    assert counters.lost_random[1] > 0 and counters.lost_random[0] == 0


def test_packet_loss_to_the_vehicle_loses_commands(fleets):
    fleet, (g,) = fleets(speed=4.0, faults=FaultConfig(loss_to_vehicle_percent=40.0))
    g.wait("HEARTBEAT")
    mark = len(g.heard)
    for _ in range(200):
        g.send(mavlink.MAVLink_command_long_message(
            1, 1, mavlink.MAV_CMD_GET_MESSAGE_INTERVAL, 0, 30, 0, 0, 0, 0, 0, 0))
        g.read(0.003)
    g.read(0.5)
    acks = [h for h in g.heard[mark:] if h.msg.get_type() == "COMMAND_ACK"]
    assert 0.45 < len(acks) / 200 < 0.75


def test_latency_and_jitter_delay_and_reorder_datagrams(fleets):
    fleet, (g,) = fleets(speed=1.0, faults=FaultConfig(latency=0.1, jitter=0.1))
    g.read(2.0)
    att = [h for h in g.heard if h.msg.get_type() == "ATTITUDE"]
    assert len(att) > 20
    # nothing can arrive before it was stamped plus the latency (simulation time)
    delays = [h.sim_time - h.msg.time_boot_ms / 1000.0 for h in att]
    assert min(delays) >= 0.1 - 0.005
    assert statistics.pstdev(delays) > 0.015  # spread by the jitter
    stamps = [h.msg.time_boot_ms for h in att]
    assert any(b < a for a, b in zip(stamps, stamps[1:]))  # jitter reorders
    # towards the vehicle: TIMESYNC answered with the vehicle's clock when it got the request
    sent_at = fleet.time
    g.send(mavlink.MAVLink_timesync_message(0, 1))
    reply = g.wait("TIMESYNC", where=lambda m: m.ts1 == 1)
    assert reply is not None and reply.tc1 / 1e9 - sent_at >= 0.1 - 0.005


def test_link_drop_silences_both_directions_for_its_duration(fleets):
    fleet, (g,) = fleets([VehicleConfig(link_drop_at=1.0, link_drop_duration=2.0)], speed=4.0)
    g.read(0.15)
    assert g.wait("HEARTBEAT") is not None
    while fleet.time < 1.3:
        g.read(0.02)
    before = fleet.endpoints[0].received
    g.send(mavlink.MAVLink_command_long_message(1, 1, mavlink.MAV_CMD_GET_MESSAGE_INTERVAL, 0,
                                                30, 0, 0, 0, 0, 0, 0))
    while fleet.time < 4.0:
        g.read(0.05)
    assert fleet.endpoints[0].received == before  # the command in the drop never arrived
    stamps = sorted(m.time_boot_ms / 1000.0 for m in g.of("ATTITUDE"))
    gaps = [(a, b) for a, b in zip(stamps, stamps[1:]) if b - a > 0.2]
    assert len(gaps) == 1
    (a, b), = gaps
    assert a == pytest.approx(1.0, abs=0.05) and b == pytest.approx(3.0, abs=0.05)
    # and the run-time API cuts it again
    fleet.drop_link(0, 1.0)
    cut = fleet.time
    while fleet.time < cut + 1.5:
        g.read(0.05)
    late = [m.time_boot_ms / 1000.0 for m in g.of("ATTITUDE") if m.time_boot_ms / 1000 > cut]
    assert late and min(late) >= cut + 1.0 - 0.05


def test_mocap_dropouts_lose_odometry_in_bursts(fleets):
    fleet, (g,) = fleets(speed=4.0, mocap=MocapConfig(dropout_rate=0.3, dropout_duration=0.1))
    g.read(2.0)
    stamps = [m.time_usec for m in g.of("ODOMETRY")]
    span = (stamps[-1] - stamps[0]) / 1e6
    expected = span * 100.0 + 1
    assert 0.55 < len(stamps) / expected < 0.85
    gaps = [(b - a) / 1e6 for a, b in zip(stamps, stamps[1:])]
    assert max(gaps) > 0.1  # a burst, not isolated samples
    assert fleet.vehicles[0].mocap.dropped > 0


def _climb(h) -> float:
    """Height climbed (m, NED z up) by the last LOCAL_POSITION_NED heard."""
    return -h.of("LOCAL_POSITION_NED")[-1].z


def test_weak_motor_and_sagging_battery_climb_less_and_drain_faster(fleets):
    vehicles = [VehicleConfig(battery_wh=5.0),
                VehicleConfig(battery_wh=5.0, motor_factor=0.7),
                VehicleConfig(battery_wh=5.0, battery_drain_factor=4.0,
                              battery_resistance_factor=2.5)]
    fleet, gcs = fleets(vehicles, speed=2.0, mocap=MocapConfig(rate=20))
    for g in gcs:
        g.wait("HEARTBEAT")
    idle_voltage = [g.wait("SYS_STATUS").voltage_battery for g in gcs]
    for g in gcs:  # the same open-loop throttle: 1.2 x hover for the nominal vehicle
        g.setpoint(0.6)
        assert g.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 6, 0).result == 0
        assert g.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == 0
    end = fleet.time + 2.0
    while fleet.time < end:
        for g in gcs:
            g.setpoint(0.6)
            g.read(0.005)
    nominal, weak, sagging = (_climb(g) for g in gcs)
    assert nominal > 1.0
    assert weak < 0.05  # 0.6 / 0.5 * 0.7 < 1: it cannot lift off
    assert 0.1 < sagging < nominal * 0.9  # the sag under load costs thrust
    sag = [idle - g.of("SYS_STATUS")[-1].voltage_battery for idle, g in zip(idle_voltage, gcs)]
    assert sag[2] > 2 * sag[0]
    remaining = [g.of("BATTERY_STATUS")[-1].battery_remaining for g in gcs]
    assert remaining[2] < remaining[0] - 3


def test_stronger_wind_pushes_harder(fleets):
    drift = []
    for factor in (1.0, 4.0):
        fleet, (g,) = fleets(speed=2.0, faults=FaultConfig(wind_factor=factor),
                             disturbances=DisturbanceConfig(wind_mean=(1.0, 0.0, 0.0)))
        assert g.fly_offboard(0.58, 2.0)
        drift.append(g.of("LOCAL_POSITION_NED")[-1].vy)  # NED y is east
    assert drift[0] > 0.05
    assert drift[1] > 2.5 * drift[0]


def test_scheduled_reboot_goes_silent_and_comes_back_from_zero(fleets):
    fleet, (g,) = fleets([VehicleConfig(reboot_at=1.0, reboot_duration=1.5)], speed=4.0)
    assert g.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == 0
    while fleet.time < 4.0:
        g.read(0.05)
    heard = g.of("HEARTBEAT")
    armed = [m for m in heard if m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED]
    assert armed  # before the reboot
    boots = [m.time_boot_ms for m in g.of("ATTITUDE")]
    back = next(i for i, (a, b) in enumerate(zip(boots, boots[1:])) if b < a) + 1
    assert boots[back - 1] == pytest.approx(1000, abs=40)
    assert boots[back] < 100  # the clock restarted at the end of the reboot
    captured = [m.time_usec / 1e6 for m in g.of("ODOMETRY")]
    assert not [t for t in captured if 1.01 < t < 2.49]  # silent while it reboots
    assert max(captured) > 3.0
    first_back = next(i for i, h in enumerate(g.heard)
                      if h.msg.get_type() == "ODOMETRY" and h.msg.time_usec >= 2.5e6)
    after = [h.msg for h in g.heard[first_back:] if h.msg.get_type() == "HEARTBEAT"]
    assert after and not any(m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED for m in after)
    assert heard[-1].custom_mode == HOLD
    assert fleet.vehicles[0].reboots == 1


def test_reboot_command_acknowledged_then_reboots_and_is_denied_when_armed(fleets):
    fleet, (g,) = fleets(speed=4.0)
    ack = g.command(mavlink.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 1)
    assert ack is not None and ack.result == mavlink.MAV_RESULT_ACCEPTED
    mark = len(g.heard)
    back = g.wait("ATTITUDE", timeout=10, after=mark, where=lambda m: m.time_boot_ms < 200)
    assert back is not None and fleet.vehicles[0].reboots == 1
    assert g.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == 0
    ack = g.command(mavlink.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 1)
    assert ack.result == mavlink.MAV_RESULT_DENIED and fleet.vehicles[0].reboots == 1
