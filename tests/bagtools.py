"""Writing ROS 1 and ROS 2 bags with rosbags for the tests (tests/test_rosbag.py, tests/fuzz).

``Bag`` collects messages (topic, type, bag time, message object) and ``write`` puts them in
a ROS 1 ``.bag`` (``ros=1``), a ROS 2 sqlite3 directory (``ros=2``) or a ROS 2 MCAP
directory (``ros='mcap'``), in bag-time order. The builders make the message objects of
the types a touch bag has: JointState, WrenchStamped, Header, Time, PointStamped, Bool,
String. Times are seconds from ``T0_NS`` (an epoch time, like a real bag).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

T0_NS = 1_700_000_000_000_000_000


def ns(t: float) -> int:
    return T0_NS + round(t * 1e9)


@dataclass
class Bag:
    ros: int | str = 2
    msgs: list[tuple[str, str, int, object, str | None]] = field(default_factory=list)

    def __post_init__(self) -> None:
        from rosbags.typesys import Stores, get_typestore

        self.ts = get_typestore(Stores.ROS1_NOETIC if self.ros == 1 else Stores.ROS2_HUMBLE)
        self.T = self.ts.types

    # -- builders ---------------------------------------------------------------------------
    def time(self, stamp: float | None):
        """A builtin_interfaces/Time (``None``: zero, i.e. not set)."""
        v = 0 if stamp is None else ns(stamp)
        return self.T["builtin_interfaces/msg/Time"](sec=v // 10**9, nanosec=v % 10**9)

    def header(self, stamp: float | None, frame: str = ""):
        H = self.T["std_msgs/msg/Header"]
        if self.ros == 1:
            return H(seq=0, stamp=self.time(stamp), frame_id=frame)
        return H(stamp=self.time(stamp), frame_id=frame)

    def joint_state(self, stamp: float | None, names, positions, velocity=(), frame=""):
        JS = self.T["sensor_msgs/msg/JointState"]
        return JS(header=self.header(stamp, frame), name=list(names),
                  position=np.asarray(positions, dtype=float),
                  velocity=np.asarray(velocity, dtype=float), effort=np.zeros(0))

    def wrench(self, stamp: float | None, force, frame=""):
        V = self.T["geometry_msgs/msg/Vector3"]
        f = [float(v) for v in force]
        return self.T["geometry_msgs/msg/WrenchStamped"](
            header=self.header(stamp, frame), wrench=self.T["geometry_msgs/msg/Wrench"](
                force=V(x=f[0], y=f[1], z=f[2]), torque=V(x=0.0, y=0.0, z=0.0)))

    def trigger(self, kind: str, stamp: float | None):
        """A trigger message: 'Header', 'Time', 'PointStamped' or 'Bool' (no stamp)."""
        if kind == "Header":
            return self.header(stamp)
        if kind == "Time":
            return self.time(stamp)
        if kind == "PointStamped":
            P = self.T["geometry_msgs/msg/Point"]
            return self.T["geometry_msgs/msg/PointStamped"](header=self.header(stamp),
                                                           point=P(x=0.0, y=0.0, z=0.0))
        return self.T["std_msgs/msg/Bool"](data=True)

    def string(self, data: str):
        return self.T["std_msgs/msg/String"](data=data)

    # -- adding and writing -----------------------------------------------------------------
    def add(self, topic: str, bag_t: float, msg, callerid: str | None = None) -> None:
        self.msgs.append((topic, msg.__msgtype__, ns(bag_t), msg, callerid))

    def write(self, path: Path) -> Path:
        from rosbags.rosbag1 import Writer as Writer1
        from rosbags.rosbag2 import Writer as Writer2
        from rosbags.rosbag2.enums import StoragePlugin

        if self.ros == 1:
            writer = Writer1(path)
        else:
            plugin = StoragePlugin.MCAP if self.ros == "mcap" else StoragePlugin.SQLITE3
            writer = Writer2(path, version=9, storage_plugin=plugin)
        ser = self.ts.serialize_ros1 if self.ros == 1 else self.ts.serialize_cdr
        with writer as w:
            conns: dict[tuple, object] = {}
            for topic, typ, _, _, caller in self.msgs:
                key = (topic, typ, caller if self.ros == 1 else None)
                if key not in conns:
                    extra = {"callerid": caller} if self.ros == 1 and caller else {}
                    conns[key] = w.add_connection(topic, typ, typestore=self.ts, **extra)
            for topic, typ, t_ns, msg, caller in sorted(self.msgs, key=lambda r: r[2]):
                key = (topic, typ, caller if self.ros == 1 else None)
                w.write(conns[key], t_ns, ser(msg, typ))
        return path


def bag_path(tmp: Path, ros: int | str, name: str = "b") -> Path:
    return tmp / (f"{name}.bag" if ros == 1 else f"{name}_{ros}")
