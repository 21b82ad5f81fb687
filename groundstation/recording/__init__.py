"""MCAP recording, reading and replay."""
