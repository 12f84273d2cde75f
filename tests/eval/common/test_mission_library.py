"""The library a mission carries (``--library`` of demo / replay): a file or a fleet
URL, in the namespace of the agent's embodiment and encoder."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from dfm2.agent import method_config
from dfm2.agent.ground.agent import ground_stage_config
from dfm2.eval.common.mission import agent_library
from dfm2.library import DangerEntry, SqliteLibraryStore
from pg_helpers import need_psycopg


def _wind(encoder: object, robot: str) -> DangerEntry:
    dim = encoder.embedding_dim  # type: ignore[attr-defined]
    return DangerEntry(
        entry_id=f"wind-{robot}",
        description="gust from the open bay door",
        embedding=np.random.default_rng(3).normal(size=dim),
        encoder_id=encoder.encoder_id,  # type: ignore[attr-defined]
        signal_kind="tracking_error",
        created_at_s=1.7e9,
    )


def test_a_file_library_is_bound_to_the_agents_embodiment(tmp_path: Path) -> None:
    config = method_config("dfm2", library_mode="carry")
    encoder, library = agent_library(config, tmp_path / "robot.db")
    with library:
        assert library.store.embodiment == config.robot == "quadrotor"
        assert not library.following
        library.add(_wind(encoder, "drone"))
    with SqliteLibraryStore.open_existing(tmp_path / "robot.db") as store:
        assert store.embodiment == "quadrotor" and len(store.load_all()) == 1


def test_fleet_agents_share_their_embodiments_namespace_only(pg_url: str) -> None:
    need_psycopg()
    drone = method_config("dfm2", library_mode="carry")
    ground = ground_stage_config("dwa+dfm2", "field", True, library_mode="carry")
    encoder, first = agent_library(drone, pg_url)
    _, mate = agent_library(drone, pg_url)
    _, rover = agent_library(ground, pg_url)
    try:
        assert first.following and mate.following and rover.following
        first.add(_wind(encoder, "drone"))
        deadline = time.monotonic() + 1.0
        while "wind-drone" not in mate and time.monotonic() < deadline:
            time.sleep(0.01)
        assert mate.entry_ids == ("wind-drone",)  # a fleet-mate has it within a second
        time.sleep(0.2)
        assert len(rover) == 0  # a wheeled robot never sees the drone's wind
        assert rover.store.embodiment == "wheeled robot"
        assert (
            rover.encoder_id == first.encoder_id
        )  # same feature space: only embodiment parts them
    finally:
        for library in (first, mate, rover):
            library.close()
