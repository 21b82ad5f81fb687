"""A bundled PX4-like quadrotor emulator over MAVLink with mocap-style odometry.

It never imports ``groundstation``: it stands in for real vehicles and must stay independent.
"""
