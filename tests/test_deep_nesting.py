"""Input nested deeper than Python's parsers recurse is refused with the file's name,
not a RecursionError traceback: scenario TOML, library JSON, run configs, topic maps."""

from __future__ import annotations

import pytest

DEEP_TOML = "name = " + "[" * 3000 + "]" * 3000 + "\n"
DEEP_JSON = "[" * 200_000 + "]" * 200_000


def test_a_deeply_nested_scenario_is_a_scenario_error(tmp_path) -> None:
    from dfm2.sim.core.schema import ScenarioError
    from dfm2.sim.drone.scenario_io import load_scenario

    path = tmp_path / "deep.toml"
    path.write_text(DEEP_TOML)
    with pytest.raises(ScenarioError, match="deep.toml: invalid TOML: nested too deeply"):
        load_scenario(path)


def test_deeply_nested_json_and_topic_maps_name_the_file(tmp_path) -> None:
    from dfm2.eval.common.run_config import RunConfig
    from dfm2.eval.rosbag import BagError, load_topic_map
    from dfm2.library import read_library_json

    js = tmp_path / "deep.json"
    js.write_text(DEEP_JSON)
    with pytest.raises(ValueError, match="deep.json: malformed JSON .nested too deeply"):
        read_library_json(js)
    with pytest.raises(ValueError, match="--config: .*deep.json: not valid JSON .nested"):
        RunConfig.read(js)
    toml = tmp_path / "deep.toml"
    toml.write_text(DEEP_TOML.replace("name", "odometry"))
    with pytest.raises(BagError, match="deep.toml is not valid TOML: nested too deeply"):
        load_topic_map(toml)
