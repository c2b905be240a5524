"""ROS 1 ``.bag`` and ROS 2 (``.db3`` / ``.mcap``) recordings through ``rosbags`` (no ROS install).

Read: ``sensor_msgs/Image`` depth (``16UC1`` mm, ``mono16`` mm, ``32FC1`` m, either byte
order, any row padding), ``sensor_msgs/CameraInfo``, ``sensor_msgs/JointState``,
``tf2_msgs/TFMessage`` on ``/tf_static`` and ``/tf``. Header stamps are the capture times
(not the bag's receive times). Write: the same messages, for :func:`~hrica.replay.record_sim`.

``rosbags`` is an optional dependency: ``pip install hrica[ros]``.
"""

from __future__ import annotations

import itertools
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any, Literal, overload

import numpy as np
import pinocchio as pin

from .recording import (
    DEPTH_ENCODINGS,
    BagError,
    CameraInfo,
    DepthImage,
    JointStates,
    Recording,
    Transform,
)

__all__ = ["BAG_FORMATS", "BagFrames", "read_bag", "write_bag"]

#: Formats :func:`write_bag` writes.
BAG_FORMATS = ("ros1", "ros2", "ros2-mcap")

_TF_MSG = "geometry_msgs/TransformStamped[] transforms\n"
_TYPES = {
    "image": "sensor_msgs/msg/Image",
    "info": "sensor_msgs/msg/CameraInfo",
    "joints": "sensor_msgs/msg/JointState",
    "tf": "tf2_msgs/msg/TFMessage",
}


def _rosbags() -> Any:
    try:
        import rosbags  # noqa: F401
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise BagError("reading ROS bags needs rosbags: pip install 'hrica[ros]'") from exc
    from rosbags import typesys

    return typesys


def _typestore(ros1: bool) -> Any:
    typesys = _rosbags()
    store = typesys.get_typestore(
        typesys.Stores.ROS1_NOETIC if ros1 else typesys.Stores.ROS2_HUMBLE
    )
    if _TYPES["tf"] not in store.types:  # the Noetic store lacks tf2_msgs
        store.register(typesys.get_types_from_msg(_TF_MSG, _TYPES["tf"]))
    return store


def _ns(stamp: Any) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def _field(msg: Any, *names: str) -> Any:
    for n in names:
        if hasattr(msg, n):
            return getattr(msg, n)
    raise BagError(f"{type(msg).__name__} has none of the fields {names}")


def decode_depth(msg: Any, topic: str) -> DepthImage:
    """A ``sensor_msgs/Image`` as a :class:`DepthImage` (a copy of its pixels).

    Raises:
        BagError: an encoding other than 16UC1 / mono16 / 32FC1, or too few bytes.
    """
    enc = str(msg.encoding)
    if enc not in DEPTH_ENCODINGS:
        raise BagError(
            f"{topic}: image encoding {enc!r} is not depth; valid: {', '.join(DEPTH_ENCODINGS)} "
            "(16UC1/mono16 in mm, 32FC1 in m)"
        )
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    kind = "u2" if enc != "32FC1" else "f4"
    dtype = np.dtype(("<" if not msg.is_bigendian else ">") + kind)
    data = np.asarray(msg.data, dtype=np.uint8)
    if step < w * dtype.itemsize or data.size < step * h:
        raise BagError(
            f"{topic}: image of {w}×{h} {enc} needs step ≥ {w * dtype.itemsize} and "
            f"{step * h} bytes, got step {step} and {data.size} bytes"
        )
    rows = data[: step * h].reshape(h, step)[:, : w * dtype.itemsize]
    depth = np.ascontiguousarray(rows).view(dtype).reshape(h, w)
    depth = depth.astype(dtype.newbyteorder("="))
    return DepthImage(_ns(msg.header.stamp), depth, enc, str(msg.header.frame_id))


def _camera_info(msg: Any) -> CameraInfo:
    k = np.asarray(_field(msg, "k", "K"), dtype=float)
    d = tuple(float(x) for x in np.asarray(_field(msg, "d", "D"), dtype=float))
    if int(msg.binning_x) > 1 or int(msg.binning_y) > 1:
        raise BagError(
            f"CameraInfo with binning {msg.binning_x}×{msg.binning_y} is not supported; "
            "record the full-resolution camera info"
        )
    return CameraInfo(
        int(msg.width), int(msg.height), float(k[0]), float(k[4]), float(k[2]), float(k[5]),
        str(msg.distortion_model), d, str(msg.header.frame_id),
    )  # fmt: skip


def _se3(tr: Any) -> pin.SE3:
    t, r = tr.translation, tr.rotation
    q = pin.Quaternion(float(r.w), float(r.x), float(r.y), float(r.z))
    if not 0.5 < q.norm() < 1.5:
        raise BagError(f"transform with a non-unit quaternion (norm {q.norm():.3g})")
    q.normalize()
    return pin.SE3(q.matrix(), np.array([float(t.x), float(t.y), float(t.z)]))


class BagFrames(Sequence[DepthImage]):
    """The depth images of one topic of a bag, read one at a time (a bag may hold gigabytes).

    Iterating reads the bag once in recording order; indexing reads up to the image.
    """

    def __init__(self, path: Path, topic: str, count: int) -> None:
        self.path, self.topic, self.count = path, topic, int(count)

    def __len__(self) -> int:
        return self.count

    def __iter__(self) -> Iterator[DepthImage]:
        from rosbags.highlevel import AnyReader

        with AnyReader([self.path], default_typestore=_typestore(self.path.suffix == ".bag")) as r:
            conns = [c for c in r.connections if c.topic == self.topic]
            for conn, _, raw in r.messages(connections=conns):
                yield decode_depth(r.deserialize(raw, conn.msgtype), self.topic)

    @overload
    def __getitem__(self, i: int) -> DepthImage: ...
    @overload
    def __getitem__(self, i: slice) -> list[DepthImage]: ...
    def __getitem__(self, i: int | slice) -> DepthImage | list[DepthImage]:
        if isinstance(i, slice):
            return [self[k] for k in range(*i.indices(self.count))]
        k = i + self.count if i < 0 else i
        if not 0 <= k < self.count:
            raise IndexError(f"frame {i} of {self.count}")
        return next(itertools.islice(iter(self), k, None))


def read_bag(
    path: str | Path,
    depth_topic: str,
    *,
    camera_info_topic: str | None = None,
    joint_topic: str = "/joint_states",
) -> Recording:
    """Read a depth replay's topics from a ROS 1 or ROS 2 bag.

    Args:
        path: A ``.bag`` file or a ROS 2 bag folder.
        depth_topic: The ``sensor_msgs/Image`` depth topic.
        camera_info_topic: Its ``CameraInfo`` (default: ``camera_info`` next to the depth
            topic, e.g. ``/camera/depth/camera_info`` for ``/camera/depth/image_raw``).
        joint_topic: The ``sensor_msgs/JointState`` topic.

    Raises:
        BagError: an unreadable bag, a missing topic or one of the wrong type (the message
            lists the bag's topics), an unknown encoding, joint states whose names change.
    """
    typesys = _rosbags()
    from rosbags.highlevel import AnyReader

    p = Path(path)
    if not p.exists():
        raise BagError(f"{p}: no such bag")
    if camera_info_topic is None:
        camera_info_topic = depth_topic.rsplit("/", 1)[0] + "/camera_info"
    try:
        reader = AnyReader([p], default_typestore=_typestore(p.suffix == ".bag"))
        reader.open()
    except Exception as exc:  # rosbags raises its own errors, not a common base
        raise BagError(f"{p}: not a readable ROS bag ({exc})") from exc
    try:
        topics = {c.topic: c.msgtype for c in reader.connections}
        listing = ", ".join(f"{t} [{m}]" for t, m in sorted(topics.items())) or "none"
        wanted = {depth_topic: "image", camera_info_topic: "info", joint_topic: "joints"}
        for topic, kind in wanted.items():
            if topic not in topics:
                raise BagError(f"{p}: topic {topic!r} is not in the bag; topics: {listing}")
            if topics[topic] != _TYPES[kind]:
                raise BagError(f"{p}: {topic} is {topics[topic]}, expected {_TYPES[kind]}")
        tf_topics = {t for t in ("/tf", "/tf_static") if topics.get(t) == _TYPES["tf"]}
        count = sum(c.msgcount for c in reader.connections if c.topic == depth_topic)
        conns = [c for c in reader.connections
                 if c.topic in {camera_info_topic, joint_topic} | tf_topics]  # fmt: skip
        info: CameraInfo | None = None
        stamps: list[int] = []
        positions: list[np.ndarray] = []
        names: tuple[str, ...] | None = None
        transforms: list[Transform] = []
        for conn, _, raw in reader.messages(connections=conns):
            msg = reader.deserialize(raw, conn.msgtype)
            if conn.topic == camera_info_topic:
                info = info or _camera_info(msg)
            elif conn.topic == joint_topic:
                n = tuple(str(x) for x in msg.name)
                if names is None:
                    names = n
                elif n != names:
                    raise BagError(
                        f"{joint_topic}: joint names change from {list(names)} to {list(n)} "
                        f"at message {len(stamps)}; record one JointState publisher per topic"
                    )
                pos = np.asarray(msg.position, dtype=float)
                if pos.shape != (len(n),):
                    raise BagError(
                        f"{joint_topic}: message {len(stamps)} has {len(n)} names and "
                        f"{pos.size} positions"
                    )
                stamps.append(_ns(msg.header.stamp))
                positions.append(pos)
            else:
                for ts in msg.transforms:
                    transforms.append(Transform(
                        _ns(ts.header.stamp), str(ts.header.frame_id).lstrip("/"),
                        str(ts.child_frame_id).lstrip("/"), _se3(ts.transform),
                        conn.topic == "/tf_static",
                    ))  # fmt: skip
    finally:
        reader.close()
    del typesys
    if not count:
        raise BagError(f"{p}: no message on {depth_topic}")
    frames = BagFrames(p, depth_topic, count)
    frames[0]  # an unknown encoding fails here, not in the middle of a replay
    if info is None:
        raise BagError(f"{p}: no message on {camera_info_topic}")
    if names is None:
        raise BagError(f"{p}: no message on {joint_topic}")
    joints = JointStates(np.array(stamps, dtype=np.int64), names, np.array(positions))
    return Recording(frames, info, joints, transforms, str(p))


# ------------------------------------------------------------------------------ writing
def _time(store: Any, ns: int) -> Any:
    return store.types["builtin_interfaces/msg/Time"](
        sec=int(ns // 1_000_000_000), nanosec=int(ns % 1_000_000_000)
    )


def _header(store: Any, ns: int, frame: str, ros1: bool) -> Any:
    kw = {"seq": 0} if ros1 else {}
    return store.types["std_msgs/msg/Header"](stamp=_time(store, ns), frame_id=frame, **kw)


def _image(store: Any, img: DepthImage, ros1: bool) -> Any:
    d = np.ascontiguousarray(img.depth).astype(img.depth.dtype.newbyteorder("<"))
    h, w = d.shape
    return store.types[_TYPES["image"]](
        header=_header(store, img.stamp_ns, img.frame_id, ros1), height=h, width=w,
        encoding=img.encoding, is_bigendian=0, step=w * d.itemsize,
        data=np.frombuffer(d.tobytes(), dtype=np.uint8),
    )  # fmt: skip


def _info(store: Any, cam: CameraInfo, ns: int, ros1: bool) -> Any:
    t = store.types
    k = np.array([cam.fx, 0, cam.cx, 0, cam.fy, cam.cy, 0, 0, 1], dtype=float)
    p = np.array([cam.fx, 0, cam.cx, 0, 0, cam.fy, cam.cy, 0, 0, 0, 1, 0], dtype=float)
    arrays = {
        "d": np.array(cam.distortion or (0.0,) * 5, dtype=float), "k": k,
        "r": np.eye(3).reshape(-1), "p": p,
    }  # fmt: skip
    if ros1:
        arrays = {key.upper(): v for key, v in arrays.items()}
    roi = t["sensor_msgs/msg/RegionOfInterest"](
        x_offset=0, y_offset=0, height=0, width=0, do_rectify=False
    )
    return t[_TYPES["info"]](
        header=_header(store, ns, cam.frame_id, ros1), height=cam.height, width=cam.width,
        distortion_model=cam.distortion_model, binning_x=0, binning_y=0, roi=roi, **arrays,
    )  # fmt: skip


def _joint_state(store: Any, js: JointStates, i: int, ros1: bool) -> Any:
    return store.types[_TYPES["joints"]](
        header=_header(store, int(js.stamps_ns[i]), "", ros1), name=list(js.names),
        position=np.asarray(js.positions[i], dtype=float), velocity=np.zeros(0),
        effort=np.zeros(0),
    )  # fmt: skip


def _tf(store: Any, transforms: list[Transform], ros1: bool) -> Any:
    t = store.types
    out = []
    for tr in transforms:
        q = pin.Quaternion(tr.pose.rotation)
        x = tr.pose.translation
        out.append(t["geometry_msgs/msg/TransformStamped"](
            header=_header(store, tr.stamp_ns, tr.parent, ros1), child_frame_id=tr.child,
            transform=t["geometry_msgs/msg/Transform"](
                translation=t["geometry_msgs/msg/Vector3"](x=x[0], y=x[1], z=x[2]),
                rotation=t["geometry_msgs/msg/Quaternion"](x=q.x, y=q.y, z=q.z, w=q.w),
            ),
        ))  # fmt: skip
    return t[_TYPES["tf"]](transforms=out)


def write_bag(
    path: str | Path,
    recording: Recording,
    *,
    format: Literal["ros1", "ros2", "ros2-mcap"] = "ros2",
    depth_topic: str = "/camera/depth/image_raw",
    camera_info_topic: str = "/camera/depth/camera_info",
    joint_topic: str = "/joint_states",
) -> Path:
    """Write ``recording`` as a bag: ``ros1`` (a ``.bag`` file), ``ros2`` (a folder with a
    ``.db3``) or ``ros2-mcap``. Messages are written in time order, stamped with their
    header stamps; the camera info goes with every frame, static transforms first.

    Raises:
        BagError: an unknown format or an existing target.
    """
    if format not in BAG_FORMATS:
        raise BagError(f"unknown bag format {format!r}; valid: {', '.join(BAG_FORMATS)}")
    _rosbags()
    ros1 = format == "ros1"
    p = Path(path)
    if ros1 and p.suffix != ".bag":
        raise BagError(f"a ROS 1 bag is a .bag file, got {p}")
    if p.exists():
        raise BagError(f"{p} exists; the bag writer does not overwrite")
    store = _typestore(ros1)
    if ros1:
        from rosbags.rosbag1 import Writer as Writer1

        writer: Any = Writer1(p)
    else:
        from rosbags.rosbag2 import StoragePlugin
        from rosbags.rosbag2 import Writer as Writer2

        plugin = StoragePlugin.MCAP if format == "ros2-mcap" else StoragePlugin.SQLITE3
        writer = Writer2(p, version=9, storage_plugin=plugin)
    serialize = store.serialize_ros1 if ros1 else store.serialize_cdr
    static = [t for t in recording.transforms if t.static]
    dynamic = [t for t in recording.transforms if not t.static]
    events: list[tuple[int, int, str, Any]] = []  # (time, order, topic, message)
    for img in recording.frames:
        events.append((img.stamp_ns, 1, camera_info_topic,
                       _info(store, recording.camera, img.stamp_ns, ros1)))  # fmt: skip
        events.append((img.stamp_ns, 2, depth_topic, _image(store, img, ros1)))
    for i in range(len(recording.joints.stamps_ns)):
        events.append((int(recording.joints.stamps_ns[i]), 0, joint_topic,
                       _joint_state(store, recording.joints, i, ros1)))  # fmt: skip
    for tr in dynamic:
        events.append((tr.stamp_ns, 0, "/tf", _tf(store, [tr], ros1)))
    t_first = min(e[0] for e in events) if events else 0
    if static:
        events.append((t_first, -1, "/tf_static", _tf(store, static, ros1)))
    events.sort(key=lambda e: (e[0], e[1]))
    types = {depth_topic: "image", camera_info_topic: "info", joint_topic: "joints",
             "/tf": "tf", "/tf_static": "tf"}  # fmt: skip
    with writer:
        conns: dict[str, Any] = {}
        for _, _, topic, _msg in events:
            if topic not in conns:
                extra = {"latching": 1} if ros1 and topic == "/tf_static" else {}
                conns[topic] = writer.add_connection(topic, _TYPES[types[topic]],
                                                     typestore=store, **extra)  # fmt: skip
        for t, _, topic, msg in events:
            writer.write(conns[topic], t, serialize(msg, _TYPES[types[topic]]))
    return p
