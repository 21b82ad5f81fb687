"""One UAV over MAVSDK: telemetry in, commands out, frames converted at this boundary only.

Why MAVSDK's synchronous plugin calls for setpoints and subscriptions: the asyncio wrappers hop
through a thread pool for every call, which costs more than the control step itself at sped-up
simulation rates. Subscriptions arrive on MAVSDK's own thread and are handed to the event loop
with ``call_soon_threadsafe``; the link never blocks the loop.

MAVSDK traps handled here (see docs/architecture.md): ``Action.arm_force()`` force-disarms, so it
is never used; MAVSDK repeats the last setpoint forever, so the pilot's watchdog owns staleness.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import time
from collections.abc import Callable

import numpy as np
from mavsdk import ComponentType, Configuration
from mavsdk.asyncio import Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.offboard import OffboardAsync
from mavsdk.asyncio.plugins.param import ParamAsync
from mavsdk.plugins.offboard import Attitude

from ..errors import FleetError
from . import frames
from .vehicle_state import Odometry, VehicleStatus

EXTRUDER_ACTUATOR_INDEX = 1  # MAV_CMD_DO_SET_ACTUATOR param1: the extruder (see docs/sitl.md)
BODY_NED_FRAME = 8  # velocity already in NED world axes (MAVSDK's Odometry.MavFrame.BODY_NED)

OdometryCallback = Callable[[Odometry], None]


class VehicleLink:
    """A connection to one vehicle; create, ``await connect()``, use, ``await close()``."""

    def __init__(self, name: str, address: str) -> None:
        self.name = name
        self.address = address
        self.status = VehicleStatus()
        self.latest: Odometry | None = None
        self.on_odometry: OdometryCallback | None = None
        self.on_status_text: Callable[[str, str], None] | None = None
        self.setpoints_sent = 0
        self._mavsdk: Mavsdk | None = None
        self._system = None
        self._plugins: dict[str, object] = {}
        self._subscriptions: list[tuple[object, str, object]] = []
        self._loop: asyncio.AbstractEventLoop | None = None
        self._hover_thrust = 0.5

    # -- connection ------------------------------------------------------------------------------
    async def connect(self, timeout: float = 20.0) -> None:
        """Open the MAVLink connection and wait for the autopilot's heartbeat."""
        self._loop = asyncio.get_running_loop()
        config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
        self._mavsdk = Mavsdk(config)
        try:
            await self._mavsdk.add_any_connection(self.address)
        except Exception as exc:  # noqa: BLE001 - MAVSDK raises its own connection errors
            raise FleetError(f"{self.name}: cannot open {self.address}: {exc}") from None
        system = await self._mavsdk.first_autopilot(timeout_s=timeout)
        if system is None:
            raise FleetError(f"{self.name}: no autopilot heard on {self.address} within "
                             f"{timeout:.0f} s (is the vehicle or the emulator running?)")
        self._system = system
        from mavsdk.plugins.action import Action
        from mavsdk.plugins.offboard import Offboard
        from mavsdk.plugins.telemetry import Telemetry

        raw = system._system
        self._plugins = {
            "telemetry": Telemetry(raw), "action": Action(raw), "offboard": Offboard(raw),
            "action_async": ActionAsync(system), "offboard_async": OffboardAsync(system),
            "param_async": ParamAsync(system),
        }
        self._subscribe()
        self.status.connected = True

    async def close(self) -> None:
        """Unsubscribe and release MAVSDK; safe to call more than once."""
        telemetry = self._plugins.get("telemetry")
        for plugin, name, handle in self._subscriptions:
            with contextlib.suppress(Exception):
                getattr(plugin, f"unsubscribe_{name}")(handle)
        self._subscriptions.clear()
        del telemetry
        self._plugins.clear()
        if self._mavsdk is not None:
            with contextlib.suppress(Exception):
                self._mavsdk.destroy()
            self._mavsdk = None
        self.status.connected = False

    # -- telemetry -------------------------------------------------------------------------------
    def _subscribe(self) -> None:
        tel = self._plugins["telemetry"]
        subs = {
            "odometry": self._on_odometry,
            "battery": self._on_battery,
            "flight_mode": self._on_flight_mode,
            "armed": self._on_armed,
            "in_air": self._on_in_air,
            "landed_state": self._on_landed_state,
            "status_text": self._on_status_text,
            "actuator_output_status": self._on_actuators,
        }
        for name, fn in subs.items():
            handle = getattr(tel, f"subscribe_{name}")(self._threadsafe(fn))
            self._subscriptions.append((tel, name, handle))

    def _threadsafe(self, fn: Callable) -> Callable:
        loop = self._loop

        def callback(data: object, _user: object) -> None:
            with contextlib.suppress(RuntimeError):  # loop closed during shutdown
                loop.call_soon_threadsafe(fn, data)

        return callback

    def _on_odometry(self, od: object) -> None:
        q_ned = np.array([od.q.w, od.q.x, od.q.y, od.q.z], dtype=float)
        if not np.all(np.isfinite(q_ned)) or np.linalg.norm(q_ned) < 0.5:
            return  # a sample without attitude is useless to the controller
        p = frames.ned_to_enu([od.position_body.x_m, od.position_body.y_m,
                               od.position_body.z_m])
        v_raw = np.array([od.velocity_body.x_m_s, od.velocity_body.y_m_s,
                          od.velocity_body.z_m_s])
        if int(od.child_frame_id) == BODY_NED_FRAME:
            v = frames.ned_to_enu(v_raw)
        else:
            v = frames.frd_to_world_enu(v_raw, q_ned)
        q = frames.ned_frd_to_enu_flu(q_ned)
        roll, pitch = frames.model_roll_pitch(q)
        sample = Odometry(t=od.time_usec * 1e-6, position=p, velocity=v, q_enu_flu=q,
                          roll=roll, pitch=pitch, yaw=frames.yaw_enu(q))
        self.latest = sample
        self.status.last_odometry_wall = time.monotonic()
        self.status.odometry_count += 1
        if self.on_odometry is not None:
            self.on_odometry(sample)

    def _on_battery(self, b: object) -> None:
        if getattr(b, "id", 0) == 0:
            self.status.battery_fraction = float(b.remaining_percent) / 100.0
            self.status.battery_voltage = float(b.voltage_v)
        else:  # the emulator reports the material load as a second battery (docs/sitl.md)
            self.status.material_fraction = float(b.remaining_percent) / 100.0

    def _on_flight_mode(self, mode: object) -> None:
        self.status.flight_mode = getattr(mode, "name", str(mode))

    def _on_armed(self, armed: bool) -> None:
        self.status.armed = bool(armed)

    def _on_in_air(self, in_air: bool) -> None:
        self.status.in_air = bool(in_air)

    def _on_landed_state(self, state: object) -> None:
        self.status.landed_state = getattr(state, "name", str(state))

    def _on_status_text(self, st: object) -> None:
        severity = getattr(st.type, "name", str(st.type)).lower()
        self.status.status_texts.append((severity, st.text))
        del self.status.status_texts[:-200]
        if self.on_status_text is not None:
            self.on_status_text(severity, st.text)

    def _on_actuators(self, aos: object) -> None:
        values = list(getattr(aos, "actuator", []))
        if len(values) > EXTRUDER_ACTUATOR_INDEX - 1 >= 0:
            self.status.extruder_on = bool(values[EXTRUDER_ACTUATOR_INDEX - 1] > 0.5)

    # -- commands --------------------------------------------------------------------------------
    async def read_hover_thrust(self) -> float:
        """PX4's MPC_THR_HOVER: the normalised throttle that hovers the nominal vehicle."""
        try:
            value = await self._plugins["param_async"].get_param_float("MPC_THR_HOVER")
        except Exception as exc:  # noqa: BLE001
            raise FleetError(f"{self.name}: cannot read MPC_THR_HOVER: {exc}") from None
        if not 0.05 < value < 0.95:
            raise FleetError(f"{self.name}: implausible MPC_THR_HOVER {value}")
        self._hover_thrust = float(value)
        return self._hover_thrust

    def send_attitude(self, thrust: float, roll: float, pitch: float, yaw: float,
                      gravity: float) -> None:
        """Send one NMPC output: T (m/s^2) and the paper's roll/pitch (rad), ENU heading yaw."""
        r, p, y = frames.attitude_setpoint_ned(roll, pitch, yaw)
        t = frames.thrust_to_normalised(thrust, gravity, self._hover_thrust)
        self._plugins["offboard"].set_attitude(
            Attitude(math.degrees(r), math.degrees(p), math.degrees(y), t))
        self.setpoints_sent += 1

    async def _action(self, what: str, *args: object) -> None:
        plugin = self._plugins.get("action_async")
        if plugin is None:
            raise FleetError(f"{self.name}: not connected")
        try:
            await getattr(plugin, what)(*args)
        except Exception as exc:  # noqa: BLE001 - MAVSDK's ActionError carries the reason
            raise FleetError(f"{self.name}: {what} refused: {exc}") from None

    async def arm(self) -> None:
        await self._action("arm")

    async def disarm(self) -> None:
        await self._action("disarm")

    async def land(self) -> None:
        await self._action("land")

    async def hold(self) -> None:
        await self._action("hold")

    async def set_extruder(self, on: bool) -> None:
        """Switch the extruder through MAV_CMD_DO_SET_ACTUATOR (acknowledged by the vehicle)."""
        await self._action("set_actuator", EXTRUDER_ACTUATOR_INDEX, 1.0 if on else 0.0)

    async def start_offboard(self) -> None:
        try:
            await self._plugins["offboard_async"].start()
        except Exception as exc:  # noqa: BLE001
            raise FleetError(f"{self.name}: offboard refused: {exc}") from None

    async def stop_offboard(self) -> None:
        with contextlib.suppress(Exception):
            await self._plugins["offboard_async"].stop()
