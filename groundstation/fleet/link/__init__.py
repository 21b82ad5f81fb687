"""Talking to vehicles: MAVSDK link, ENU/NED frames, signing, emergency stop, emulator process.

The bottom layer of the fleet: it knows MAVLink and MAVSDK, and nothing of sorties or schedules.
"""
