"""Every file reader on damaged files: empty, truncated, corrupted (bytes flipped), foreign (random bytes)
and of a wrong format version give a ValueError (or FileNotFoundError) that names the file and the
problem; the CLI commands that read them print it without a traceback and exit 2 (or report the bag
as skipped).

Readers: scenario file (`load_scenarios`), model file (`load_model`), demonstration bag (`read_bag`),
ROS parameter file (`check_parameter_file`, which the orchestrator runs on every node's
``params_files`` before starting anything), U-Net weights (`load_weights`), graph file
(`load_graph_file`). Parameter and graph files have no format version.
"""
from __future__ import annotations

import json
import shutil
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from us_common.parameters import check_parameter_file
from us_demonstrations import read_bag
from us_demonstrations.synthetic import write_synthetic_demonstration
from us_perception.segmenter import DEFAULT_WEIGHTS
from us_perception.unet_model import load_weights
from us_promp_core import load_model
from us_sim_bridge.scenario import generate_scenarios, load_scenarios, save_scenarios
from usscan.orchestrator import load_graph_file
from usscan.scan.closed_loop import expert_training_set, fit_models

DAMAGES = ("empty", "truncated", "corrupted", "foreign", "wrong_version")
SIM_CONFIG = Path(__file__).resolve().parents[1] / "ros2_ws" / "src" / "us_sim_bridge" / "config" / "sim.yaml"


def _damage(data: bytes, kind: str) -> bytes:
    if kind == "empty":
        return b""
    if kind == "truncated":
        return data[: len(data) // 2]
    if kind == "corrupted":  # 2 % of the bytes flipped, the first one included
        damaged = bytearray(data)
        for i in [0, *np.random.default_rng(0).integers(0, len(data), size=max(8, len(data) // 50))]:
            damaged[i] ^= 0xFF
        return bytes(damaged)
    if kind == "foreign":
        return np.random.default_rng(1).bytes(4096)
    raise AssertionError(kind)


def _scenario_v2(path: Path) -> None:
    doc = json.loads(path.read_text())
    path.write_text(json.dumps({**doc, "version": 2}))


def _model_v2(path: Path) -> None:
    with np.load(path, allow_pickle=False) as archive:
        arrays = {k: archive[k] for k in archive.files}
    key = next(k for k, v in arrays.items() if v.dtype.kind == "U" and '"version"' in str(v))
    arrays[key] = np.array(str(arrays[key]).replace('"version": 1', '"version": 99'))
    with path.open("wb") as f:
        np.savez(f, **arrays)


def _weights_v2(path: Path) -> None:
    import torch

    blob = torch.load(str(path), weights_only=True)
    torch.save({**blob, "format": "us_perception.seroma_unet/2"}, str(path))


def _bag_v2(bag: Path) -> None:
    meta = bag / "metadata.yaml"
    meta.write_text(meta.read_text().replace("version: 9", "version: 99", 1))


@pytest.fixture(scope="module")
def originals(tmp_path_factory) -> dict[str, Path]:
    """One good file of each kind."""
    root = tmp_path_factory.mktemp("originals")
    save_scenarios(root / "scenarios.json", generate_scenarios(2, seed=1))
    arrays, durations = expert_training_set(generate_scenarios(6, seed=1000), seed=2000)
    (root / "models").mkdir()
    for name, model in fit_models(arrays, durations).items():
        model.save(root / "models" / f"{name}.npz")
    bag = write_synthetic_demonstration(root / "bags", "demo_000", seed=0)
    (root / "graph.yaml").write_text("nodes:\n  - {package: us_sim_bridge, executable: sim_node}\n")
    shutil.copy(SIM_CONFIG, root / "params.yaml")
    shutil.copy(DEFAULT_WEIGHTS, root / "weights.pt")
    return {"scenario": root / "scenarios.json", "model": root / "models" / "interval.npz", "bag": bag,
            "graph": root / "graph.yaml", "params": root / "params.yaml", "weights": root / "weights.pt"}


# reader, the file in a bag directory that is damaged (None: the file itself), the wrong-version edit
READERS: dict[str, tuple[Callable, Callable[[Path], Path] | None, Callable[[Path], None] | None]] = {
    "scenario": (load_scenarios, None, _scenario_v2),
    "model": (load_model, None, _model_v2),
    "bag": (read_bag, lambda bag: next(bag.glob("*.mcap")), _bag_v2),
    "params": (check_parameter_file, None, None),
    "weights": (load_weights, None, _weights_v2),
    "graph": (load_graph_file, None, None),
}


def damaged_copy(originals: dict[str, Path], reader: str, kind: str, where: Path) -> Path:
    """A copy of the good ``reader`` file in ``where`` with ``kind`` of damage."""
    source = originals[reader]
    target = where / f"{kind}_{source.name}"
    if source.is_dir():
        shutil.copytree(source, target)
    else:
        shutil.copy(source, target)
    _, inner, to_wrong_version = READERS[reader]
    if kind == "wrong_version":
        to_wrong_version(target)
    else:
        damaged_file = inner(target) if inner else target
        damaged_file.write_bytes(_damage(damaged_file.read_bytes(), kind))
    return target


CASES = [(reader, kind) for reader in READERS for kind in DAMAGES
         if kind != "wrong_version" or READERS[reader][2] is not None]


def test_the_good_files_are_read(originals):
    for reader, (read, _, _) in READERS.items():
        assert read(originals[reader]) is not None, reader


@pytest.mark.parametrize("reader,kind", CASES)
def test_a_damaged_file_gives_an_error_naming_it(originals, tmp_path, reader, kind):
    path = damaged_copy(originals, reader, kind, tmp_path)
    read = READERS[reader][0]
    if reader == "params" and kind == "truncated":
        # half of a valid YAML mapping can be a valid, shorter mapping: rcl would read it too; cut
        # mid-line instead so that the file is broken for any reader
        path.write_bytes(path.read_bytes().rstrip(b"\n") + b"\n    broken: [1, 2\n")
    with pytest.raises((ValueError, FileNotFoundError)) as caught:
        read(path)
    message = str(caught.value)
    assert str(path) in message, message
    assert len(message.splitlines()) <= 3 and "Traceback" not in message
    assert len(message) > len(str(path)) + 10, f"no problem named: {message}"


def _usscan(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "usscan", *args], capture_output=True, text=True, timeout=120)


@pytest.mark.ros
@pytest.mark.parametrize("kind", ["empty", "corrupted", "wrong_version"])
def test_the_cli_prints_a_damaged_file_without_a_traceback(originals, tmp_path, kind):
    scenario = damaged_copy(originals, "scenario", kind, tmp_path)
    done = _usscan("scan", "--scenario", str(scenario), "--method", "servo")
    assert done.returncode == 2 and str(scenario) in done.stderr and "Traceback" not in done.stderr, done.stderr

    models = tmp_path / f"models_{kind}"
    models.mkdir()
    damaged_copy(originals, "model", kind, tmp_path).rename(models / "interval.npz")
    done = _usscan("scan", "--scenario", str(originals["scenario"]), "--method", "interval", "--models", str(models))
    assert done.returncode == 2 and "interval.npz" in done.stderr and "Traceback" not in done.stderr, done.stderr

    bags = tmp_path / f"bags_{kind}"
    bags.mkdir()
    bag = damaged_copy(originals, "bag", kind, bags)
    done = _usscan("train", "--bags", str(bags), "--out", str(tmp_path / "out"), "--quiet")
    text = done.stdout + done.stderr
    assert done.returncode == 2 and bag.name in text and "Traceback" not in text, text

    if kind != "wrong_version":
        graph = damaged_copy(originals, "graph", kind, tmp_path)
        done = _usscan("launch", str(graph), "--log-dir", str(tmp_path / "logs"))
        assert done.returncode == 2 and str(graph) in done.stderr and "Traceback" not in done.stderr, done.stderr
        params = damaged_copy(originals, "params", kind, tmp_path)
        graph = tmp_path / f"graph_{kind}.yaml"
        graph.write_text(f"nodes:\n  - {{package: us_sim_bridge, executable: sim_node, params_files: [{params}]}}\n")
        done = _usscan("launch", str(graph), "--log-dir", str(tmp_path / "logs"))
        assert done.returncode == 2 and str(params) in done.stderr and "Traceback" not in done.stderr, done.stderr
