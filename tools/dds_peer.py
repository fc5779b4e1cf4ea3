"""An independent ROS 2 peer for terrastride's interop test: Eclipse Cyclone DDS (PyPI's
`cyclonedds` package, installed by scripts/dds-peer.sh) speaking the ROS 2 DDS mapping
itself, with no ROS install.

It publishes `sensor_msgs/msg/JointState` exactly as a ROS 2 node does (DDS topic
`rt/joint_states`, type `sensor_msgs::msg::dds_::JointState_`, CDR), reading the samples from
a wide CSV (a `time_ns` column, then `<joint>_load` and `<joint>_position` columns; an empty
cell is no sample), one message per row; and it subscribes to
`rt/terrastride/characteristics` (`terrastride_msgs::msg::dds_::TerrainCharacteristics_`) and
`rt/terrastride/gait` (`terrastride_msgs::msg::dds_::GaitParameters_`), printing each message
received as a JSON line on stdout (a gait as `{"gait": {...}}`).

    target/dds-peer/bin/python tools/dds_peer.py --csv log.csv --expect 20

Discovery stays on the loopback interface (as terrastride's default), through the
configuration in CYCLONEDDS_URI set below unless the caller set one.
"""

import argparse
import csv
import json
import math
import os
import sys
import time
from dataclasses import dataclass

os.environ.setdefault(
    "CYCLONEDDS_URI",
    "<CycloneDDS><Domain><General><Interfaces><NetworkInterface name=\"lo\"/></Interfaces>"
    "<AllowMulticast>false</AllowMulticast></General><Discovery><ParticipantIndex>auto</ParticipantIndex>"
    "<MaxAutoParticipantIndex>20</MaxAutoParticipantIndex><Peers><Peer address=\"127.0.0.1\"/></Peers>"
    "</Discovery></Domain></CycloneDDS>",
)

from cyclonedds.core import Policy, Qos  # noqa: E402
from cyclonedds.domain import DomainParticipant  # noqa: E402
from cyclonedds.idl import IdlStruct  # noqa: E402
from cyclonedds.idl.types import float64, int32, int64, sequence, uint32, uint64  # noqa: E402
from cyclonedds.pub import DataWriter  # noqa: E402
from cyclonedds.sub import DataReader  # noqa: E402
from cyclonedds.topic import Topic  # noqa: E402
from cyclonedds.util import duration  # noqa: E402


@dataclass
class Time(IdlStruct, typename="builtin_interfaces::msg::dds_::Time_"):
    sec: int32
    nanosec: uint32


@dataclass
class Header(IdlStruct, typename="std_msgs::msg::dds_::Header_"):
    stamp: Time
    frame_id: str


@dataclass
class JointState(IdlStruct, typename="sensor_msgs::msg::dds_::JointState_"):
    header: Header
    name: sequence[str]
    position: sequence[float64]
    velocity: sequence[float64]
    effort: sequence[float64]


@dataclass
class Characteristic(IdlStruct, typename="terrastride_msgs::msg::dds_::Characteristic_"):
    valid: bool
    value: float64
    ci95_low: float64
    ci95_high: float64
    samples: uint64


@dataclass
class LegCharacteristics(IdlStruct, typename="terrastride_msgs::msg::dds_::LegCharacteristics_"):
    leg: str
    slippage: Characteristic
    sinkage: Characteristic
    resistance: Characteristic


@dataclass
class TerrainCharacteristics(
    IdlStruct, typename="terrastride_msgs::msg::dds_::TerrainCharacteristics_"
):
    header: Header
    cycle: int64
    reference_detected: bool
    cycle_start_s: float64
    period_s: float64
    distance_m: float64
    robot: LegCharacteristics
    legs: sequence[LegCharacteristics]


@dataclass
class NotAJointState(IdlStruct, typename="sensor_msgs::msg::dds_::JointState_"):
    """What a broken or mismatched publisher might send under JointState's name: a header
    and a count where the names should be, so that the names' sequence runs off the end."""

    header: Header
    count: uint32


@dataclass
class GaitParameters(IdlStruct, typename="terrastride_msgs::msg::dds_::GaitParameters_"):
    header: Header
    cycle: int64
    objective: str
    leg_height_m: float64
    stride_length_m: float64
    step_frequency_hz: float64
    leg_height_min_m: float64
    leg_height_max_m: float64
    stride_length_min_m: float64
    stride_length_max_m: float64
    nominal_leg_height_m: float64
    nominal_stride_length_m: float64
    converged: bool
    converged_at_cycle: int64
    adapting: bool


def messages(path):
    """One JointState per CSV row: the joints with a cell in it, NaN for a missing signal."""
    with open(path, newline="") as f:
        rows = csv.reader(f)
        header = next(rows)
        cols = header[1:]
        joints = []
        for c in cols:
            j = c.rsplit("_", 1)[0]
            if j not in joints:
                joints.append(j)
        for row in rows:
            ns = int(row[0])
            cells = dict(zip(cols, row[1:]))
            names, pos, eff = [], [], []
            for j in joints:
                load, p = cells.get(j + "_load", ""), cells.get(j + "_position", "")
                if load == "" and p == "":
                    continue
                names.append(j)
                pos.append(float(p) if p != "" else math.nan)
                eff.append(float(load) if load != "" else math.nan)
            yield JointState(
                header=Header(stamp=Time(sec=ns // 10**9, nanosec=ns % 10**9), frame_id="base_link"),
                name=names,
                position=pos,
                velocity=[],
                effort=eff,
            )


def to_json(m):
    """The message as JSON (NaN, where a cycle gave no value, as null)."""

    def num(x):
        return None if math.isnan(x) else x

    def ch(c):
        return {
            "valid": c.valid,
            "value": num(c.value),
            "ci95_low": num(c.ci95_low),
            "ci95_high": num(c.ci95_high),
            "samples": c.samples,
        }

    def leg(l):
        return {
            "leg": l.leg,
            "slippage": ch(l.slippage),
            "sinkage": ch(l.sinkage),
            "resistance": ch(l.resistance),
        }

    return {
        "stamp_ns": m.header.stamp.sec * 10**9 + m.header.stamp.nanosec,
        "cycle": m.cycle,
        "reference_detected": m.reference_detected,
        "cycle_start_s": num(m.cycle_start_s),
        "period_s": num(m.period_s),
        "robot": leg(m.robot),
        "legs": [leg(l) for l in m.legs],
    }


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--csv", required=True, help="the samples to publish (wide CSV, time_ns)")
    ap.add_argument("--rate", type=float, default=2000.0, help="messages per second")
    ap.add_argument("--expect", type=int, required=True, help="characteristics to wait for")
    ap.add_argument("--timeout", type=float, default=60.0, help="seconds to wait in all")
    ap.add_argument("--domain", type=int, default=int(os.environ.get("ROS_DOMAIN_ID", "0")))
    ap.add_argument(
        "--malformed",
        type=int,
        default=0,
        help="also publish this many undecodable messages under JointState's name, first",
    )
    a = ap.parse_args()

    dp = DomainParticipant(a.domain)
    reliable = Qos(
        Policy.Reliability.Reliable(duration(seconds=1)),
        Policy.History.KeepLast(1000),
        Policy.Durability.Volatile,
    )
    writer = DataWriter(dp, Topic(dp, "rt/joint_states", JointState), qos=reliable)
    reader = DataReader(
        dp, Topic(dp, "rt/terrastride/characteristics", TerrainCharacteristics), qos=reliable
    )
    gaits = DataReader(dp, Topic(dp, "rt/terrastride/gait", GaitParameters), qos=reliable)
    deadline = time.monotonic() + a.timeout
    # Both ends matched before the first sample, so that none is published into the void.
    while time.monotonic() < deadline:
        if (
            writer.get_publication_matched_status().current_count > 0
            and reader.get_subscription_matched_status().current_count > 0
        ):
            break
        time.sleep(0.05)
    else:
        sys.exit("dds_peer: terrastride's node was not discovered (publication or subscription)")
    print("dds_peer: matched", file=sys.stderr, flush=True)
    # Matched here is matched on this side; a volatile reader that has not yet matched this
    # writer on its own side would miss the first samples. Give discovery a moment.
    settle = 1.0
    time.sleep(settle)
    if a.malformed:
        # A participant of its own: one participant cannot hold two types on one topic.
        bad_dp = DomainParticipant(a.domain)
        bad = DataWriter(bad_dp, Topic(bad_dp, "rt/joint_states", NotAJointState), qos=reliable)
        while time.monotonic() < deadline and bad.get_publication_matched_status().current_count == 0:
            time.sleep(0.05)
        time.sleep(settle)
        for i in range(a.malformed):
            bad.write(NotAJointState(header=Header(stamp=Time(sec=1, nanosec=i), frame_id="x"), count=1000))
        time.sleep(0.5)

    received = 0
    sent = 0
    period = 1.0 / a.rate
    start = time.monotonic()

    def drain():
        nonlocal received
        for m in reader.take(N=100):
            print(json.dumps(to_json(m)), flush=True)
            received += 1
        for g in gaits.take(N=100):
            d = {k: getattr(g, k) for k in g.__dataclass_fields__ if k != "header"}
            d = {k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in d.items()}
            print(json.dumps({"gait": d}), flush=True)

    for msg in messages(a.csv):
        due = start + sent * period
        now = time.monotonic()
        if due > now:
            time.sleep(due - now)
        writer.write(msg)
        sent += 1
        if sent % 200 == 0:
            drain()
    print(f"dds_peer: published {sent} JointState", file=sys.stderr, flush=True)
    while received < a.expect and time.monotonic() < deadline:
        drain()
        time.sleep(0.02)
    drain()
    print(f"dds_peer: received {received} TerrainCharacteristics", file=sys.stderr, flush=True)
    sys.exit(0 if received >= a.expect else 1)


if __name__ == "__main__":
    main()
