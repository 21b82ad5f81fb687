"""The fleet, split by responsibility (each sub-package imports only those below it).

- ``run``: the mission runner and resume: drives allocation, sorties, service and recovery.
- ``scheduling``: pure computation (no asyncio, MAVSDK, MAVLink): allocation, deconfliction,
  sortie geometry and the forecast of the schedule.
- ``flight``: one UAV flying legs: the pilot (NMPC on the vehicle clock), legs, deposition
  markers, tracking statistics.
- ``link``: talking to a vehicle: the MAVSDK link, frame conversions, signing, the MAVLink
  emergency stop and its marker file, the emulator process.
"""
