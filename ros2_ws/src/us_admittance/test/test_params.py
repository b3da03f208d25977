"""Parameter dataclass: defaults, ranges, cross-field rules, ROS names, the shipped YAML."""
from dataclasses import fields
from pathlib import Path

import pytest

from us_admittance.params import AdmittanceParams, ros_specs, specs
from us_common.parameters import ParameterError, parameter_file_mismatches, read_parameter_file

CONFIG = Path(__file__).resolve().parents[1] / "config" / "admittance.yaml"


def test_defaults_are_valid_and_round_trip_through_ros_names():
    p = AdmittanceParams()
    assert AdmittanceParams.from_ros(p.to_ros()) == p
    assert len({spec.name for _, spec, _ in specs()}) == len(fields(AdmittanceParams))


def test_every_parameter_is_described():
    for _, spec, _ in specs():
        assert len(spec.description) > 15, spec.name


def test_config_matches_the_defaults():
    values = read_parameter_file(CONFIG)
    assert values.pop("use_sim_time") is True
    assert values == AdmittanceParams().to_ros()
    assert parameter_file_mismatches(values, ros_specs()) == []  # and the same types


def test_tool_defaults_are_the_simulated_probe():
    from us_common.robot_description import DEFAULT_PROBE

    p = AdmittanceParams()
    assert p.tool_mass_kg == pytest.approx(DEFAULT_PROBE.tool_mass_kg, abs=1e-6)
    assert p.tool_com_m == pytest.approx(DEFAULT_PROBE.tool_com_in_probe_m, abs=1e-5)


def test_workspace_covers_the_operation_area():
    from us_sim_bridge.scenario import OperationArea

    area, p = OperationArea(), AdmittanceParams()
    assert tuple(p.workspace_center_xy_m) == pytest.approx(area.center_xy_m)
    assert p.workspace_radius_m >= area.radius_m + 0.076 + 0.02  # breast centre anywhere + radius + margin
    assert p.workspace_z_min_m > area.table_z_m


def out_of_range_cases():
    for attr, spec, default in specs():
        if spec.low is None or spec.kind not in (float, int):
            continue
        bad = spec.low - 1 if spec.kind is int else spec.low - abs(spec.low) * 0.5 - 1e-3
        value = tuple([bad] * spec.length) if spec.length else bad
        yield pytest.param(attr, spec.name, value, id=spec.name)


@pytest.mark.parametrize("attr, ros_name, value", list(out_of_range_cases()))
def test_out_of_range_values_are_refused_naming_the_parameter(attr, ros_name, value):
    with pytest.raises(ParameterError) as info:
        AdmittanceParams(**{attr: value})
    assert info.value.name == ros_name and ros_name in str(info.value)


@pytest.mark.parametrize("changes, name", [
    ({"mass": (1.0,) * 5}, "admittance.mass"),
    ({"mass": (1.0, 1.0, float("nan"), 1, 1, 1)}, "admittance.mass"),
    ({"control_rate_hz": "fast"}, "control_rate_hz"),
    ({"tare_samples": 2.5}, "wrench.tare_samples"),
    ({"mode": "dance"}, "mode"),
    ({"stiffness": (100.0, 100.0, 50.0, 1.0, 1.0, 1.0)}, "admittance.stiffness"),
    ({"hand_guiding_stiffness": (0.0, 0.0, 5.0, 1.0, 1.0, 1.0)}, "hand_guiding.stiffness"),
    ({"desired_force_n": 0.3}, "force.desired_n"),  # below contact_lost_n
    ({"hard_force_limit_n": 4.0}, "force.desired_n"),  # F_d above the limit
    ({"retract_speed_mps": 0.08}, "safety.retract_speed_mps"),
    ({"approach_speed_mps": 0.049, "max_linear_velocity_mps": 0.01, "retract_speed_mps": 0.005},
     "force.approach_speed_mps"),
    ({"workspace_z_min_m": 0.5}, "workspace.z_min_m"),
    ({"tare_max_force_n": 8.0, "hard_force_limit_n": 6.0}, "wrench.tare_max_force_n"),
])
def test_invalid_combinations_are_refused(changes, name):
    with pytest.raises(ParameterError) as info:
        AdmittanceParams(**changes)
    assert info.value.name == name


def test_unknown_ros_name_is_refused():
    with pytest.raises(ParameterError, match="unknown parameter"):
        AdmittanceParams.from_ros({"admittance.mas": [1.0] * 6})


def test_integers_for_float_parameters_become_floats():
    p = AdmittanceParams.from_ros({"admittance.mass": [1, 1, 1, 1, 1, 1], "control_rate_hz": 200})
    assert all(isinstance(v, float) for v in p.mass) and isinstance(p.control_rate_hz, float)


def test_docs_list_every_parameter():
    doc = (Path(__file__).resolve().parents[4] / "docs" / "admittance.md").read_text()
    missing = [spec.name for _, spec, _ in specs() if f"`{spec.name}`" not in doc]
    assert not missing, f"docs/admittance.md lacks {missing}"
