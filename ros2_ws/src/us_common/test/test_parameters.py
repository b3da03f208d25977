"""ParameterSpec checks and the parameter-file check (ROS-free)."""
import pytest

from us_common.parameters import (ParameterError, ParameterSpec, check_values, parameter_file_mismatches,
                                  read_parameter_file)

SPECS = (
    ParameterSpec("rate_hz", 250.0, "control rate", "Hz", 1.0, 1000.0),
    ParameterSpec("samples", 25, "samples averaged", "", 1, 100),
    ParameterSpec("mode", "hold", "mode", choices=("hold", "track"), dynamic=True),
    ParameterSpec("enabled", True, "on or off"),
    ParameterSpec("gains", (1.0, 2.0), "gains", "", 0.0, 10.0, length=2),
)


def test_values_are_normalised():
    rate, samples, _, _, gains = SPECS
    assert rate.check(200) == 200.0 and isinstance(rate.check(200), float)
    assert samples.check(3.0) == 3 and isinstance(samples.check(3.0), int)
    assert gains.check([1, 2]) == (1.0, 2.0)
    assert gains.kind is float and gains.ros_default == [1.0, 2.0]
    assert rate.text == "control rate [Hz]"


@pytest.mark.parametrize("index, value, message", [
    (0, 0.5, "outside"), (0, float("nan"), "finite"), (0, "fast", "number"), (0, True, "number"),
    (1, 2.5, "integer"), (2, "dance", "one of"), (2, 3, "string"), (3, 1, "true or false"),
    (4, [1.0], "exactly 2"), (4, [1.0, 11.0], "outside"), (4, "ab", "exactly 2"),
])
def test_bad_values_name_the_parameter_and_the_rule(index, value, message):
    spec = SPECS[index]
    with pytest.raises(ParameterError, match=message) as info:
        spec.check(value)
    assert info.value.name == spec.name and f"parameter '{spec.name}'" in str(info.value)


def test_a_spec_whose_default_breaks_it_is_refused():
    with pytest.raises(ParameterError):
        ParameterSpec("x", 5.0, "x", low=0.0, high=1.0)
    with pytest.raises(ValueError, match="both"):
        ParameterSpec("x", 0.5, "x", low=0.0)


def test_check_values_fills_defaults_and_refuses_unknown_names():
    values = check_values(SPECS, {"samples": 7})
    assert values["samples"] == 7 and values["rate_hz"] == 250.0 and values["gains"] == (1.0, 2.0)
    with pytest.raises(ParameterError, match="unknown parameter"):
        check_values(SPECS, {"sample": 7})


def test_parameter_file_check_finds_every_difference(tmp_path):
    good = tmp_path / "good.yaml"
    good.write_text("/**:\n  ros__parameters:\n    use_sim_time: true\n    rate_hz: 250.0\n    samples: 25\n"
                    "    mode: hold\n    enabled: true\n    gains: [1.0, 2.0]\n")
    assert parameter_file_mismatches(read_parameter_file(good), SPECS) == []
    bad = tmp_path / "bad.yaml"
    bad.write_text("/**:\n  ros__parameters:\n    rate_hz: 250\n    samples: 26\n    mode: hold\n"
                   "    gains: [1.0, 2.0]\n    extra:\n      value: 1\n")
    problems = parameter_file_mismatches(read_parameter_file(bad), SPECS)
    assert any("'rate_hz' is 250" in p for p in problems)  # an int where the spec has a float
    assert any("'samples' is 26" in p for p in problems)
    assert "'enabled' is missing" in problems and "'extra.value' is not a parameter of the node" in problems
    assert len(problems) == 4
    with pytest.raises(ValueError, match="ros__parameters"):
        read_parameter_file(bad, node="/other")
