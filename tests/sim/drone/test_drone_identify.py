"""The planner's packaged QuadX step response is what the simulator measures now."""

from __future__ import annotations

import numpy as np
import pytest

from dfm2.planning.response import QUADX_HORIZONTAL
from dfm2.sim.drone.identify import measure_step_response


def test_packaged_table_matches_a_fresh_step_test() -> None:
    measured = measure_step_response("x", 1.5, seed=2)
    t = np.linspace(0.0, 10.0, 201)
    assert np.max(np.abs(measured.velocity(t) - QUADX_HORIZONTAL.velocity(t))) < 0.02
    assert np.max(np.abs(measured.distance(t) - QUADX_HORIZONTAL.distance(t))) < 0.02


def test_unknown_axis_is_named() -> None:
    with pytest.raises(ValueError, match="axis"):
        measure_step_response("y")
