"""The contact at each edge of the array, read from the image's near field."""
import numpy as np
import pytest

from us_perception.contact import ContactExtent, ContactSettings, contact_extent, coupled_columns, image_contact
from us_perception.synthetic_bmode import StreamSpec, bmode_stream


@pytest.fixture(scope="module")
def frame() -> np.ndarray:
    return next(bmode_stream(1, StreamSpec(height=128, width=100, seed=3, contact_loss_period=0)))


def test_full_contact_has_no_uncoupled_edge(frame: np.ndarray) -> None:
    assert coupled_columns(frame).all()
    assert image_contact(frame) == ContactExtent(0.0, 0.0)


@pytest.mark.parametrize("left, right", [(20, 0), (0, 35), (10, 30)])
def test_lifted_edges_are_measured_from_each_side(frame: np.ndarray, left: int, right: int) -> None:
    lifted = frame.copy()
    lifted[:, :left] = 0
    lifted[:, lifted.shape[1] - right:] = 0
    contact = image_contact(lifted)
    assert contact.uncoupled_left == pytest.approx(left / 100)
    assert contact.uncoupled_right == pytest.approx(right / 100)
    assert np.sign(contact.imbalance) == np.sign(left - right)


def test_a_gap_inside_the_array_and_a_dark_deep_region_do_not_count(frame: np.ndarray) -> None:
    image = frame.copy()
    image[:, 40:55] = 0  # a gel gap in the middle
    image[40:, :] = 0  # anechoic anatomy below the near field (a seroma, the chest wall)
    assert image_contact(image) == ContactExtent(0.0, 0.0)
    assert not coupled_columns(image)[40:55].any()


def test_no_contact_at_all_and_float_images(frame: np.ndarray) -> None:
    assert image_contact(np.zeros((64, 32))) == ContactExtent(1.0, 1.0)
    scaled = frame.astype(np.float32) / 255.0
    scaled[:, :25] = 0.0
    assert image_contact(scaled).uncoupled_left == pytest.approx(0.25)


def test_per_column_coupling_and_bad_input() -> None:
    assert contact_extent(np.array([0.0, 0.2, 0.9, 1.0, 0.4])) == ContactExtent(0.4, 0.2)
    with pytest.raises(ValueError, match="2-D"):
        coupled_columns(np.zeros(5))
    with pytest.raises(ValueError, match="NaN"):
        coupled_columns(np.full((4, 4), np.nan))
    with pytest.raises(ValueError, match="no columns"):
        contact_extent(np.zeros(0))
    with pytest.raises(ValueError, match="invalid"):
        ContactSettings(near_field=(0.5, 0.2))
