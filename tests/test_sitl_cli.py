"""The emulator as a separate process and its configuration file; MAVProxy as a client."""

from __future__ import annotations

import json
import math
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as mavlink

from sitl_emulator import EmulatedFleet, SitlConfigError, load_config
from sitl_emulator.config import config_from_dict, config_to_dict, fleet_of, reference_rows
from sitl_emulator.ports import free_udp_port_block

ROOT = Path(__file__).resolve().parents[1]
VENV_BIN = Path(sys.executable).parent


def write(tmp_path: Path, name: str, text: str) -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def test_toml_config_with_per_vehicle_settings(tmp_path):
    path = write(tmp_path, "fleet.toml", """
speed = 4.0
seed = 7
[mocap]
rate = 120
attitude_noise_deg = 0.5
[disturbances]
mass_factor = 1.1
wind_mean = [0.5, 0.0, 0.0]
[[vehicles]]
start = [1.0, 2.0, 0.0]
hover_thrust = 0.45
[[vehicles]]
start = [3.0, 2.0, 0.0]
material_m3 = 0.002
yaw_deg = 90
""")
    config = load_config(path)
    assert config.speed == 4.0 and config.seed == 7
    assert config.mocap.attitude_noise == pytest.approx(math.radians(0.5))
    assert config.start_of(1) == (3.0, 2.0, 0.0)
    assert config.vehicles[1].yaw == pytest.approx(math.pi / 2)
    assert config.vehicles[0].hover_thrust == 0.45
    assert config_from_dict(config_to_dict(config)) == config


def test_json_config_is_accepted_too(tmp_path):
    path = write(tmp_path, "fleet.json", json.dumps({"vehicles": [{}, {}, {}], "speed": 2}))
    config = load_config(path)
    assert len(config.vehicles) == 3
    assert [config.start_of(i) for i in range(3)] == [(0, 0, 0), (2, 0, 0), (4, 0, 0)]


def test_every_problem_is_reported_with_its_key(tmp_path):
    path = write(tmp_path, "bad.toml", """
speed = -1
colour = "red"
[mocap]
rate = "fast"
dropout_rate = 1.5
[[vehicles]]
start = [0, 0]
hover_thrust = 1.2
""")
    with pytest.raises(SitlConfigError) as err:
        load_config(path)
    text = str(err.value)
    for key in ("speed", "colour: unknown key", "mocap.rate", "mocap.dropout_rate",
                "vehicles[0].start", "vehicles[0].hover_thrust"):
        assert key in text
    assert len(err.value.problems) == 6


def test_unreadable_or_malformed_files_are_user_errors(tmp_path):
    with pytest.raises(SitlConfigError, match="cannot read"):
        load_config(tmp_path / "missing.toml")
    with pytest.raises(SitlConfigError, match="not valid"):
        load_config(write(tmp_path, "x.toml", "speed = = 3"))


def test_docs_list_every_config_key_with_its_default():
    doc = (ROOT / "docs" / "sitl.md").read_text()
    for key, default, _doc in reference_rows():
        assert f"`{key}`" in doc, key
        assert default in doc, (key, default)


def run_cli(*args: str, timeout: float = 20.0) -> subprocess.CompletedProcess:
    return subprocess.run([str(VENV_BIN / "sitl-emulator"), *args], capture_output=True,
                          text=True, timeout=timeout)


def test_cli_rejects_bad_input_without_a_traceback(tmp_path):
    bad = write(tmp_path, "bad.toml", "[[vehicles]]\nmass_kg = -1\n")
    for args in (["--config", str(bad)], ["--vehicles", "0"], ["--speed", "-2"],
                 ["--config", str(tmp_path / "nope.toml")], ["--base-port", "70000"]):
        result = run_cli(*args)
        assert result.returncode == 2, args
        assert "Traceback" not in result.stderr
        assert result.stderr.startswith("sitl-emulator: ")


def test_cli_runs_n_vehicles_and_stops_cleanly_on_sigterm():
    base = free_udp_port_block(3)
    listeners = []
    for i in range(3):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", base + i))
        s.settimeout(10.0)
        listeners.append(s)
    proc = subprocess.Popen([str(VENV_BIN / "sitl-emulator"), "--vehicles", "3", "--base-port",
                             str(base), "--speed", "2", "--seed", "3"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        for i, s in enumerate(listeners):
            parser = mavlink.MAVLink(None)
            data, _addr = s.recvfrom(65535)
            msgs = parser.parse_buffer(data)
            assert msgs and msgs[0].get_srcSystem() == i + 1
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        for s in listeners:
            s.close()
    assert proc.returncode == 0, err
    assert "vehicle 2: system id 3" in out
    assert "stopped at simulation time" in out


def test_mavproxy_connects_and_shows_mode_and_armed_state(tmp_path):
    base = free_udp_port_block(1)
    fleet = EmulatedFleet(fleet_of(1, base_port=base, speed=1.0)).start()
    env = dict(os.environ, HOME=str(tmp_path))
    proc = subprocess.Popen(
        [sys.executable, str(VENV_BIN / "mavproxy.py"), f"--master=udpin:127.0.0.1:{base}",
         "--non-interactive", "--daemon", "--nodtr", f"--state-basedir={tmp_path}"],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=tmp_path, env=env)
    try:
        deadline = time.monotonic() + 20
        output: list[str] = []
        reader = threading.Thread(target=lambda: output.extend(proc.stdout), daemon=True)
        reader.start()
        armed_sent = takeoff_sent = False
        while time.monotonic() < deadline:
            text = "".join(output)
            if "online system 1" in text and not armed_sent:
                with fleet.paused() as vehicles:
                    vehicles[0].autopilot.arm()
                armed_sent = True
            if "ARMED" in text and not takeoff_sent:
                with fleet.paused() as vehicles:
                    vehicles[0].autopilot.takeoff(1.0)
                takeoff_sent = True
            if "TAKEOFF>" in text and "parameters" in text:
                break
            time.sleep(0.05)
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        fleet.stop()
    reader.join(timeout=5)
    text = "".join(output)
    assert "Detected vehicle 1:1" in text
    assert "Mode LOITER" in text  # MAVProxy's name for PX4's AUTO.LOITER (Hold)
    assert "ARMED" in text
    assert "TAKEOFF>" in text, text  # MAVProxy's prompt is the current mode
    assert "Received 16 parameters" in text
