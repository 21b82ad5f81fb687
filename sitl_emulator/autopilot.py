"""The PX4-like flight-mode machine: arming and its checks, modes, failsafes, land detection.

It decides, every physics step, what the inner loops get (attitude or rate setpoint and
normalised thrust) and whether the motors are armed. It knows nothing of MAVLink: commands come
in as method calls returning a :class:`Result`, and what it has to say (status texts, a mode
change that needs an immediate heartbeat) waits in its outbox for the MAVLink endpoint.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from enum import IntEnum

from .battery import Battery
from .modes import FlightMode
from .params import Parameters
from .plant import QuadrotorPlant
from .position_control import PositionController, PositionTarget
from .quat import IDENTITY, Quat, Vec, from_euler, yaw_of

LEVEL_TILT_MAX = math.radians(10.0)  # steeper than this on the ground: arming refused
LANDED_AFTER = 0.3  # s on the floor before the land detector says landed
IDLE_THRUST = 0.05
TAKEOFF_REACHED = 0.15  # m
RETURN_REACHED = 0.3  # m


class Result(IntEnum):
    """Command outcomes, numbered as MAV_RESULT."""

    ACCEPTED = 0
    TEMPORARILY_REJECTED = 1
    DENIED = 2
    UNSUPPORTED = 3
    FAILED = 4


class Severity(IntEnum):
    """Status-text severities, numbered as MAV_SEVERITY."""

    EMERGENCY = 0
    ALERT = 1
    CRITICAL = 2
    ERROR = 3
    WARNING = 4
    NOTICE = 5
    INFO = 6


class LandedState(IntEnum):
    """Numbered as MAV_LANDED_STATE."""

    ON_GROUND = 1
    IN_AIR = 2
    TAKEOFF = 3
    LANDING = 4


class BatteryLevel(IntEnum):
    OK = 0
    LOW = 1
    CRITICAL = 2
    EMERGENCY = 3


@dataclass
class OffboardSetpoint:
    """The last SET_ATTITUDE_TARGET, already in ENU/FLU."""

    time: float
    attitude: Quat | None
    rates: Vec | None
    thrust: float


class Autopilot:
    def __init__(self, plant: QuadrotorPlant, battery: Battery, params: Parameters) -> None:
        self.plant = plant
        self.battery = battery
        self.params = params
        self.mode = FlightMode.HOLD
        self.armed = False
        self.outbox: deque[tuple[Severity, str]] = deque(maxlen=64)
        self.log: deque[tuple[float, Severity, str]] = deque(maxlen=512)  # (sim time, ...)
        self.heartbeat_due = False
        self.controller = PositionController()
        self.target: PositionTarget | None = None
        self.offboard: OffboardSetpoint | None = None
        self.failsafe_since: float | None = None  # offboard lost: holding since
        self.battery_level = BatteryLevel.OK
        self.landed = True
        self.was_airborne = False
        self.armed_at = 0.0
        self.landed_since = 0.0
        self.now = 0.0
        self.home: Vec = plant.position
        self.home_yaw = yaw_of(plant.attitude)
        # what the inner loops get this step
        self.attitude_sp: Quat | None = IDENTITY
        self.rate_sp: Vec | None = None
        self.thrust_sp = 0.0

    # --- messages --------------------------------------------------------------------------
    def say(self, severity: Severity, text: str) -> None:
        """Queue a STATUSTEXT and keep it, stamped with simulation time, in the log."""
        self.outbox.append((severity, text[:50]))
        self.log.append((self.now, severity, text))

    def _set_mode(self, mode: FlightMode) -> None:
        if mode is not self.mode:
            self.mode = mode
            self.heartbeat_due = True
        self.controller.reset()
        self.target = None

    # --- commands (from MAVLink) ---------------------------------------------------------------
    def arm(self, force: bool = False) -> Result:
        if self.armed:
            return Result.ACCEPTED
        if not force:
            problem = self._arming_problem()
            if problem:
                self.say(Severity.CRITICAL, f"Arming denied: {problem}")
                return Result.DENIED
        self.armed = True
        self.armed_at = self.now
        self.was_airborne = False
        self.failsafe_since = None
        self.home = self.plant.position
        self.home_yaw = yaw_of(self.plant.attitude)
        self.heartbeat_due = True
        self.controller.reset()
        self.target = None
        self.say(Severity.INFO, "Armed by external command")
        return Result.ACCEPTED

    def _arming_problem(self) -> str | None:
        p = self.params
        if self.battery.soc < p["BAT_LOW_THR"]:
            return f"battery low ({self.battery.soc * 100:.0f}%)"
        if not self.landed:
            return "not landed"
        if self.plant.tilt > LEVEL_TILT_MAX:
            return f"vehicle not level ({math.degrees(self.plant.tilt):.0f} deg)"
        if self.mode in (FlightMode.LAND, FlightMode.RETURN):
            return f"{self.mode.name.lower()} mode"
        if self.mode is FlightMode.OFFBOARD and not self.offboard_signal():
            return "no offboard signal"
        return None

    def disarm(self, force: bool = False) -> Result:
        if not self.armed:
            return Result.ACCEPTED
        if not force and not self.landed:
            self.say(Severity.CRITICAL, "Disarming denied: not landed")
            return Result.DENIED
        self._disarm("Disarmed by external command")
        return Result.ACCEPTED

    def _disarm(self, why: str) -> None:
        self.armed = False
        self.heartbeat_due = True
        self.say(Severity.INFO, why)
        if self.mode in (FlightMode.LAND, FlightMode.RETURN, FlightMode.TAKEOFF):
            self._set_mode(FlightMode.HOLD)

    def takeoff(self, height: float | None) -> Result:
        """Climb ``height`` metres (default MIS_TAKEOFF_ALT) above the current floor, then hold."""
        if not self.armed:
            self.say(Severity.CRITICAL, "Takeoff denied: disarmed")
            return Result.DENIED
        if self.battery_level >= BatteryLevel.CRITICAL:
            self.say(Severity.CRITICAL, "Takeoff denied: battery critical")
            return Result.DENIED
        if height is None or not math.isfinite(height) or height <= 0.0:
            height = self.params["MIS_TAKEOFF_ALT"]
        x, y, _ = self.plant.position
        self._set_mode(FlightMode.TAKEOFF)
        self.target = self._target((x, y, self.plant.floor + height))
        self.failsafe_since = None
        return Result.ACCEPTED

    def land(self) -> Result:
        self._set_mode(FlightMode.LAND)
        self.failsafe_since = None
        return Result.ACCEPTED

    def hold(self) -> Result:
        self._set_mode(FlightMode.HOLD)
        self.failsafe_since = None
        return Result.ACCEPTED

    def return_home(self) -> Result:
        if self.landed:
            self.say(Severity.CRITICAL, "Return denied: landed")
            return Result.DENIED
        self._set_mode(FlightMode.RETURN)
        self.failsafe_since = None
        return Result.ACCEPTED

    def set_mode(self, mode: FlightMode) -> Result:
        if mode is FlightMode.OFFBOARD:
            if not self.offboard_signal():
                self.say(Severity.CRITICAL, "Switching to Offboard is currently not available")
                return Result.DENIED
            self._set_mode(FlightMode.OFFBOARD)
            self.failsafe_since = None
            return Result.ACCEPTED
        if mode is FlightMode.TAKEOFF:
            return self.takeoff(None)
        if mode is FlightMode.LAND:
            return self.land()
        if mode is FlightMode.RETURN:
            return self.return_home()
        self._set_mode(mode)
        self.failsafe_since = None
        return Result.ACCEPTED

    def offboard_setpoint(self, attitude: Quat | None, rates: Vec | None,
                          thrust: float | None) -> None:
        """Record one SET_ATTITUDE_TARGET (ENU/FLU); thrust None keeps the previous one."""
        if thrust is None:
            thrust = self.offboard.thrust if self.offboard else self.params["MPC_THR_HOVER"]
        if not math.isfinite(thrust):
            return
        self.offboard = OffboardSetpoint(self.now, attitude, rates, min(1.0, max(0.0, thrust)))

    def offboard_signal(self) -> bool:
        return (self.offboard is not None
                and self.now - self.offboard.time <= self.params["COM_OF_LOSS_T"])

    # --- the periodic update -------------------------------------------------------------------
    def update(self, now: float, dt: float) -> None:
        """Run land detection, failsafes and the mode's controller for one physics step."""
        self.now = now
        plant = self.plant
        self._detect_landing(now)
        self._check_battery()
        self._check_offboard(now)
        self._auto_disarm(now)
        if not self.armed:
            self.attitude_sp = plant.attitude
            self.rate_sp = None
            self.thrust_sp = 0.0
            return
        if self.mode is FlightMode.OFFBOARD and self.offboard is not None:
            sp = self.offboard
            self.attitude_sp = sp.attitude
            self.rate_sp = sp.rates
            self.thrust_sp = sp.thrust
            return
        if self.landed and self.mode in (FlightMode.HOLD, FlightMode.POSCTL, FlightMode.LAND):
            self.attitude_sp = from_euler(0.0, 0.0, yaw_of(plant.attitude))
            self.rate_sp = None
            self.thrust_sp = IDLE_THRUST
            return
        self._auto_modes(dt)

    def _auto_modes(self, dt: float) -> None:
        plant = self.plant
        p = self.params
        if self.target is None:
            self.target = self._target(plant.position)
        target = self.target
        target.vertical_speed = None
        if self.mode is FlightMode.LAND:
            target.vertical_speed = -p["MPC_LAND_SPEED"]
        elif self.mode is FlightMode.TAKEOFF:
            if abs(plant.position[2] - target.position[2]) < TAKEOFF_REACHED:
                self._set_mode(FlightMode.HOLD)
                self.target = target
                self.say(Severity.INFO, "Takeoff complete, holding")
        elif self.mode is FlightMode.RETURN:
            hx, hy, hz = self.home
            height = max(plant.position[2], hz + p["RTL_RETURN_ALT"])
            target.position = (hx, hy, height)
            if math.hypot(plant.position[0] - hx, plant.position[1] - hy) < RETURN_REACHED:
                self._set_mode(FlightMode.LAND)
                self.say(Severity.INFO, "Returned home, landing")
                self.target = target
        self.attitude_sp, self.thrust_sp = self.controller.update(
            dt, target, plant.position, plant.velocity, p["MPC_THR_HOVER"],
            math.radians(p["MPC_TILTMAX_AIR"]))
        self.rate_sp = None

    def _target(self, position: Vec) -> PositionTarget:
        p = self.params
        return PositionTarget(position=position, yaw=yaw_of(self.plant.attitude),
                              climb_limit=p["MPC_TKO_SPEED"], descent_limit=p["MPC_LAND_SPEED"],
                              xy_speed_limit=p["MPC_XY_VEL_MAX"])

    def _detect_landing(self, now: float) -> None:
        plant = self.plant
        landed = plant.on_ground and plant.ground_time >= LANDED_AFTER
        if landed and not self.landed:
            self.landed_since = now
            if self.armed and self.was_airborne:
                self.say(Severity.INFO, "Landing detected")
        if not plant.on_ground and self.armed:
            self.was_airborne = True
        self.landed = landed

    def _auto_disarm(self, now: float) -> None:
        if not self.armed or not self.landed:
            return
        p = self.params
        if self.was_airborne:
            if now - self.landed_since >= p["COM_DISARM_LAND"] and (
                    self.mode is not FlightMode.OFFBOARD or self.thrust_sp <= IDLE_THRUST * 2):
                self._disarm("Disarmed after landing")
        elif (p["COM_DISARM_PRFLT"] > 0.0  # PX4: zero or negative switches it off
              and now - self.armed_at >= p["COM_DISARM_PRFLT"] and self.thrust_sp < 0.3):
            self._disarm("Disarmed: no takeoff after arming")

    def _check_offboard(self, now: float) -> None:
        p = self.params
        if self.mode is FlightMode.OFFBOARD and not self.offboard_signal():
            self._set_mode(FlightMode.HOLD)
            if self.armed and not self.landed:
                self.failsafe_since = now
                self.say(Severity.CRITICAL, "Failsafe: offboard lost, holding")
            else:
                self.say(Severity.WARNING, "Offboard lost, holding")
        if self.failsafe_since is not None and now - self.failsafe_since >= p["COM_FAIL_ACT_T"]:
            self.failsafe_since = None
            if int(p["COM_OBL_RC_ACT"]) == 4 and self.armed and not self.landed:
                self._set_mode(FlightMode.LAND)
                self.say(Severity.CRITICAL, "Failsafe: offboard lost, landing")

    def _check_battery(self) -> None:
        p = self.params
        soc = self.battery.soc
        if soc < p["BAT_EMERGEN_THR"]:
            level = BatteryLevel.EMERGENCY
        elif soc < p["BAT_CRIT_THR"]:
            level = BatteryLevel.CRITICAL
        elif soc < p["BAT_LOW_THR"]:
            level = BatteryLevel.LOW
        else:
            level = BatteryLevel.OK
        if level <= self.battery_level:
            if level is BatteryLevel.OK:  # a fresh pack (set-up, tests): warnings re-arm
                self.battery_level = level
            return
        self.battery_level = level
        pct = soc * 100.0
        if level is BatteryLevel.LOW:
            self.say(Severity.WARNING, f"Low battery level! ({pct:.0f}%)")
            return
        airborne = self.armed and not self.landed
        word = "Critical" if level is BatteryLevel.CRITICAL else "Emergency"
        severity = Severity.CRITICAL if level is BatteryLevel.CRITICAL else Severity.EMERGENCY
        if airborne and self.mode is not FlightMode.LAND:
            self.say(severity, f"{word} battery level! Landing ({pct:.0f}%)")
            self._set_mode(FlightMode.LAND)
            self.failsafe_since = None
        else:
            self.say(severity, f"{word} battery level! ({pct:.0f}%)")
