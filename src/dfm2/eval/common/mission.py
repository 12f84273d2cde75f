"""What every mission needs, in any world (drone or ground): the calibration run, and
the danger library in a file or on a fleet server."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from dfm2.agent.base import Agent, MissionSpec
from dfm2.sim.perception import bind_simulated_perception
from dfm2.types import Observation


def run_calibration(
    world: Any,
    agent: Agent,
    nominal: Any,
    seed: int,
    spec: MissionSpec,
    observe: Callable[[Observation], None] | None = None,
) -> Observation:
    """Reset ``world`` in the hazard-free ``nominal`` scenario and ``agent`` with the
    mission ``spec`` (and the world's label names), then step until the agent is
    calibrated or the episode ends; ``observe`` sees every step's observation.
    Returns the last observation."""
    obs = world.reset(nominal, seed=seed)
    bind_simulated_perception(agent, world)
    agent.reset(spec)
    while not agent.calibrated and not obs.done:
        obs = world.step(agent.act(obs))
        if observe is not None:
            observe(obs)
    return obs


def agent_library(config: Any, location: str | Path) -> tuple[Any, Any]:
    """(encoder, danger library) of an agent config with the library at ``location``
    — a SQLite file (created if absent) or a fleet URL (``postgresql://…``, the
    namespace of the config's embodiment ``robot`` and encoder; the library follows
    fleet-mates' commits as they happen) — or (None, None) for a config without
    perception."""
    from dfm2.library.locations import open_library

    if not config.needs_perception:
        return None, None
    encoder = config.encoder.build()
    library = open_library(
        location, encoder.encoder_id, encoder.embedding_dim, embodiment=config.robot
    )
    return encoder, library
