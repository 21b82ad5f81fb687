"""The link's faults and strict lockstep together (sitl_emulator/link.py, endpoint.py).

Sim-time delays can only elapse while the clock runs; the clock in strict lockstep waits for the
ground station. So nothing the ground station waits on may sit in a delay queue while the clock
waits for it: commands and their acks let the clock run on, lockstep answers skip the radio's
faults, and what is sent while the clock stands still is not delayed.
"""

from __future__ import annotations

import random

from pymavlink.dialects.v20 import common as mavlink

from sitl_emulator.config import FaultConfig
from sitl_emulator.link import FROM_VEHICLE, TO_VEHICLE, LinkModel, message_id


def _frame(msg: object) -> bytes:
    return msg.pack(mavlink.MAVLink(None, srcSystem=255, srcComponent=190))


COMMAND = _frame(mavlink.MAVLink_command_long_message(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0))
ACK = _frame(mavlink.MAVLink_command_ack_message(400, 0))
SETPOINT = _frame(mavlink.MAVLink_set_attitude_target_message(
    0, 1, 1, 7, [1, 0, 0, 0], 0, 0, 0, 0.5))


def _jittery() -> LinkModel:
    return LinkModel(FaultConfig(jitter=0.05), random.Random(1))


def test_message_ids_are_read_from_mavlink_frames() -> None:
    assert message_id(COMMAND) == 76 and message_id(ACK) == 77
    assert message_id(SETPOINT) == 82 and message_id(b"garbage") is None


def test_a_delayed_command_or_ack_is_sync_traffic_until_delivered() -> None:
    link = _jittery()
    assert not link.admit(TO_VEHICLE, SETPOINT, 1.0) and not link.sync_in_flight()
    assert not link.admit(TO_VEHICLE, COMMAND, 1.0) and link.sync_in_flight()
    assert not link.admit(FROM_VEHICLE, ACK, 1.0)
    link.due(TO_VEHICLE, 1.2)
    assert link.sync_in_flight()  # the ack is still on its way
    link.due(FROM_VEHICLE, 1.2)
    assert not link.sync_in_flight()


def test_a_reboot_forgets_sync_traffic_in_flight() -> None:
    link = _jittery()
    link.admit(TO_VEHICLE, COMMAND, 1.0)
    link.forget()
    assert not link.sync_in_flight() and link.due(TO_VEHICLE, 2.0) == []


def test_nothing_is_delayed_while_the_clock_stands_still() -> None:
    link = _jittery()
    link.clock_frozen = True
    assert link.admit(FROM_VEHICLE, ACK, 0.0)  # goes out at once
    link.clock_frozen = False
    assert not link.admit(FROM_VEHICLE, ACK, 0.0)  # queued for its delay


def test_a_dropped_link_still_loses_everything() -> None:
    link = _jittery()
    link.drop(1.0, 3.0)
    link.clock_frozen = True
    assert not link.admit(FROM_VEHICLE, ACK, 2.0) and not link.sync_in_flight()
