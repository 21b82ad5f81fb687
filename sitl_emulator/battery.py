"""A LiPo pack: open-circuit voltage over state of charge, internal resistance, sag under load.

Why this matters to the ground station: a sagging pack lowers the thrust a given throttle
produces, so the same attitude+thrust command climbs less as the flight goes on.
"""

from __future__ import annotations

import math

# Open-circuit cell voltage over state of charge (piecewise linear, typical LiPo).
_OCV_TABLE = ((0.0, 3.30), (0.05, 3.50), (0.10, 3.62), (0.25, 3.73), (0.50, 3.82),
              (0.75, 3.97), (0.90, 4.10), (1.00, 4.20))
CELL_RESISTANCE = 0.012  # ohm per cell
AVIONICS_POWER = 6.0  # W drawn whatever the motors do


def cell_ocv(soc: float) -> float:
    """Open-circuit voltage of one cell at state of charge ``soc`` (0..1)."""
    if soc <= 0.0:
        return _OCV_TABLE[0][1]
    for (s0, v0), (s1, v1) in zip(_OCV_TABLE, _OCV_TABLE[1:]):
        if soc <= s1:
            return v0 + (v1 - v0) * (soc - s0) / (s1 - s0)
    return _OCV_TABLE[-1][1]


class Battery:
    """Energy-counting battery with a voltage that sags with the current drawn."""

    def __init__(self, capacity_wh: float, cells: int, soc: float, hover_power: float) -> None:
        self.capacity_j = capacity_wh * 3600.0
        self.cells = cells
        self.soc = soc
        self.resistance = CELL_RESISTANCE * cells
        self.power = AVIONICS_POWER
        self.current = self.power / (cells * cell_ocv(soc))
        self.voltage = cells * cell_ocv(soc)
        self.consumed_j = 0.0
        self.consumed_ah = 0.0
        self.drain_factor = 1.0  # fault injection: energy drawn / modelled
        full_hover = self._terminal(cells * cell_ocv(1.0), hover_power + AVIONICS_POWER)
        self.reference_voltage = full_hover[0]

    def _terminal(self, ocv: float, power: float) -> tuple[float, float]:
        """Terminal voltage and current delivering ``power`` from a source of ``ocv``."""
        disc = ocv * ocv - 4.0 * self.resistance * power
        if disc <= 0.0:  # more power than the pack can deliver: it collapses to half ocv
            current = ocv / (2.0 * self.resistance)
        else:
            current = (ocv - math.sqrt(disc)) / (2.0 * self.resistance)
        return ocv - current * self.resistance, current

    def step(self, motor_power: float, dt: float) -> None:
        """Draw ``motor_power`` (W) plus the avionics for ``dt`` seconds."""
        if self.soc <= 0.0:
            self.soc = 0.0
            self.power = 0.0
            self.current = 0.0
            self.voltage = self.cells * cell_ocv(0.0)
            return
        self.power = motor_power + AVIONICS_POWER
        self.voltage, self.current = self._terminal(self.cells * cell_ocv(self.soc), self.power)
        energy = self.power * dt * self.drain_factor
        self.consumed_j += energy
        self.consumed_ah += self.current * dt / 3600.0
        self.soc = max(0.0, self.soc - energy / self.capacity_j)

    def inject_fault(self, drain_factor: float, resistance_factor: float) -> None:
        """An ageing or damaged pack: it empties ``drain_factor`` times faster than modelled and
        its internal resistance (hence the sag under load) is ``resistance_factor`` times higher.
        The thrust reference stays the healthy pack's, so the sag shows as lost thrust."""
        self.drain_factor = drain_factor
        self.resistance = CELL_RESISTANCE * self.cells * resistance_factor

    @property
    def thrust_factor(self) -> float:
        """Thrust available relative to a full pack at hover (1.0), 0 once it is empty."""
        if self.soc <= 0.0:
            return 0.0
        return self.voltage / self.reference_voltage

    @property
    def cell_voltage(self) -> float:
        return self.voltage / self.cells

    def time_remaining(self) -> float:
        """Seconds left at the current power draw."""
        if self.power <= 0.0:
            return 0.0
        return self.soc * self.capacity_j / self.power

    def set_soc(self, soc: float) -> None:
        """Force the state of charge (tests, scenario set-up)."""
        self.soc = min(1.0, max(0.0, soc))
        self.voltage, self.current = self._terminal(self.cells * cell_ocv(self.soc), self.power)
