"""Record the console tests' fixed log: ``.venv/bin/python tests/data/record_console_log.py``.

Flies ``console_mission.toml`` once (planner, slicer, the emulator process, MAVSDK, NMPC, the
real ``RunLog``), then keeps a trimmed copy of the log as ``console_run/run.mcap`` next to the
run's ``plan/plan.json``. See README.md in this folder for what the trim drops and why.
"""

from __future__ import annotations

import argparse
import asyncio
import shutil
import tempfile
from pathlib import Path

from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

HERE = Path(__file__).resolve().parent
MISSION = HERE / "console_mission.toml"
OUT = HERE / "console_run"
# topics the replay and the report never read (Foxglove's 3D panel does): dropped
DROPPED_SUFFIXES = ("/pose", "/setpoint")
DROPPED_TOPICS = {"/tf", "/deposition/cloud"}
STATE_EVERY = 5  # keep every 5th odometry sample: 100 Hz -> 20 Hz, the control rate


def keep(topic: str, index: int) -> bool:
    """Whether message number ``index`` of ``topic`` stays in the trimmed log."""
    if topic in DROPPED_TOPICS or topic.endswith(DROPPED_SUFFIXES):
        return False
    if topic.startswith("/uav/") and topic.endswith("/state"):
        return index % STATE_EVERY == 0
    return True


def trim(source: Path, target: Path) -> tuple[int, int]:
    """Copy ``source`` to ``target`` without the dropped topics; (messages in, messages out)."""
    seen: dict[str, int] = {}
    n_in = n_out = 0
    target.parent.mkdir(parents=True, exist_ok=True)
    with source.open("rb") as fin, target.open("wb") as fout:
        reader = make_reader(fin)
        writer = Writer(fout, chunk_size=256 * 1024, compression=CompressionType.ZSTD)
        writer.start(profile="", library="aerial-print record_console_log")
        schema_ids: dict[int, int] = {}
        channel_ids: dict[int, int] = {}
        for schema, channel, message in reader.iter_messages(log_time_order=True):
            n_in += 1
            index = seen.get(channel.topic, 0)
            seen[channel.topic] = index + 1
            if not keep(channel.topic, index):
                continue
            if schema is not None and schema.id not in schema_ids:
                schema_ids[schema.id] = writer.register_schema(schema.name, schema.encoding,
                                                               schema.data)
            if channel.id not in channel_ids:
                channel_ids[channel.id] = writer.register_channel(
                    channel.topic, channel.message_encoding,
                    schema_ids.get(channel.schema_id, 0), channel.metadata)
            writer.add_message(channel_ids[channel.id], message.log_time, message.data,
                               message.publish_time, message.sequence)
            n_out += 1
        for attachment in reader.iter_attachments():
            writer.add_attachment(attachment.create_time, attachment.log_time, attachment.name,
                                  attachment.media_type, attachment.data)
        for record in reader.iter_metadata():
            writer.add_metadata(record.name, record.metadata)
        writer.finish()
    return n_in, n_out


def record(work: Path) -> Path:
    """Fly the mission once; the run folder."""
    from groundstation.mission import load_mission
    from groundstation.session import RunSession

    session = RunSession(load_mission(MISSION), out_root=work)
    summary = asyncio.run(session.run())
    if not summary["completed"]:
        raise SystemExit(f"the run did not complete: {summary['errors']}")
    return Path(summary["run_dir"])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--from-run", type=Path, help="trim this run folder instead of flying")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        run_dir = args.from_run or record(Path(tmp))
        n_in, n_out = trim(run_dir / "run.mcap", OUT / "run.mcap")
        (OUT / "plan").mkdir(parents=True, exist_ok=True)
        shutil.copy(run_dir / "plan" / "plan.json", OUT / "plan" / "plan.json")
        whole = (run_dir / "run.mcap").stat().st_size
    size = (OUT / "run.mcap").stat().st_size
    print(f"{OUT / 'run.mcap'}: {n_out} of {n_in} messages, {size / 1e6:.2f} MB "
          f"(whole log {whole / 1e6:.2f} MB)")


if __name__ == "__main__":
    main()
