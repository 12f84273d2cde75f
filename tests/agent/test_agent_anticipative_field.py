"""dfm2-anticipative's hazard term: broad priors at listed hazards until experience
settles them — superseded by a learned instance, or cleared by a harmless pass."""

from __future__ import annotations

import numpy as np
import pytest

from dfm2.agent import method_config
from dfm2.agent.anticipative import ListedEntry
from dfm2.agent.hazard_map import InstanceTrack
from dfm2.agent.hazard_terms import HazardContext, hazard_term_class

CONFIG = method_config("dfm2-anticipative")


def _track(track_id: int, centre, entry_index: int = 0) -> InstanceTrack:
    pts = np.asarray(centre, dtype=float) + np.array([[0.0, 0.0, 0.0], [0.2, 0.0, 0.0]])
    return InstanceTrack(track_id, entry_index, pts, 1.0, 0.0, 0.0)


def _listed(description: str, clearance_m: float = 2.0, confidence: float = 0.8) -> ListedEntry:
    return ListedEntry(description, clearance_m, confidence, np.zeros(3, np.float32), 0.0)


def _context(listed, tracks=()) -> HazardContext:
    return HazardContext(1.0, list(tracks), list(listed), "anticipative-field", lambda trs: [])


@pytest.fixture
def term():
    return hazard_term_class("anticipative-field")(CONFIG)


def test_listed_hazards_are_broad_weak_priors(term) -> None:
    fan = (_track(1, (5.0, 0.0, 1.5)), _listed("drum fan"))
    cost = term.build(_context([fan]))
    h = CONFIG.hazard
    peak = float(cost.cost(np.array([[5.1, 0.0, 1.5]]))[0])
    assert peak == pytest.approx(h.prior_weight * 0.8, rel=1e-2)
    sigma = h.prior_sigma_per_clearance * 2.0
    at_sigma = float(cost.cost(np.array([[5.1, sigma, 1.5]]))[0])
    assert at_sigma == pytest.approx(peak * np.exp(-0.5), rel=1e-2)
    assert h.prior_weight < method_config("pro-active").hazard.gaussian_weight  # weaker


def test_a_learned_instance_supersedes_the_prior(term) -> None:
    fan = (_track(1, (5.0, 0.0, 1.5)), _listed("drum fan"))
    learned = _track(2, (5.5, 0.5, 1.4))
    assert term.build(_context([fan], [learned])) is None  # no fields transferred, no prior
    far = _track(3, (15.0, 0.0, 1.5))
    assert term.build(_context([fan], [far])) is not None


def test_a_harmless_pass_clears_the_description_for_good(term) -> None:
    decoy = (_track(1, (5.0, 0.0, 1.5)), _listed("idle fan"))
    fan = (_track(2, (12.0, 0.0, 1.5)), _listed("drum fan"))
    assert term.build(_context([decoy, fan])) is not None
    theta = 0.1
    changed = [
        term.observe(t, np.array([x, 1.0, 1.5]), 0.05, theta)
        for t, x in [(1.0, 1.0), (2.0, 4.0), (3.0, 6.0), (4.0, 8.0)]
    ]
    assert changed == [False, False, False, True] and term.cleared == {"idle fan"}
    # pushed past θ beside the fan: not cleared
    for t, x, nu in [(5.0, 11.0, 0.3), (6.0, 12.5, 0.2), (7.0, 15.0, 0.05)]:
        assert not term.observe(t, np.array([x, 1.0, 1.5]), nu, theta)
    assert term.cleared == {"idle fan"}
    cost = term.build(_context([decoy, fan]))  # only the fan keeps a prior
    assert float(cost.cost(np.array([[5.0, 0.0, 1.5]]))[0]) < 1e-4  # the fan's far tail
    assert float(cost.cost(np.array([[12.0, 0.0, 1.5]]))[0]) > 0.3
    # a new mission (time restarts) lists the decoy again: still cleared
    term.observe(0.5, np.array([0.0, 0.0, 1.5]), 0.0, theta)
    cost = term.build(_context([decoy]))
    assert cost is None


def test_the_method_is_registered_with_its_term() -> None:
    assert CONFIG.hazard_term == "anticipative-field" and CONFIG.slow_loop and CONFIG.anticipative
