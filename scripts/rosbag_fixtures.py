"""Write the ROS 2 bag fixtures of terrastride-logs' tests with an independent writer.

The `rosbags` package (pure Python, PyPI's package `rosbags`) writes a rosbag2 bag in the
MCAP storage holding `sensor_msgs/msg/JointState` messages of a trotting quadruped (the
joints of terrastride's built-in quadruped map), and the same samples as a wide CSV with
integer-nanosecond times, so that a replay of the bag and of the CSV can be compared bit for
bit. Run through `scripts/rosbag_fixtures.sh`, which installs `rosbags` in a virtual
environment.

Usage: python rosbag_fixtures.py OUT_DIR
"""

import shutil
import sys
from pathlib import Path

import numpy as np
from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

LEGS = [("FL", 0.0), ("FR", 0.5), ("RL", 0.5), ("RR", 0.0)]
JOINTS = ["abd", "hip", "knee"]
RATE_HZ = 100
DURATION_S = 12
PERIOD_S = 0.5
START_NS = 1_700_000_000 * 10**9  # stamps in the epoch, as a robot's clock gives them


def main(out: Path) -> None:
    write(out, "trot_bag", compress=False, split=False)
    # The same samples with zstd-compressed chunks (rosbag2's default for MCAP), and split
    # over two files as `ros2 bag record --max-bag-duration` does.
    write(out, "trot_bag_zstd", compress=True, split=False)
    write(out, "trot_bag_split", compress=False, split=True)
    # The same samples with the body's speed as nav_msgs/msg/Odometry at half the rate and
    # each foot's force as geometry_msgs/msg/WrenchStamped, and the CSV of all (speed and
    # force rows between the joint rows, in time order).
    write(out, "trot_bag_sensors", compress=True, split=False, odom=True)
    # The same joint states with each foot's force as a JointState entry of its own
    # (`<leg>_foot`, the force in `effort`), as some robots publish their foot sensors.
    write(out, "trot_bag_feet", compress=True, split=False, feet_in_joint_states=True)


def odom_speed(t: float) -> float:
    """The body's forward speed at t, m/s: 0.25 surging ±0.05 twice a gait cycle."""
    return 0.25 + 0.05 * float(np.sin(4 * np.pi * t / PERIOD_S))


def write(out: Path, name: str, compress: bool, split: bool, first: int = 0, last: int | None = None, odom: bool = False, feet_in_joint_states: bool = False) -> None:
    rng = np.random.default_rng(17)
    ts = get_typestore(Stores.ROS2_HUMBLE)
    JointState = ts.types["sensor_msgs/msg/JointState"]
    Header = ts.types["std_msgs/msg/Header"]
    Time = ts.types["builtin_interfaces/msg/Time"]
    String = ts.types["std_msgs/msg/String"]
    Odometry = ts.types["nav_msgs/msg/Odometry"]
    PoseWithCovariance = ts.types["geometry_msgs/msg/PoseWithCovariance"]
    TwistWithCovariance = ts.types["geometry_msgs/msg/TwistWithCovariance"]
    Pose = ts.types["geometry_msgs/msg/Pose"]
    Twist = ts.types["geometry_msgs/msg/Twist"]
    Point = ts.types["geometry_msgs/msg/Point"]
    Quaternion = ts.types["geometry_msgs/msg/Quaternion"]
    Vector3 = ts.types["geometry_msgs/msg/Vector3"]
    WrenchStamped = ts.types["geometry_msgs/msg/WrenchStamped"]
    Wrench = ts.types["geometry_msgs/msg/Wrench"]
    names = [f"{leg}_{j}" for leg, _ in LEGS for j in JOINTS]
    if feet_in_joint_states:
        names += [f"{leg}_foot" for leg, _ in LEGS]
    bag = out / name
    shutil.rmtree(bag, ignore_errors=True)
    csv_cols = ["time_ns"]
    for leg, _ in LEGS:
        csv_cols += [f"{leg}_abd_load", f"{leg}_hip_load", f"{leg}_hip_position", f"{leg}_knee_load"]
    if odom:
        csv_cols.append("body_speed")
        csv_cols += [f"{leg}_contact" for leg, _ in LEGS]
    rows = [",".join(csv_cols)]
    if split:
        # rosbags writes one file a bag: write the halves as two bags, then put the second's
        # .mcap beside the first's, as a split recording holds them.
        return write_split(out, name)
    writer = Writer(bag, version=8, storage_plugin=StoragePlugin.MCAP)
    if compress:
        writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
    with writer as w:
        js = w.add_connection("/joint_states", JointState.__msgtype__, typestore=ts)
        other = w.add_connection("/chatter", String.__msgtype__, typestore=ts)
        odom_conn = w.add_connection("/odom", Odometry.__msgtype__, typestore=ts) if odom else None
        feet = {leg: w.add_connection(f"/{leg}_foot/wrench", WrenchStamped.__msgtype__, typestore=ts) for leg, _ in LEGS} if odom else {}
        for i in range(DURATION_S * RATE_HZ):
            # Every message is made (the random stream stays the same), written if in range.
            keep = i >= first and (last is None or i < last)
            t_ns = START_NS + i * (10**9 // RATE_HZ) + int(rng.integers(0, 2_000_000))
            t = (t_ns - START_NS) * 1e-9
            position, velocity, effort = [], [], []
            row = {}
            for leg, offset in LEGS:
                psi = (t / PERIOD_S + offset) % 1.0
                swing = psi < 0.5
                hip_pos = -0.3 * np.cos(2 * np.pi * psi) + rng.normal(0, 0.002)
                values = {
                    "abd": (0.0, 0.1 + rng.normal(0, 0.05)),
                    "hip": (hip_pos, (0.4 if swing else -1.2) + rng.normal(0, 0.1)),
                    "knee": (0.8, (0.8 if psi < 0.25 else 2.0) + rng.normal(0, 0.1)),
                }
                for j in JOINTS:
                    p, e = values[j]
                    position.append(float(p))
                    velocity.append(0.0)
                    effort.append(float(e))
                    row[f"{leg}_{j}"] = (float(p), float(e))
            if feet_in_joint_states:
                for leg, offset in LEGS:
                    psi = (t / PERIOD_S + offset) % 1.0
                    position.append(0.0)
                    velocity.append(0.0)
                    effort.append(20.0 if psi >= 0.5 else 0.0)
            msg = JointState(
                header=Header(stamp=Time(sec=t_ns // 10**9, nanosec=t_ns % 10**9), frame_id="base_link"),
                name=names,
                position=np.array(position),
                velocity=np.array(velocity),
                effort=np.array(effort),
            )
            if keep:
                w.write(js, t_ns, ts.serialize_cdr(msg, JointState.__msgtype__))
            if keep and i % 100 == 0:
                w.write(other, t_ns, ts.serialize_cdr(String(data=f"tick {i}"), String.__msgtype__))
            cells = [str(t_ns)]
            for leg, _ in LEGS:
                cells += [
                    repr(row[f"{leg}_abd"][1]),
                    repr(row[f"{leg}_hip"][1]),
                    repr(row[f"{leg}_hip"][0]),
                    repr(row[f"{leg}_knee"][1]),
                ]
            if odom:
                cells += [""] * (1 + len(LEGS))
            rows.append(",".join(cells))
            if odom and keep and i % 2 == 0:
                # 3 ms after the joint states, before the next ones (at least 8 ms later).
                o_ns = t_ns + 3_000_000
                v = odom_speed((o_ns - START_NS) * 1e-9)
                msg = Odometry(
                    header=Header(stamp=Time(sec=o_ns // 10**9, nanosec=o_ns % 10**9), frame_id="odom"),
                    child_frame_id="base_link",
                    pose=PoseWithCovariance(
                        pose=Pose(position=Point(x=0.0, y=0.0, z=0.1), orientation=Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)),
                        covariance=np.zeros(36),
                    ),
                    twist=TwistWithCovariance(
                        twist=Twist(linear=Vector3(x=v, y=0.0, z=0.0), angular=Vector3(x=0.0, y=0.0, z=0.01)),
                        covariance=np.full(36, 0.001),
                    ),
                )
                w.write(odom_conn, o_ns, ts.serialize_cdr(msg, Odometry.__msgtype__))
                rows.append(",".join([str(o_ns)] + [""] * (len(csv_cols) - 2 - len(LEGS)) + [repr(v)] + [""] * len(LEGS)))
            if odom and keep:
                # Each foot's force 5 ms after the joint states: 20 N on the ground (the second
                # half of the leg's cycle), 0 in the air, as one sensor row of the CSV.
                f_ns = t_ns + 5_000_000
                ft = (f_ns - START_NS) * 1e-9
                forces = []
                for leg, offset in LEGS:
                    psi = (ft / PERIOD_S + offset) % 1.0
                    fz = 20.0 if psi >= 0.5 else 0.0
                    forces.append(fz)
                    msg = WrenchStamped(
                        header=Header(stamp=Time(sec=f_ns // 10**9, nanosec=f_ns % 10**9), frame_id=f"{leg}_foot"),
                        wrench=Wrench(force=Vector3(x=0.0, y=0.0, z=fz), torque=Vector3(x=0.0, y=0.0, z=0.0)),
                    )
                    w.write(feet[leg], f_ns, ts.serialize_cdr(msg, WrenchStamped.__msgtype__))
                rows.append(",".join([str(f_ns)] + [""] * (len(csv_cols) - 1 - len(LEGS)) + [repr(f) for f in forces]))
    if name in ("trot_bag", "trot_bag_sensors"):
        (out / f"{name}.csv").write_text("\n".join(rows) + "\n")


def write_split(out: Path, name: str) -> None:
    half = DURATION_S * RATE_HZ // 2
    tmp = out / (name + "_tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir()
    write(tmp, "a", compress=False, split=False, first=0, last=half)
    write(tmp, "b", compress=False, split=False, first=half, last=None)
    bag = out / name
    shutil.rmtree(bag, ignore_errors=True)
    bag.mkdir()
    shutil.move(tmp / "a" / "a.mcap", bag / f"{name}_0.mcap")
    shutil.move(tmp / "b" / "b.mcap", bag / f"{name}_1.mcap")
    shutil.rmtree(tmp)


if __name__ == "__main__":
    main(Path(sys.argv[1]))
