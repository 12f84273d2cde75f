"""The wheeled robot's agent (paper §VII): DWA control on the estimated pose, ν = Tr(Σ_pose)."""

from dfm2.agent.ground.agent import (
    GROUND_METHODS,
    GroundAgent,
    GroundAgentConfig,
    make_ground_agent,
)

__all__ = ["GROUND_METHODS", "GroundAgent", "GroundAgentConfig", "make_ground_agent"]
