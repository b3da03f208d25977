"""Model files: round trips and every kind of bad file."""
import json
import zipfile

import numpy as np
import pytest

from us_promp_core import FORMAT_NAME, IntervalIProMP, IProMP, ModelFileError, load_model

NAMES = ["area", "lateral", "x", "y"]
Z = np.linspace(0, 1, 13)


@pytest.fixture
def fitted(demos):
    return {
        "IProMP": IProMP(n_basis=10, width=0.09, ridge=1e-5, cov_reg=1e-5).fit(demos, [1, 0], dim_names=NAMES, sample_rate=30.0),
        "IntervalIProMP": IntervalIProMP(n_basis=10, gamma=7.0, alpha0=0.3, unobserved_alpha="fixed").fit(
            demos, [1, 0], dim_names=NAMES, sample_rate=30.0
        ),
    }


def assert_same_ipromp(a, b):
    for name in ("weight_mean", "weight_cov", "obs_noise_var", "dim_variance", "durations"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    for x, y in zip(a.observations, b.observations):
        np.testing.assert_array_equal(x, y)
    assert (a.n_basis, a.width, a.ridge, a.cov_reg) == (b.n_basis, b.width, b.ridge, b.cov_reg)
    assert (a.dim_names, a.observed_dims, a.duration) == (b.dim_names, b.observed_dims, b.duration)
    np.testing.assert_array_equal(a.prior().weight_cov, b.prior().weight_cov)
    np.testing.assert_array_equal(a.mean_trajectory(Z), b.mean_trajectory(Z))


def assert_same(a, b):
    assert type(a) is type(b)
    if isinstance(a, IntervalIProMP):
        assert_same_ipromp(a.upper, b.upper)
        assert_same_ipromp(a.lower, b.lower)
        np.testing.assert_array_equal(a.alpha_history, b.alpha_history)
        assert (a.gamma, a.alpha0, a.unobserved_alpha) == (b.gamma, b.alpha0, b.unobserved_alpha)
        np.testing.assert_array_equal(a.mean_trajectory(Z), b.mean_trajectory(Z))
    else:
        assert_same_ipromp(a, b)


@pytest.mark.parametrize("cls_name", ["IProMP", "IntervalIProMP"])
@pytest.mark.parametrize("conditioned", [False, True])
def test_round_trip(tmp_path, fitted, cls_name, conditioned):
    model = fitted[cls_name]
    if conditioned:
        model = model.condition([0.1, 0.3], [[0.05, 0.4], [0.1, 0.8]], [1e-4, 2e-4])
        model = model.condition_on_times([0.0, 1.0], [[0.0, 0.3], [0.02, 0.5]], 1e-4, duration=3.0)
    path = tmp_path / "model.npz"
    model.save(path)
    cls = type(model)
    for loaded in (cls.load(path), load_model(path), load_model(str(path))):
        assert_same(model, loaded)
    again = cls.load(path)
    # a loaded model keeps working like the original
    np.testing.assert_allclose(
        again.condition([0.6], [[0.3, 1.1]], 1e-4).mean_trajectory(Z),
        model.condition([0.6], [[0.3, 1.1]], 1e-4).mean_trajectory(Z),
    )


def test_metadata_content(tmp_path, fitted):
    path = tmp_path / "m.npz"
    fitted["IntervalIProMP"].save(path)
    with np.load(path, allow_pickle=False) as data:
        meta = json.loads(str(data["metadata"]))
        assert data["upper.weight_cov"].shape == (40, 40)
    assert meta["format"] == FORMAT_NAME and meta["version"] == 1 and meta["class"] == "IntervalIProMP"
    assert meta["upper"]["dim_names"] == NAMES and meta["lower"]["observed_dims"] == [1, 0]
    assert meta["upper"]["width"] > meta["lower"]["width"] and meta["model"]["alpha"] == [0.3] * 4


def test_save_does_not_append_a_suffix(tmp_path, fitted):
    path = tmp_path / "model.bin"
    fitted["IProMP"].save(path)
    assert path.is_file() and IProMP.load(path).n_dims == 4


def rewrite(path, out, drop=(), replace=None, meta_update=None):
    """Copy an .npz, dropping/replacing arrays or editing the metadata."""
    with np.load(path, allow_pickle=False) as data:
        arrays = {k: data[k] for k in data.files if k not in drop}
    if meta_update is not None:
        meta = json.loads(str(arrays["metadata"]))
        meta_update(meta)
        arrays["metadata"] = np.array(json.dumps(meta))
    arrays.update(replace or {})
    np.savez(out, **arrays)
    return out


def set_nested(path_keys, value):
    def update(meta):
        target = meta
        for key in path_keys[:-1]:
            target = target[key]
        target[path_keys[-1]] = value
    return update


@pytest.fixture
def saved(tmp_path, fitted):
    paths = {}
    for name, model in fitted.items():
        paths[name] = tmp_path / f"{name}.npz"
        model.condition([0.2], [[0.05, 0.5]], 1e-4).save(paths[name])
    return paths


BAD_EDITS = {
    "format version": (dict(meta_update=set_nested(["version"], 2)), "version"),
    "format name": (dict(meta_update=set_nested(["format"], "other")), "format"),
    "class": (dict(meta_update=set_nested(["class"], "Mystery")), "Mystery"),
    "missing metadata": (dict(drop=["metadata"]), "metadata"),
    "missing array": (dict(drop=["weight_cov"]), "weight_cov"),
    "shape mismatch": (dict(replace={"weight_mean": np.zeros(7)}), "shape"),
    "nan in array": (dict(replace={"prior_mean": np.full(40, np.nan)}), "NaN"),
    "asymmetric cov": (dict(replace={"weight_cov": np.triu(np.ones((40, 40)))}), "symmetric"),
    "missing field": (dict(meta_update=lambda m: m["model"].pop("n_basis")), "n_basis"),
    "bad field type": (dict(meta_update=set_nested(["model", "n_basis"], "ten")), "n_basis"),
    "bad observed dims": (dict(meta_update=set_nested(["model", "observed_dims"], [0, 9])), "observed"),
    "bad json": (dict(replace={"metadata": np.array("{not json")}), "JSON"),
    "metadata not a string": (dict(replace={"metadata": np.zeros(3)}), "metadata"),
    "negative duration": (dict(replace={"durations": -np.ones(12)}), "durations"),
}


@pytest.mark.parametrize("edit", list(BAD_EDITS))
def test_bad_ipromp_files(tmp_path, saved, edit):
    kwargs, message = BAD_EDITS[edit]
    path = rewrite(saved["IProMP"], tmp_path / "bad.npz", **kwargs)
    for loader in (IProMP.load, load_model):
        with pytest.raises(ValueError, match=message):
            loader(path)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(drop=["lower.weight_mean"]), "lower.weight_mean"),
        (dict(replace={"alpha_history": np.full((2, 4), 1.5)}), "alpha_history"),
        (dict(replace={"alpha_history": np.full((5, 4), 0.5)}), "alpha_history"),
        (dict(meta_update=lambda m: m.pop("upper")), "upper"),
        (dict(meta_update=set_nested(["model", "gamma"], -1.0)), "gamma"),
        (dict(meta_update=set_nested(["model", "unobserved_alpha"], "median")), "unobserved_alpha"),
        (dict(meta_update=set_nested(["upper", "width"], 0.001)), "narrower"),
    ],
)
def test_bad_interval_files(tmp_path, saved, kwargs, message):
    path = rewrite(saved["IntervalIProMP"], tmp_path / "bad.npz", **kwargs)
    for loader in (IntervalIProMP.load, load_model):
        with pytest.raises(ValueError, match=message):
            loader(path)


def test_wrong_class_loader(saved):
    with pytest.raises(ValueError, match="IntervalIProMP"):
        IProMP.load(saved["IntervalIProMP"])
    with pytest.raises(ValueError, match="IProMP"):
        IntervalIProMP.load(saved["IProMP"])


def test_corrupted_truncated_and_foreign_files(tmp_path, saved):
    data = saved["IProMP"].read_bytes()
    cases = {
        "truncated.npz": data[: len(data) // 2],
        "garbage.npz": b"this is not a model file at all",
        "empty.npz": b"",
        "flipped.npz": data[:200] + bytes(b ^ 0xFF for b in data[200:400]) + data[400:],
    }
    for name, content in cases.items():
        path = tmp_path / name
        path.write_bytes(content)
        with pytest.raises(ModelFileError, match=str(path)):
            load_model(path)
    npy = tmp_path / "array.npy"
    np.save(npy, np.zeros(3))
    with pytest.raises(ModelFileError, match="npz"):
        load_model(npy)
    pickled = tmp_path / "pickled.npz"
    np.savez(pickled, metadata=np.array([{"a": 1}], dtype=object))
    with pytest.raises(ModelFileError):
        load_model(pickled)
    other_zip = tmp_path / "other.npz"
    with zipfile.ZipFile(other_zip, "w") as archive:
        archive.writestr("readme.txt", "hello")
    with pytest.raises(ModelFileError):
        load_model(other_zip)
    with pytest.raises(FileNotFoundError):
        load_model(tmp_path / "missing.npz")


def test_unfitted_model_cannot_be_saved(tmp_path):
    for model in (IProMP(), IntervalIProMP()):
        with pytest.raises(ValueError, match="not fitted"):
            model.save(tmp_path / "x.npz")
