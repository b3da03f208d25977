"""sim_node parameters (ROS-free): config/sim.yaml equals the specs; bad values name the parameter."""
from pathlib import Path

import pytest

from us_common.parameters import ParameterError, parameter_file_mismatches, read_parameter_file
from us_sim_bridge.scenario import OperationArea, generate_scenarios, save_scenarios
from us_sim_bridge.sim_params import SPECS, SimNodeParams, scenario_from_params

CONFIG = Path(__file__).resolve().parents[1] / "config" / "sim.yaml"


def test_config_matches_the_specs():
    values = read_parameter_file(CONFIG)
    assert values["use_sim_time"] is False  # the sim is the clock
    assert parameter_file_mismatches(values, SPECS) == []  # same names, values and types


def test_defaults_build_the_default_world_config():
    params = SimNodeParams.from_values({})
    config = params.sim_config()
    assert config.physics_rate_hz == 500.0 and params.steps_per_state == 2
    assert config.area == OperationArea()
    assert config.contact.stiffness_n_per_m_1_5 == 3.0e4


@pytest.mark.parametrize("name, value, message", [
    ("physics_rate_hz", 10.0, "outside"),
    ("real_time_factor", -1.0, "outside"),
    ("scenario_index", 1.5, "integer"),
    ("seed", "one", "number"),
    ("scenario_file", 3, "string"),
    ("operation_area.center_xy_m", [0.5], "exactly 2"),
    ("contact.friction_coefficient", float("nan"), "finite"),
])
def test_bad_values_name_the_parameter(name, value, message):
    with pytest.raises(ParameterError, match=message) as info:
        SimNodeParams.from_values({name: value})
    assert f"'{name}'" in str(info.value) and info.value.name == name


def test_scenario_selection(tmp_path):
    area = OperationArea()
    drawn = scenario_from_params(SimNodeParams.from_values({"seed": 4}), area)
    assert drawn.name == "seed4_001"
    path = tmp_path / "s.json"
    scenarios = generate_scenarios(3, 2)
    save_scenarios(path, scenarios)
    chosen = scenario_from_params(SimNodeParams.from_values({"scenario_file": str(path), "scenario_index": 2}), area)
    assert chosen == scenarios[2]
    with pytest.raises(ValueError, match="out of range"):
        scenario_from_params(SimNodeParams.from_values({"scenario_file": str(path), "scenario_index": 3}), area)
    with pytest.raises(FileNotFoundError):
        scenario_from_params(SimNodeParams.from_values({"scenario_file": str(tmp_path / "none.json")}), area)
