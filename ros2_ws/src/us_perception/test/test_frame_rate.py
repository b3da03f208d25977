"""FrameRateCap: which frames a capped node processes."""
import pytest

from us_perception.frame_rate import FrameRateCap


def stamps(rate_hz: float, n: int, start: float = 0.0) -> list[float]:
    """Stamps rounded to the nanosecond, as a header carries them."""
    return [round((start + k / rate_hz) * 1e9) * 1e-9 for k in range(n)]


def test_a_30_hz_stream_capped_at_10_hz_takes_every_third_frame():
    cap = FrameRateCap(10.0)
    taken = [k for k, t in enumerate(stamps(30.0, 31, start=1000.0)) if cap.take(t)]
    assert taken == list(range(0, 31, 3))


def test_no_cap_takes_every_frame_and_a_slower_stream_than_the_cap_too():
    assert all(FrameRateCap(0.0).take(t) for t in stamps(30.0, 10))
    cap = FrameRateCap(10.0)
    assert all(cap.take(t) for t in stamps(8.0, 10))


def test_a_stamp_that_goes_back_starts_afresh():
    cap = FrameRateCap(10.0)
    assert cap.take(5.0) and not cap.take(5.05)
    assert cap.take(0.0)  # the clock went back (a reset, a bag starting over)
    assert not cap.take(0.05) and cap.take(0.1)


def test_changing_the_cap_applies_from_the_next_frame():
    cap = FrameRateCap(10.0)
    assert cap.take(0.0) and not cap.take(0.04)
    cap.max_rate_hz = 20.0
    assert cap.take(0.05)


@pytest.mark.parametrize("rate", [-1.0, float("nan"), float("inf")])
def test_a_bad_rate_is_refused(rate):
    with pytest.raises(ValueError, match="max_rate_hz"):
        FrameRateCap(rate)
