"""The fleet: MAVSDK vehicle links, frames, scheduler, mission runner, watchdogs (asyncio)."""
