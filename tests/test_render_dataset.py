"""``usscan render-dataset``: BUSI layout, labels, determinism, re-rendering, bad input."""
import csv
import json

import cv2
import numpy as np
import pytest
from usscan.cli import main

from us_sim_bridge.image_plane import ImagePlane
from us_sim_bridge.scenario import generate_scenarios, load_scenarios, save_scenarios


@pytest.fixture(scope="module")
def scenario_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("scenarios") / "scenarios.json"
    save_scenarios(path, generate_scenarios(3, 8))
    return path


def _render(scenario_file, out, *extra) -> int:
    return main(["render-dataset", "--scenarios", str(scenario_file), "--out", str(out), "--no-progress", *extra])


def _pngs(folder):
    return sorted(p.name for p in folder.glob("*.png"))


def test_layout_and_labels(scenario_file, tmp_path):
    out = tmp_path / "set"
    assert _render(scenario_file, out, "--per-scenario", "4", "--partial-contact", "0.5") == 0
    scenarios = load_scenarios(scenario_file)
    names = [f"{s.name}_{k:03d}" for s in scenarios for k in range(4)]
    assert _pngs(out) == sorted([n + ".png" for n in names] + [n + "_mask.png" for n in names])
    plane = ImagePlane()
    with (out / "labels.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert [r["name"] for r in rows] == names
    for row in rows:
        image = cv2.imread(str(out / (row["name"] + ".png")), cv2.IMREAD_UNCHANGED)
        mask = cv2.imread(str(out / (row["name"] + "_mask.png")), cv2.IMREAD_UNCHANGED)
        assert image.dtype == np.uint8 and image.shape == (plane.height_px, plane.width_px)
        assert mask.shape == image.shape and set(np.unique(mask)) <= {0, 255}
        area = np.count_nonzero(mask) * plane.row_spacing_m * plane.col_spacing_m
        assert float(row["area_m2"]) == pytest.approx(area)
        assert int(row["visible"]) == int(area > 0)
    for scenario in scenarios:  # frame 0 is the scenario's start pose
        first = next(r for r in rows if r["name"] == f"{scenario.name}_000")
        assert float(first["polar_rad"]) == pytest.approx(scenario.probe_start.polar_rad)
        assert float(first["azimuth_rad"]) == pytest.approx(scenario.probe_start.azimuth_rad)
    meta = json.loads((out / "dataset.json").read_text())
    assert meta["images"] == len(names)
    assert meta["image"]["row_spacing_m"] == pytest.approx(plane.row_spacing_m)


def test_same_file_same_images(scenario_file, tmp_path):
    a, b, c = tmp_path / "a", tmp_path / "b", tmp_path / "c"
    assert _render(scenario_file, a, "--per-scenario", "3") == 0
    assert _render(scenario_file, b, "--per-scenario", "3") == 0
    assert _render(scenario_file, c, "--per-scenario", "3", "--seed", "1") == 0
    assert _pngs(a) == _pngs(b) == _pngs(c)
    for name in _pngs(a):
        assert (a / name).read_bytes() == (b / name).read_bytes()
    assert any((a / n).read_bytes() != (c / n).read_bytes() for n in _pngs(a) if not n.endswith("_000.png"))


def test_rerender_replaces_an_earlier_set_only(scenario_file, tmp_path):
    out = tmp_path / "set"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    assert _render(scenario_file, out, "--per-scenario", "3") == 0
    assert _render(scenario_file, out, "--per-scenario", "1", "--clean") == 0
    assert len(_pngs(out)) == 2 * 3  # one image + mask per scenario, the earlier frames removed
    assert (out / "notes.txt").read_text() == "mine"


def test_bad_scenario_file_is_a_clear_error(tmp_path, capsys):
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"version": 1, "scenarios": [{"name": "x"}]}))
    assert _render(bad, tmp_path / "out") == 2
    assert "missing section 'breast'" in capsys.readouterr().err
    assert _render(tmp_path / "missing.json", tmp_path / "out") == 2
