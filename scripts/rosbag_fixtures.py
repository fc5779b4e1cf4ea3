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


def write(out: Path, name: str, compress: bool, split: bool, first: int = 0, last: int | None = None) -> None:
    rng = np.random.default_rng(17)
    ts = get_typestore(Stores.ROS2_HUMBLE)
    JointState = ts.types["sensor_msgs/msg/JointState"]
    Header = ts.types["std_msgs/msg/Header"]
    Time = ts.types["builtin_interfaces/msg/Time"]
    String = ts.types["std_msgs/msg/String"]
    names = [f"{leg}_{j}" for leg, _ in LEGS for j in JOINTS]
    bag = out / name
    shutil.rmtree(bag, ignore_errors=True)
    csv_cols = ["time_ns"]
    for leg, _ in LEGS:
        csv_cols += [f"{leg}_abd_load", f"{leg}_hip_load", f"{leg}_hip_position", f"{leg}_knee_load"]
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
            rows.append(",".join(cells))
    if name == "trot_bag":
        (out / "trot_bag.csv").write_text("\n".join(rows) + "\n")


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
