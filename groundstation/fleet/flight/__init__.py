"""Flying one UAV: the pilot tracks legs on the vehicle clock, emits deposition markers, and
keeps tracking statistics. It talks to its vehicle through ``fleet.link`` only.
"""
