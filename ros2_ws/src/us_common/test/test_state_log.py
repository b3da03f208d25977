"""The /sim/state_log message: rows in, the same rows out; damaged messages refused."""
import numpy as np
import pytest

from us_common.ros.state_log import COLUMNS, state_log_msg, state_log_rows


def test_rows_round_trip():
    rows = np.random.default_rng(0).normal(size=(8, len(COLUMNS)))
    np.testing.assert_array_equal(state_log_rows(state_log_msg(rows)), rows)
    assert state_log_rows(state_log_msg(np.zeros((0, len(COLUMNS))))).shape == (0, len(COLUMNS))


def test_damaged_messages_are_refused():
    with pytest.raises(ValueError, match="must be"):
        state_log_msg(np.zeros((3, 5)))
    msg = state_log_msg(np.ones((2, len(COLUMNS))))
    msg.data = list(msg.data)[:-1]
    with pytest.raises(ValueError, match="values for 2 samples"):
        state_log_rows(msg)
    msg = state_log_msg(np.ones((2, len(COLUMNS))))
    msg.layout.dim[1].label = "a,b"
    with pytest.raises(ValueError, match="not a state log"):
        state_log_rows(msg)
    msg = state_log_msg(np.full((1, len(COLUMNS)), np.nan))
    with pytest.raises(ValueError, match="not finite"):
        state_log_rows(msg)
