"""``/sim/state_log``: the sim's state samples in batches, for observers that need every one of them.

A scan client judges a trial on every state sample (the peak contact force, the path, when the probe
came to rest), but one subscription per 250 Hz topic costs an rclpy process more CPU than the
rest of its work. The sim therefore also publishes the samples in batches: one
std_msgs/Float64MultiArray (reliable, depth 100) before each image, before each /sim/paused and
at least every ``MAX_ROWS`` samples, holding the samples since the last batch.

Layout: ``dim[0]`` = ``samples`` (the row count), ``dim[1]`` labelled with `COLUMNS` (sim time s
of the sample's stamp, the probe position m and orientation quaternion x, y, z, w in ``world``,
the F/T reading of /ft/wrench before any relay: force N, torque N m in ``probe``); row-major data.
The controller and the navigator keep their own topics (/joint_states, /ft/wrench, /probe/pose):
this log is the sim's ground truth, not an input of the robot.
"""
from __future__ import annotations

import numpy as np
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64MultiArray, MultiArrayDimension, MultiArrayLayout

TOPIC = "/sim/state_log"
QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
COLUMNS = ("t_s", "x_m", "y_m", "z_m", "qx", "qy", "qz", "qw", "fx_n", "fy_n", "fz_n", "tx_nm", "ty_nm", "tz_nm")
MAX_ROWS = 32  # at 250 Hz a batch every 0.128 s of sim time at the latest (with no images)


def state_log_msg(rows: np.ndarray) -> Float64MultiArray:
    """The message of ``rows`` (n, len(COLUMNS)).

    Raises:
        ValueError: ``rows`` is not (n, len(COLUMNS)).
    """
    rows = np.asarray(rows, dtype=np.float64)
    if rows.ndim != 2 or rows.shape[1] != len(COLUMNS):
        raise ValueError(f"state log rows must be (n, {len(COLUMNS)}), got {rows.shape}")
    n, m = rows.shape
    layout = MultiArrayLayout(dim=[MultiArrayDimension(label="samples", size=n, stride=n * m),
                                   MultiArrayDimension(label=",".join(COLUMNS), size=m, stride=m)], data_offset=0)
    msg = Float64MultiArray(layout=layout)
    msg.data = rows.ravel().tolist()
    return msg


def state_log_rows(msg: Float64MultiArray) -> np.ndarray:
    """The rows (n, len(COLUMNS)) of a state log message.

    Raises:
        ValueError: the layout does not name `COLUMNS`, the data does not fill it, or a value is not finite.
    """
    dims = msg.layout.dim
    if len(dims) != 2 or dims[1].label != ",".join(COLUMNS):
        raise ValueError(f"not a state log: dimensions {[d.label for d in dims]}")
    data = np.asarray(msg.data, dtype=np.float64)
    if data.size != dims[0].size * len(COLUMNS):
        raise ValueError(f"{data.size} values for {dims[0].size} samples of {len(COLUMNS)}")
    if not np.all(np.isfinite(data)):
        raise ValueError("a state log value is not finite")
    return data.reshape(dims[0].size, len(COLUMNS))
