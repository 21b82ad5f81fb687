"""The three validated formats keep their words: the bad-input corpus of
``tests/validation_corpus.py`` gives the stored messages, and the pydantic models behave as the
settings the rest of the code sees (frozen dataclasses, radians, resolved paths)."""

from __future__ import annotations

import dataclasses
import json
import math
import os
from pathlib import Path

import pytest
import validation_corpus as corpus

from groundstation.mission import parse_mission
from groundstation.mission.schema import NmpcSettings, SearchSettings


@pytest.fixture(scope="module")
def found(tmp_path_factory) -> dict[str, list[str]]:
    key = os.environ.pop("AERIAL_PRINT_SIGNING_KEY", None)  # the corpus assumes none is set
    try:
        return corpus.messages(tmp_path_factory.mktemp("corpus"))
    finally:
        if key is not None:
            os.environ["AERIAL_PRINT_SIGNING_KEY"] = key


EXPECTED = json.loads(corpus.GOLDEN.read_text())


@pytest.mark.parametrize("case", sorted(EXPECTED))
def test_corpus_messages_are_unchanged(found, case) -> None:
    assert found[case] == EXPECTED[case]


def test_every_case_is_refused() -> None:
    assert all(EXPECTED.values()), [k for k, v in EXPECTED.items() if not v]


def test_settings_stay_dataclasses_in_radians(tmp_path: Path) -> None:
    mission = parse_mission(corpus.BASE + "[search]\nphi_conn_max_deg = 30\n", base_dir=tmp_path)
    assert math.isclose(mission.search.phi_conn_max, math.radians(30))
    assert mission.fleet.uavs[0].base == (0.0, 0.0, 0.0)
    assert isinstance(mission.fleet.uavs[0].material_m3, float)
    assert mission.mesh.path.is_absolute()
    changed = dataclasses.replace(mission.search, normals=8)
    assert changed.normals == 8 and changed.phi_conn_max == mission.search.phi_conn_max
    assert dataclasses.asdict(SearchSettings())["phi_conn_max"] == pytest.approx(math.pi / 4)
    with pytest.raises(dataclasses.FrozenInstanceError):
        mission.search.normals = 3  # type: ignore[misc]
    assert NmpcSettings(horizon=10).horizon == 10
