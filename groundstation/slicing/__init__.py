"""Slicing: chunks to G-code, G-code to extruder-tip waypoints, tip path to timed UAV path."""
