"""Scenario file validation: each bad file is refused with a message naming the scenario and field."""
import copy
import json

import pytest

from us_sim_bridge.scenario import generate_scenarios, load_scenarios, save_scenarios, scenario_seed

GOOD = {"name": "s001",
        "breast": {"center_xy_m": [0.03, -0.05], "yaw_rad": 0.3, "radius_m": 0.076},
        "seroma": {"center_m": [0.012, -0.02, 0.035], "radius_m": 0.012},
        "probe_start": {"polar_rad": 0.35, "azimuth_rad": 1.2, "roll_rad": 0.0}}


def _doc(change=None, scenarios=None):
    item = copy.deepcopy(GOOD)
    if change is not None:
        change(item)
    return {"version": 1, "scenarios": [item] if scenarios is None else scenarios}


BAD = {
    "not_json": ("{", "not valid JSON"),
    "version": ({"version": 2, "scenarios": [GOOD]}, "unsupported version 2"),
    "empty": ({"version": 1, "scenarios": []}, "'scenarios' must be a non-empty list"),
    "no_name": (_doc(lambda d: d.pop("name")), r"scenarios\[0\].name: must be a non-empty string"),
    "no_breast": (_doc(lambda d: d.pop("breast")), r"\('s001'\): missing section 'breast'"),
    "off_table": (_doc(lambda d: d["breast"].update(center_xy_m=[0.2, 0.0])), "outside its radius 0.114 m"),
    "nan": (_doc(lambda d: d["seroma"].update(radius_m=float("nan"))), "seroma.radius_m: must be a finite number"),
    "text_number": (_doc(lambda d: d["breast"].update(yaw_rad="0.3")), "breast.yaw_rad: must be a finite number"),
    "short_vector": (_doc(lambda d: d["seroma"].update(center_m=[0.0, 0.01])), "center_m: must be a list of 3"),
    "seroma_too_big": (_doc(lambda d: d["seroma"].update(radius_m=0.07)), "does not fit inside the breast"),
    "seroma_below": (_doc(lambda d: d["seroma"].update(center_m=[0.0, 0.0, 0.005])), "reaches below the breast base"),
    "steep_start": (_doc(lambda d: d["probe_start"].update(polar_rad=1.5)), "probe_start.polar_rad: must be in"),
    "duplicates": (_doc(scenarios=[GOOD, GOOD]), r"duplicate scenario names \['s001'\]"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_files_are_refused_with_a_clear_message(tmp_path, case):
    content, message = BAD[case]
    path = tmp_path / f"{case}.json"
    path.write_text(content if isinstance(content, str) else json.dumps(content))
    with pytest.raises(ValueError, match=message) as info:
        load_scenarios(path)
    assert str(path) in str(info.value)  # the message names the file


def test_good_file_round_trips_with_extra_fields(tmp_path):
    item = copy.deepcopy(GOOD)
    item["note"] = "kept"
    path = tmp_path / "good.json"
    path.write_text(json.dumps({"version": 1, "scenarios": [item]}))
    (scenario,) = load_scenarios(path)
    assert scenario.extra == {"note": "kept"}
    save_scenarios(tmp_path / "again.json", [scenario])
    (again,) = load_scenarios(tmp_path / "again.json")
    assert again == scenario and again.extra == scenario.extra
    assert scenario_seed(again) == scenario_seed(scenario)


def test_scenario_seed_depends_on_the_content():
    a, b = generate_scenarios(2, 1)
    assert scenario_seed(a) != scenario_seed(b)
    assert scenario_seed(a) == scenario_seed(generate_scenarios(2, 1)[0])
    assert 0 <= scenario_seed(a) < 2**63
