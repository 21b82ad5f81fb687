"""Pure scheduling: allocation, deconfliction, sortie geometry and the forecast of a mission.

No asyncio, MAVSDK or MAVLink here (an import-linter contract checks it), so the forecast can
run at planning time and be unit tested without a vehicle.
"""
