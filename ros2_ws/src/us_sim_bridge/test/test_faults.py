"""The fault relay's fault models (ROS-free): drops, delays, garbage, F/T noise and bias."""
from __future__ import annotations

import numpy as np
import pytest

from us_sim_bridge.faults import ChannelFaults, FaultChannel


def test_no_faults_pass_every_item_at_once_unchanged():
    channel = FaultChannel()
    assert not channel.faults.active
    assert [channel.push(k, 0.0) for k in range(5)] == [[0], [1], [2], [3], [4]]
    wrench = np.arange(6.0)
    np.testing.assert_array_equal(channel.wrench(wrench), wrench)
    np.testing.assert_array_equal(channel.array(np.ones(4)), np.ones(4))
    pixels = np.arange(10, dtype=np.uint8)
    assert channel.image(pixels) is pixels


@pytest.mark.parametrize("fraction", [0.1, 0.5, 0.9])
def test_drops_take_their_share_and_repeat_with_the_seed(fraction):
    def kept(seed: int) -> list[int]:
        channel = FaultChannel(ChannelFaults(drop_fraction=fraction), seed=seed)
        return [k for k in range(4000) for _ in channel.push(k, 0.0)]

    first = kept(3)
    assert abs(1 - len(first) / 4000 - fraction) < 0.03
    assert kept(3) == first and kept(4) != first
    assert FaultChannel(ChannelFaults(drop_fraction=1.0)).push("x", 0.0) == []


def test_a_delay_holds_each_item_its_time_and_keeps_the_order():
    channel = FaultChannel(ChannelFaults(delay_s=0.5))
    assert channel.push("a", 0.0) == [] and channel.push("b", 0.1) == []
    assert channel.held == 2 and channel.due(0.49) == []
    assert channel.due(0.5) == ["a"]
    assert channel.push("c", 0.7) == ["b"]  # b was due at 0.6
    channel.configure(ChannelFaults())  # off: new items go at once, held ones keep their time
    assert channel.push("d", 0.8) == ["d"] and channel.due(1.2) == ["c"]
    assert (channel.received, channel.passed, channel.dropped) == (4, 4, 0)


def test_garbage_makes_nan_arrays_random_masks_and_nan_wrenches():
    channel = FaultChannel(ChannelFaults(garbage=True), seed=1)
    assert np.isnan(channel.array(np.ones(4))).all()
    mask = channel.image(np.zeros(20000, np.uint8))
    assert set(np.unique(mask)) == {0, 255} and abs((mask == 255).mean() - 0.5) < 0.02
    assert np.isnan(channel.wrench(np.zeros(6))).all()


def test_ft_noise_has_its_rms_and_the_bias_its_offset_on_the_forces_only():
    channel = FaultChannel(ChannelFaults(noise_rms_n=0.8, bias_n=(0.0, 0.0, 3.0)), seed=2)
    readings = np.array([channel.wrench(np.array([0, 0, 5.0, 0.1, 0.2, 0.3])) for _ in range(20000)])
    np.testing.assert_allclose(readings[:, :3].mean(axis=0), [0, 0, 8.0], atol=0.03)
    np.testing.assert_allclose(readings[:, :3].std(axis=0), 0.8, rtol=0.03)
    np.testing.assert_array_equal(readings[:, 3:], np.tile([0.1, 0.2, 0.3], (20000, 1)))


@pytest.mark.parametrize("bad", [dict(drop_fraction=1.5), dict(delay_s=-0.1), dict(delay_s=3.0),
                                 dict(noise_rms_n=-1.0), dict(noise_rms_n=float("nan")), dict(bias_n=(0.0, 1.0)),
                                 dict(bias_n=(0.0, 0.0, float("inf")))])
def test_bad_faults_are_refused(bad):
    with pytest.raises(ValueError):
        ChannelFaults(**bad)
