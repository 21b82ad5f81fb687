"""``sitl-emulator``: run N emulated PX4-like vehicles until Ctrl-C or SIGTERM."""

from __future__ import annotations

import argparse
import os
import signal
import sys
import threading
import time
from collections.abc import Sequence
from pathlib import Path

from .config import FleetConfig, config_from_dict, config_to_dict, load_config
from .errors import SitlConfigError, SitlError
from .fleet import EmulatedFleet


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="sitl-emulator",
        description="PX4-like quadrotors over MAVLink with mocap-style odometry. Vehicle i has "
                    "system id i+1 and sends to HOST:BASE_PORT+i (connect with MAVSDK "
                    "udpin://127.0.0.1:PORT).")
    p.add_argument("--vehicles", type=int, metavar="N",
                   help="number of vehicles (default: as many as the config lists, else 1)")
    p.add_argument("--base-port", type=int, metavar="PORT", help="UDP port of vehicle 0 (14540)")
    p.add_argument("--speed", type=float, metavar="K", help="run K times faster than real time")
    p.add_argument("--seed", type=int, metavar="S", help="random seed")
    p.add_argument("--config", metavar="FILE", help="TOML or JSON configuration (docs/sitl.md)")
    p.add_argument("--signing-key-file", metavar="FILE",
                   help="MAVLink 2 signing: a file holding the 64-hex-digit key (overrides "
                        "signing_key; keeps the key out of config files and the process list)")
    p.add_argument("--quiet", action="store_true", help="print nothing but errors")
    p.add_argument("--exit-with-parent", action="store_true",
                   help="stop when the process that started it is gone (a killed ground "
                        "station must not leave vehicles streaming to its ports)")
    return p


def resolve_config(args: argparse.Namespace) -> FleetConfig:
    """The config file (or the defaults) with the command-line overrides applied, validated.

    Every problem, from the file or the command line, is reported at once.
    """
    config = load_config(args.config) if args.config else FleetConfig()
    data = config_to_dict(config)
    problems = []
    if args.vehicles is not None:
        listed = data["vehicles"]
        if args.vehicles < 1:
            problems.append(f"--vehicles: must be >= 1, got {args.vehicles}")
        elif args.config and len(listed) > 1 and args.vehicles != len(listed):
            problems.append(f"--vehicles {args.vehicles} disagrees with the {len(listed)} "
                            f"vehicles listed in {args.config}")
        elif len(listed) != args.vehicles:
            template = {k: v for k, v in listed[0].items() if k != "start"}
            data["vehicles"] = [dict(template) for _ in range(args.vehicles)]
    for option, key in (("base_port", "base_port"), ("speed", "speed"), ("seed", "seed")):
        value = getattr(args, option)
        if value is not None:
            data[key] = value
    if args.signing_key_file:
        try:
            data["signing_key"] = Path(args.signing_key_file).read_text(encoding="ascii").strip()
        except (OSError, UnicodeDecodeError) as exc:
            reason = exc.strerror if isinstance(exc, OSError) and exc.strerror else "not text"
            problems.append(f"--signing-key-file: cannot read {args.signing_key_file}: {reason}")
    try:
        config = config_from_dict(data, "command line")
    except SitlConfigError as exc:
        problems.extend(p.replace("base_port", "--base-port").replace(
            "signing_key:", "signing_key (or --signing-key-file):") for p in exc.problems)
    if problems:
        raise SitlConfigError(problems, "command line")
    return config


def _watch_parent(fleet: EmulatedFleet) -> None:
    """Stop the fleet once our parent process has died (we are re-parented)."""
    parent = os.getppid()

    def watch() -> None:
        while True:
            time.sleep(0.25)
            if os.getppid() != parent:
                print("sitl-emulator: the ground station that started it is gone; stopping",
                      flush=True)
                fleet.request_stop()
                return

    threading.Thread(target=watch, name="parent-watch", daemon=True).start()


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        config = resolve_config(args)
        fleet = EmulatedFleet(config)
        fleet.open()
    except SitlError as exc:
        print(f"sitl-emulator: {exc.message}", file=sys.stderr)
        return exc.exit_code

    def stop(signum: int, _frame: object) -> None:
        fleet.request_stop()

    signal.signal(signal.SIGINT, stop)
    signal.signal(signal.SIGTERM, stop)
    fleet.verbose = not args.quiet
    if args.exit_with_parent:
        _watch_parent(fleet)
    if not args.quiet:
        for i, port in enumerate(fleet.ports()):
            x, y, z = config.start_of(i)
            print(f"vehicle {i}: system id {i + 1} -> udp {config.host}:{port} "
                  f"(start ENU {x:.2f} {y:.2f} {z:.2f})", flush=True)
        print(f"running at {config.speed:g}x real time; Ctrl-C to stop", flush=True)
    try:
        fleet.run()
    finally:
        fleet.close()
    if not args.quiet:
        print(f"stopped at simulation time {fleet.time:.2f} s; lockstep waited "
              f"{fleet.lockstep_waits} time(s), {fleet.lockstep_wait_wall:.2f} s of wall time, "
              f"gave up {fleet.lockstep_releases} time(s); {fleet.reanchors} re-anchor(s)",
              flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
