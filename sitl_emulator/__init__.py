"""A bundled PX4-like quadrotor emulator over MAVLink with mocap-style odometry.

It never imports ``groundstation``: it stands in for real vehicles and must stay independent.
Start it from the command line (``sitl-emulator --vehicles N``) or in process::

    fleet = EmulatedFleet(fleet_of(2, base_port=14600, speed=5.0)).start()
    ...
    fleet.stop()
"""

from .config import (
    DisturbanceConfig,
    FleetConfig,
    MocapConfig,
    VehicleConfig,
    fleet_of,
    load_config,
)
from .errors import SitlConfigError, SitlError, SitlNetworkError
from .fleet import EmulatedFleet
from .vehicle import EmulatedVehicle, TrueState

__all__ = [
    "DisturbanceConfig", "EmulatedFleet", "EmulatedVehicle", "FleetConfig", "MocapConfig",
    "SitlConfigError", "SitlError", "SitlNetworkError", "TrueState", "VehicleConfig",
    "fleet_of", "load_config",
]
