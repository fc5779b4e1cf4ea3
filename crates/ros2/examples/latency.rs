//! Does the terrain node keep up with a fast robot? 18 joints (the PhantomX map's) published
//! as `sensor_msgs/JointState` at 1 kHz over DDS on this host to `terrastride ros2`'s loop
//! in the same process, for a synthetic 1 Hz tripod gait.
//!
//! ```sh
//! cargo run --release -p terrastride-ros2 --features dds --example latency -- 30
//! ```
//!
//! Prints, as percentile tables (p50, p90, p99, max):
//! * **cycle latency**: receipt of the joint state that closed a cycle → its three messages
//!   published (the node's own clock);
//! * **per-message cost**: the same messages pushed through the sans-IO node alone, one timed
//!   call each, in the same run (the pipeline without DDS, the peer of the figure above),
//!   apart for the messages that close a cycle;
//! * and the count delivered of those published (reliable QoS: all of them, or the node fell
//!   behind).

use std::f64::consts::TAU;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use terrastride_logs::map::{RobotMap, Signal};
use terrastride_ros2::dds::{InputQos, Network, NodeEvent, NodeTopics, run_node};
use terrastride_ros2::msgs::{Header, JointState, Time};
use terrastride_ros2::node::{NodeSettings, TerrainNode};

const RATE_HZ: f64 = 1000.0;
const LEGS: [(&str, f64); 6] = [
    ("LF", 0.0),
    ("LM", 0.5),
    ("LR", 0.0),
    ("RF", 0.5),
    ("RM", 0.0),
    ("RR", 0.5),
];

fn settings() -> NodeSettings {
    let mut map = RobotMap::phantomx();
    map.reference.signal = Signal::Position;
    NodeSettings {
        map,
        adapt: None,
        silence_s: 1.0,
        frame_id: "base_link".into(),
    }
}

/// Sample `i` of a 1 Hz tripod: each coxa sweeps forward (decreasing) in the first half of
/// its leg's cycle, with loads that differ between swing and support.
fn sample(i: u64) -> JointState {
    let t = i as f64 / RATE_HZ;
    let mut m = JointState {
        header: Header {
            stamp: Time::from_secs_f64(1.0 + t),
            frame_id: "base_link".into(),
        },
        ..JointState::default()
    };
    for (leg, offset) in LEGS {
        let psi = (t + offset).fract();
        let swing = psi < 0.5;
        let wobble = 0.002 * (TAU * 37.0 * t + offset).sin();
        for (role, position, load) in [
            (
                "coxa",
                0.3 * (TAU * psi).cos(),
                if swing { 0.05 } else { -0.08 },
            ),
            (
                "femur",
                0.2 * (TAU * psi).sin(),
                if swing { 0.04 } else { 0.16 },
            ),
            ("tibia", -0.4 + 0.1 * (TAU * psi).sin(), 0.1),
        ] {
            m.name.push(format!("{leg}_{role}"));
            m.position.push(position + wobble);
            m.effort.push(load + wobble);
        }
    }
    m
}

fn percentiles(mut v: Vec<f64>) -> String {
    if v.is_empty() {
        return "no samples".into();
    }
    v.sort_by(f64::total_cmp);
    let at = |q: f64| v[((v.len() - 1) as f64 * q).round() as usize];
    format!(
        "p50 {:>8.1} µs  p90 {:>8.1} µs  p99 {:>8.1} µs  max {:>8.1} µs  (n = {})",
        at(0.5),
        at(0.9),
        at(0.99),
        at(1.0),
        v.len()
    )
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let seconds: f64 = std::env::args()
        .nth(1)
        .map(|s| s.parse())
        .transpose()?
        .unwrap_or(20.0);
    let total = (seconds * RATE_HZ) as u64;
    let mut network = Network::from_env(None)?;
    // A domain of its own on this host.
    if std::env::var_os("ROS_DOMAIN_ID").is_none() {
        network.domain_id = 77;
    }

    let stop = Arc::new(AtomicBool::new(false));
    let node_stop = stop.clone();
    let node_network = network;
    let node = std::thread::spawn(move || {
        let mut latencies = Vec::new();
        let counters = run_node(
            TerrainNode::new(settings()).expect("settings"),
            &node_network,
            &NodeTopics::default(),
            InputQos::Reliable,
            || node_stop.load(Ordering::Relaxed),
            None,
            |e| {
                if let NodeEvent::Cycle { latency, .. } = e {
                    latencies.push(latency.as_secs_f64() * 1e6);
                }
            },
        );
        (counters, latencies)
    });

    let bridge = terrastride_ros2::dds::SimBridge::new(&network, false, false)?;
    // Discovery: give the two participants a moment to match.
    std::thread::sleep(Duration::from_secs(2));
    let start = Instant::now();
    for i in 0..total {
        let due = Duration::from_secs_f64(i as f64 / RATE_HZ);
        if let Some(wait) = due.checked_sub(start.elapsed()) {
            std::thread::sleep(wait);
        }
        bridge.joint_states.publish(sample(i))?;
    }
    let published_s = start.elapsed().as_secs_f64();
    std::thread::sleep(Duration::from_secs(2));
    stop.store(true, Ordering::Relaxed);
    let (counters, cycle_latency) = node.join().expect("node thread");
    let counters = counters?;

    // The peer: the same messages through the sans-IO node alone.
    let mut bare = TerrainNode::new(settings())?;
    let mut out = Vec::new();
    let mut cost = Vec::with_capacity(total as usize);
    let mut closing = Vec::new();
    for i in 0..total {
        let m = sample(i);
        let before = out.len();
        let t0 = Instant::now();
        bare.joint_state(&m, 0.0, &mut out);
        let us = t0.elapsed().as_secs_f64() * 1e6;
        if out.len() > before {
            closing.push(us);
        } else {
            cost.push(us);
        }
    }

    println!(
        "{total} JointState of 18 joints published in {published_s:.2} s ({:.0} Hz); {} delivered, {} cycles published ({} without DDS)",
        total as f64 / published_s,
        counters.joint_states,
        counters.cycles,
        out.len()
    );
    println!(
        "cycle latency (receipt → published): {}",
        percentiles(cycle_latency)
    );
    println!("per-message cost, sans-IO node:      {}", percentiles(cost));
    println!(
        "  of a message closing a cycle:       {}",
        percentiles(closing)
    );
    Ok(())
}
