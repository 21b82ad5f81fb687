"""Running a mission on the fleet: the runner (allocation loop, sorties, service, recovery) and
resuming an interrupted run. The top layer of the fleet.
"""
