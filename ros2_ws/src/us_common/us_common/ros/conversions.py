"""Message <-> numpy conversions shared by the nodes: images, labelled arrays, stamps, poses, wrenches.

Images: ``mono8`` / ``8UC1`` <-> uint8 (H, W) and ``32FC1`` <-> float32 (H, W), rows first (for
ultrasound: row 0 at the probe face). A bad message raises ValueError saying what is wrong, so
a node can drop it with a logged error.
"""
from __future__ import annotations

import array
from collections.abc import Sequence

import numpy as np
from geometry_msgs.msg import Pose as PoseMsg
from geometry_msgs.msg import Wrench
from sensor_msgs.msg import Image
from std_msgs.msg import Float32MultiArray, Header, MultiArrayDimension, MultiArrayLayout

from us_common.geometry import Pose

IMAGE_ENCODINGS = ("mono8", "8UC1", "32FC1")


def image_from_msg(msg: Image, encodings: Sequence[str] = IMAGE_ENCODINGS) -> np.ndarray:
    """(H, W) array of an Image: uint8 for mono8 / 8UC1, float32 (native byte order) for 32FC1.

    Args:
        msg: the image; rows may be padded (``step`` > width x pixel size).
        encodings: the encodings the caller accepts (a subset of `IMAGE_ENCODINGS`).

    Raises:
        ValueError: an encoding outside ``encodings``, an empty image, a ``step`` or data size
            that does not fit, or NaN / inf in a 32FC1 image.
    """
    if msg.encoding not in encodings:
        raise ValueError(f"encoding '{msg.encoding}' not supported (expected {', '.join(encodings)})")
    if msg.encoding == "32FC1":
        dtype, size = np.dtype(">f4" if msg.is_bigendian else "<f4"), 4
    else:
        dtype, size = np.dtype(np.uint8), 1
    if msg.height == 0 or msg.width == 0:
        raise ValueError(f"empty image ({msg.width} x {msg.height})")
    if msg.step < msg.width * size or msg.step % size:
        raise ValueError(f"step {msg.step} does not fit width {msg.width} for {msg.encoding}")
    if len(msg.data) != msg.step * msg.height:
        raise ValueError(f"data holds {len(msg.data)} bytes, expected step x height = {msg.step} x {msg.height}")
    rows = np.frombuffer(msg.data, dtype=dtype).reshape(msg.height, msg.step // size)
    image = rows[:, : msg.width]
    if size == 4 and not np.all(np.isfinite(image)):
        raise ValueError("32FC1 image contains NaN or infinite values")
    return image.astype(dtype.newbyteorder("="), copy=False)


def fill_image(msg: Image, image: np.ndarray) -> Image:
    """Write a (H, W) array into ``msg``: uint8 / bool as mono8 (bool as 0 / 255), floats as 32FC1.

    Args:
        msg: the sensor_msgs/Image to fill (its header is kept).
        image: the 2-D uint8, bool or floating-point array.

    Returns:
        ``msg``.

    Raises:
        ValueError: not a 2-D uint8, bool or floating-point array.
    """
    arr = np.asarray(image)
    if arr.ndim != 2:
        raise ValueError(f"an image message needs a 2-D array, got shape {arr.shape}")
    if arr.dtype == bool:
        arr = arr.astype(np.uint8) * 255
    if arr.dtype == np.uint8:
        msg.encoding, pixel = "mono8", arr
    elif np.issubdtype(arr.dtype, np.floating):
        msg.encoding, pixel = "32FC1", arr.astype("<f4", copy=False)
    else:
        raise ValueError(f"an image message needs uint8, bool or float pixels, got {arr.dtype}")
    msg.height, msg.width = arr.shape
    msg.is_bigendian = 0
    msg.step = pixel.itemsize * arr.shape[1]
    msg.data = array.array("B", np.ascontiguousarray(pixel).tobytes())
    return msg


def image_msg(image: np.ndarray, header: Header | None = None) -> Image:
    """A new Image of a (H, W) array (see `fill_image`) with ``header``.

    Args:
        image: the 2-D uint8, bool or floating-point array.
        header: the header (default an empty one).

    Returns:
        The sensor_msgs/Image.
    """
    return fill_image(Image(header=header if header is not None else Header()), image)


IMAGE_STAMP_LABEL = "image_stamp_ns="


def labelled_array(labels: Sequence[str], values: Sequence[float], image_stamp_ns: int | None = None
                   ) -> Float32MultiArray:
    """Float32MultiArray of ``values`` with one dimension labelled ``"a,b,c"`` (the values' names).

    Args:
        labels: the values' names.
        values: the values.
        image_stamp_ns: the stamp (ns) of the image the values were made of: a second dimension of
            size 1 labelled ``IMAGE_STAMP_LABEL`` + the stamp (readers by label look at the first
            dimension only; `image_stamp_ns` reads it back).

    Returns:
        The std_msgs/Float32MultiArray.

    Raises:
        ValueError: ``labels`` and ``values`` differ in length.
    """
    if len(labels) != len(values):
        raise ValueError(f"{len(labels)} labels for {len(values)} values")
    dims = [MultiArrayDimension(label=",".join(labels), size=len(labels), stride=len(labels))]
    if image_stamp_ns is not None:
        dims.append(MultiArrayDimension(label=f"{IMAGE_STAMP_LABEL}{int(image_stamp_ns)}", size=1, stride=1))
    return Float32MultiArray(layout=MultiArrayLayout(dim=dims, data_offset=0), data=[float(v) for v in values])


def image_stamp_ns(msg: Float32MultiArray) -> int | None:
    """The image stamp (ns) a `labelled_array` names, or None (none named, or not a number)."""
    for dim in msg.layout.dim[1:]:
        if dim.label.startswith(IMAGE_STAMP_LABEL):
            try:
                return int(dim.label[len(IMAGE_STAMP_LABEL):])
            except ValueError:
                return None
    return None


def set_stamp(header: Header, ns: int) -> None:
    """Set a header's stamp to ``ns`` nanoseconds.

    Args:
        header: the std_msgs/Header to change.
        ns: the time (ns).
    """
    header.stamp.sec, header.stamp.nanosec = ns // 1_000_000_000, ns % 1_000_000_000


def ns_to_s(ns: int) -> float:
    """``ns`` nanoseconds in seconds, as ``sec + nanosec * 1e-9`` of a stamp gives them.

    Unlike ``ns * 1e-9`` the rounding is translation-exact: two times the same whole number of
    seconds apart within one binade of float64 keep the same fractional part, so a run started at
    another whole second of its clock computes the same differences to the bit.
    """
    return float(ns // 1_000_000_000) + (ns % 1_000_000_000) * 1e-9


def stamp_ns(header: Header) -> int:
    """A header's stamp in nanoseconds."""
    return header.stamp.sec * 1_000_000_000 + header.stamp.nanosec


def stamp_key(header: Header) -> tuple[int, int]:
    """(sec, nanosec) of a header's stamp: sortable, exact."""
    return header.stamp.sec, header.stamp.nanosec


def fill_pose(msg: PoseMsg, pose: Pose, quaternion: Sequence[float] | None = None) -> PoseMsg:
    """Write a `Pose` into a geometry_msgs/Pose.

    Args:
        msg: the geometry_msgs/Pose to fill.
        pose: the pose (m).
        quaternion: ``pose.quaternion()`` when the caller has it already (x, y, z, w).

    Returns:
        ``msg``.
    """
    msg.position.x, msg.position.y, msg.position.z = (float(v) for v in pose.position)
    o = msg.orientation
    o.x, o.y, o.z, o.w = (float(v) for v in (pose.quaternion() if quaternion is None else quaternion))
    return msg


def pose_from_msg(msg: PoseMsg) -> Pose:
    """The `Pose` of a geometry_msgs/Pose (ValueError for non-finite values or a zero quaternion)."""
    p, q = msg.position, msg.orientation
    return Pose.from_quaternion((p.x, p.y, p.z), (q.x, q.y, q.z, q.w))


def wrench_to_array(msg: Wrench) -> np.ndarray:
    """[Fx, Fy, Fz, Mx, My, Mz] (6,) of a geometry_msgs/Wrench."""
    f, t = msg.force, msg.torque
    return np.array([f.x, f.y, f.z, t.x, t.y, t.z], dtype=float)


def fill_wrench(msg: Wrench, values: Sequence[float]) -> Wrench:
    """Write [Fx, Fy, Fz, Mx, My, Mz] into a geometry_msgs/Wrench.

    Args:
        msg: the geometry_msgs/Wrench to fill.
        values: [Fx, Fy, Fz, Mx, My, Mz] (N, N m).

    Returns:
        ``msg``.
    """
    f, t = msg.force, msg.torque
    f.x, f.y, f.z, t.x, t.y, t.z = (float(v) for v in values)
    return msg
