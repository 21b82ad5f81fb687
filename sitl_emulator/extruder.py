"""The extruder actuator: switched on and off by command, consuming a finite material load."""

from __future__ import annotations


class Extruder:
    """Material flows at ``flow`` m^3/s while on; it switches itself off when the load is gone."""

    def __init__(self, load_m3: float, flow: float, density: float) -> None:
        self.load_m3 = load_m3
        self.remaining_m3 = load_m3
        self.flow = flow
        self.density = density
        self.on = False
        self.ran_out = False

    def switch(self, on: bool) -> bool:
        """Request on/off; returns False (and stays off) when asked to run without material."""
        if on and self.remaining_m3 <= 0.0:
            self.on = False
            return False
        self.on = on
        return True

    def step(self, dt: float) -> bool:
        """Deposit for ``dt`` seconds; returns True on the step the material runs out."""
        if not self.on:
            return False
        self.remaining_m3 -= self.flow * dt
        if self.remaining_m3 <= 0.0:
            self.remaining_m3 = 0.0
            self.on = False
            self.ran_out = True
            return True
        return False

    @property
    def material_mass(self) -> float:
        return self.remaining_m3 * self.density

    def refill(self, load_m3: float | None = None) -> None:
        self.remaining_m3 = self.load_m3 if load_m3 is None else load_m3
        self.ran_out = False
