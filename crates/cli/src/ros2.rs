//! `terrastride ros2`: the terrain node on ROS 2, and the simulator's ROS 2 topics for
//! `walk --ros2` and `adapt --ros2`. The DDS side needs a build with the `ros2` feature; a
//! build without it refuses with how to get one.

use anyhow::{Context, bail};
use terrastride_gait::cpg::{GaitBounds, GaitParams};
use terrastride_gait::robot::RobotDescription;
use terrastride_logs::map::{RobotMap, Signal};
use terrastride_logs::overrides::MapOverrides;
#[cfg(feature = "ros2")]
use terrastride_ros2::msgs::{self, GaitParameters, TerrainCharacteristics};
use terrastride_ros2::node::{AdaptSettings, NodeSettings, ObjectiveChoice};

/// Run the terrain node on ROS 2.
#[derive(clap::Args, Debug)]
pub struct Ros2Args {
    /// Robot map: joint names (as in the JointState's `name`), legs, roles and phase
    /// offsets, the reference joint (TOML, or `builtin:phantomx`, `builtin:quadruped`; see
    /// docs/logs.md).
    #[arg(long, value_name = "MAP", default_value = "builtin:phantomx")]
    pub map: String,
    /// The gait-phase reference joint instead of the map's (its measured `position`: a
    /// JointState has no goals). A map whose reference is a goal uses that joint's position.
    #[arg(long, value_name = "JOINT")]
    pub reference: Option<String>,
    /// Recommend a gait each cycle with the Dual EKF: `torque` (the paper's sum of the
    /// characteristics) or `cot` (cost of transport: needs odometry and battery state).
    #[arg(long, value_enum, value_name = "OBJECTIVE")]
    pub adapt: Option<ObjectiveArg>,
    /// The gait the robot walks first, leg height and stride, mm.
    #[arg(long, value_name = "LH_MM:SL_MM", value_parser = parse_pair, default_value = "35:80")]
    pub initial_gait: (f64, f64),
    /// Its step frequency, Hz (reported until the cycles' own periods are measured).
    #[arg(long, value_name = "HZ", default_value_t = 1.0)]
    pub frequency: f64,
    /// Leg height bounds, mm (default: the PhantomX's, 20:50).
    #[arg(long, value_name = "MIN:MAX", value_parser = parse_pair)]
    pub leg_height_bounds: Option<(f64, f64)>,
    /// Stride bounds, mm (default: the PhantomX's, 20 to its leg workspace's 195.5).
    #[arg(long, value_name = "MIN:MAX", value_parser = parse_pair)]
    pub stride_bounds: Option<(f64, f64)>,
    /// The robot's mass, kg, for the cost of transport (default: the PhantomX's).
    #[arg(long, value_name = "KG")]
    pub mass: Option<f64>,
    /// Cycles measured at the initial gait before adapting (the torque objective's weights
    /// are their means' inverses).
    #[arg(long, value_name = "N", default_value_t = 10)]
    pub initial_cycles: u32,
    /// The `sensor_msgs/JointState` topic.
    #[arg(long, value_name = "TOPIC", default_value = "/joint_states")]
    pub joint_states: String,
    /// The `nav_msgs/Odometry` topic (`none`: not read).
    #[arg(long, value_name = "TOPIC", default_value = "/odom")]
    pub odom: String,
    /// The `sensor_msgs/BatteryState` topic (`none`: not read).
    #[arg(long, value_name = "TOPIC", default_value = "/battery_state")]
    pub battery: String,
    /// QoS of the input subscriptions: `best-effort` matches every publisher (ROS's
    /// sensor-data profile); `reliable` loses nothing but matches reliable publishers only.
    #[arg(long, value_enum, value_name = "QOS", default_value_t = QosArg::BestEffort)]
    pub qos: QosArg,
    /// How far DDS discovery reaches; default: ROS_AUTOMATIC_DISCOVERY_RANGE, or localhost
    /// when it is unset. The domain is ROS_DOMAIN_ID's (default 0).
    #[arg(long, value_enum, value_name = "RANGE")]
    pub discovery: Option<DiscoveryArg>,
    /// Report the joint states as stopped after this long without one, s; the gait is held.
    #[arg(long, value_name = "S", default_value_t = 2.0)]
    pub silence: f64,
    /// Stop after publishing this many cycles (default: run until Ctrl-C or SIGTERM).
    #[arg(long, value_name = "N")]
    pub max_cycles: Option<u64>,
    /// Print each cycle as a JSON line (the two messages) instead of text, then the summary.
    #[arg(long)]
    pub json: bool,
}

/// The adaptation's objective.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum ObjectiveArg {
    /// The sum of the characteristics.
    Torque,
    /// The cost of transport.
    Cot,
}

/// Input QoS.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum QosArg {
    /// Best effort.
    BestEffort,
    /// Reliable.
    Reliable,
}

/// Discovery range.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum DiscoveryArg {
    /// This host only.
    Localhost,
    /// The local networks.
    Subnet,
}

/// The simulator on ROS 2 (`walk`, `adapt`).
#[derive(clap::Args, Debug, Default)]
pub struct SimRos2Args {
    /// Publish the simulated robot on ROS 2 as it walks: /joint_states, /odom,
    /// /battery_state and /tf, in real time (needs a build with the `ros2` feature; see
    /// docs/ros2.md).
    #[arg(long)]
    pub ros2: bool,
    /// With --ros2: publish /clock and run as fast as the simulator can (for nodes with
    /// use_sim_time); stamps are then simulation time.
    #[arg(long, requires = "ros2")]
    pub clock: bool,
    /// With --ros2 (walk only): walk the leg height and stride of the
    /// terrastride_msgs/GaitParameters received on /terrastride/gait, kept in the robot's
    /// bounds.
    #[arg(long, requires = "ros2")]
    pub follow_gait: bool,
    /// With --ros2: how far DDS discovery reaches (see `terrastride ros2 --help`).
    #[arg(long, value_enum, value_name = "RANGE", requires = "ros2")]
    pub discovery_range: Option<DiscoveryArg>,
}

fn parse_pair(s: &str) -> Result<(f64, f64), String> {
    let (a, b) = s
        .split_once(':')
        .ok_or_else(|| format!("{s:?}: give two numbers as A:B"))?;
    let p = |x: &str| {
        x.trim()
            .parse::<f64>()
            .ok()
            .filter(|v| v.is_finite())
            .ok_or_else(|| format!("{x:?} is not a finite number"))
    };
    Ok((p(a)?, p(b)?))
}

/// The node's settings from the arguments.
fn settings(args: &Ros2Args) -> anyhow::Result<NodeSettings> {
    let source = crate::maps::map_source(&args.map)?;
    let mut map: RobotMap = source.resolve(&MapOverrides::default())?;
    let reference = args
        .reference
        .clone()
        .unwrap_or_else(|| map.joints[map.reference.joint].name.clone());
    if map.reference.signal == Signal::Goal || args.reference.is_some() {
        if map.reference.signal == Signal::Goal && args.reference.is_none() {
            eprintln!(
                "the map's reference is {reference}'s goal; a JointState carries positions: using {reference}:position"
            );
        }
        map = source.resolve(&MapOverrides {
            reference: Some((reference, Some(Signal::Position))),
            ..MapOverrides::default()
        })?;
    }
    let adapt = args
        .adapt
        .map(|objective| -> anyhow::Result<AdaptSettings> {
            let robot = RobotDescription::phantomx();
            let mut bounds = GaitBounds::for_robot(&robot);
            if let Some((lo, hi)) = args.leg_height_bounds {
                bounds.leg_height_m = [lo * 1e-3, hi * 1e-3];
            }
            if let Some((lo, hi)) = args.stride_bounds {
                bounds.stride_m = [lo * 1e-3, hi * 1e-3];
            }
            for (name, [lo, hi]) in [
                ("--leg-height-bounds", bounds.leg_height_m),
                ("--stride-bounds", bounds.stride_m),
            ] {
                if !(lo > 0.0 && hi > lo) {
                    bail!("{name}: need 0 < MIN < MAX (mm), got {}:{}", lo * 1e3, hi * 1e3);
                }
            }
            let initial = GaitParams {
                leg_height_m: args.initial_gait.0 * 1e-3,
                stride_m: args.initial_gait.1 * 1e-3,
                frequency_hz: args.frequency,
            };
            bounds.check(&initial).with_context(|| {
                format!(
                    "--initial-gait {}:{} mm outside the bounds L_H {:.1}–{:.1} mm, S_L {:.1}–{:.1} mm",
                    args.initial_gait.0,
                    args.initial_gait.1,
                    bounds.leg_height_m[0] * 1e3,
                    bounds.leg_height_m[1] * 1e3,
                    bounds.stride_m[0] * 1e3,
                    bounds.stride_m[1] * 1e3
                )
            })?;
            if objective == ObjectiveArg::Cot && (args.odom == "none" || args.battery == "none") {
                bail!("--adapt cot needs the odometry and the battery state (--odom, --battery)");
            }
            Ok(AdaptSettings {
                objective: match objective {
                    ObjectiveArg::Torque => ObjectiveChoice::Torque,
                    ObjectiveArg::Cot => ObjectiveChoice::Cot,
                },
                bounds,
                initial,
                mass_kg: args.mass.unwrap_or_else(|| robot.total_mass()),
                initial_cycles: args.initial_cycles.max(1),
            })
        })
        .transpose()?;
    Ok(NodeSettings {
        map,
        adapt,
        silence_s: args.silence,
        frame_id: "base_link".into(),
    })
}

#[cfg(feature = "ros2")]
fn fmt_characteristic(c: &msgs::Characteristic) -> String {
    if c.valid {
        format!("{:.4} [{:.4}, {:.4}]", c.value, c.ci95_low, c.ci95_high)
    } else {
        "—".to_string()
    }
}

#[cfg(feature = "ros2")]
/// One cycle as a text line.
fn cycle_line(t: &TerrainCharacteristics, g: Option<&GaitParameters>) -> String {
    let mut line = format!(
        "cycle {:>4}  T {:.3} s  slippage {} 1/(N·m)  sinkage {} N·m  resistance {} N·m",
        t.cycle,
        t.period_s,
        fmt_characteristic(&t.robot.slippage),
        fmt_characteristic(&t.robot.sinkage),
        fmt_characteristic(&t.robot.resistance)
    );
    if let Some(g) = g {
        line += &format!(
            "  | gait L_H {:.1} mm, S_L {:.1} mm{}",
            g.leg_height_m * 1e3,
            g.stride_length_m * 1e3,
            if !g.adapting {
                " (measuring the initial gait)"
            } else if g.converged {
                " (converged)"
            } else {
                ""
            }
        );
    }
    line
}

#[cfg(feature = "ros2")]
/// Percentiles of latencies, µs: p50, p90, p99, max.
fn latency_table(mut v: Vec<f64>) -> Option<[f64; 4]> {
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let at = |q: f64| v[((v.len() - 1) as f64 * q).round() as usize];
    Some([at(0.5), at(0.9), at(0.99), at(1.0)])
}

/// Run the subcommand.
pub fn run(args: &Ros2Args) -> anyhow::Result<()> {
    let settings = settings(args)?;
    run_dds(args, settings)
}

#[cfg(not(feature = "ros2"))]
fn run_dds(_: &Ros2Args, _: NodeSettings) -> anyhow::Result<()> {
    bail!(NO_ROS2)
}

/// The refusal of a build without ROS 2.
#[cfg(not(feature = "ros2"))]
pub const NO_ROS2: &str = "this build has no ROS 2; build with `--features ros2` (pure Rust, no ROS install needed; docs/ros2.md)";

#[cfg(feature = "ros2")]
fn network(range: Option<DiscoveryArg>) -> anyhow::Result<terrastride_ros2::dds::Network> {
    use terrastride_ros2::dds::{DiscoveryRange, Network};
    Ok(Network::from_env(range.map(|r| match r {
        DiscoveryArg::Localhost => DiscoveryRange::Localhost,
        DiscoveryArg::Subnet => DiscoveryRange::Subnet,
    }))?)
}

#[cfg(feature = "ros2")]
fn run_dds(args: &Ros2Args, settings: NodeSettings) -> anyhow::Result<()> {
    use std::io::Write;
    use terrastride_ros2::dds::{InputQos, NodeEvent, NodeTopics, run_node};
    use terrastride_ros2::node::TerrainNode;

    let network = network(args.discovery)?;
    let topic = |t: &str| (t != "none").then(|| t.to_string());
    let topics = NodeTopics {
        joint_states: args.joint_states.clone(),
        odometry: topic(&args.odom),
        battery: topic(&args.battery),
        ..NodeTopics::default()
    };
    let node = TerrainNode::new(settings)?;
    let signals = crate::signals::StopSignals::install()?;
    eprintln!(
        "terrastride ros2: reading {} (domain {}, discovery {}{}); publishing {}, {}{}; Ctrl-C stops",
        topics.joint_states,
        network.domain_id,
        network.range.name(),
        if network.range == terrastride_ros2::dds::DiscoveryRange::Localhost {
            ": this host only, --discovery subnet to open it"
        } else {
            ""
        },
        topics.characteristics,
        topics.diagnostics,
        if args.adapt.is_some() {
            format!(", {}", topics.gait)
        } else {
            String::new()
        }
    );
    let mut latencies_us = Vec::new();
    let mut out = std::io::stdout().lock();
    let mut write_error = None;
    let stop = || signals.count() > 0;
    let counters = run_node(
        node,
        &network,
        &topics,
        match args.qos {
            QosArg::BestEffort => InputQos::BestEffort,
            QosArg::Reliable => InputQos::Reliable,
        },
        stop,
        args.max_cycles,
        |event| {
            let line = match event {
                NodeEvent::Cycle { output, latency } => {
                    latencies_us.push(latency.as_secs_f64() * 1e6);
                    if args.json {
                        serde_json::json!({
                            "characteristics": output.characteristics,
                            "gait": output.gait,
                        })
                        .to_string()
                    } else {
                        cycle_line(&output.characteristics, output.gait.as_ref())
                    }
                }
                NodeEvent::Gait(g) => {
                    if args.json {
                        serde_json::json!({ "gait": g }).to_string()
                    } else {
                        format!(
                            "           gait L_H {:.1} mm, S_L {:.1} mm{}",
                            g.leg_height_m * 1e3,
                            g.stride_length_m * 1e3,
                            if g.converged { " (converged)" } else { "" }
                        )
                    }
                }
                NodeEvent::Silence(s) => {
                    eprintln!(
                        "no joint states for {:.1} s: holding the gait until they resume",
                        s.silent_for_s
                    );
                    return;
                }
            };
            if write_error.is_none()
                && let Err(e) = writeln!(out, "{line}").and_then(|_| out.flush())
            {
                write_error = Some(e);
            }
        },
    )?;
    let latency = latency_table(latencies_us);
    if args.json {
        let summary = serde_json::json!({
            "summary": {
                "counters": counters,
                "latency_us": latency.map(|[p50, p90, p99, max]| serde_json::json!({
                    "p50": p50, "p90": p90, "p99": p99, "max": max
                })),
            }
        });
        let _ = writeln!(out, "{summary}");
    }
    eprintln!(
        "{} joint states, {} odometry, {} battery; {} malformed and {} out of order skipped; {} cycles published ({} mixed two gaits), {} silences",
        counters.joint_states,
        counters.odometry,
        counters.battery,
        counters.malformed,
        counters.out_of_order,
        counters.cycles,
        counters.mixed_cycles,
        counters.silences
    );
    if let Some([p50, p90, p99, max]) = latency {
        eprintln!(
            "latency, receipt of the closing joint state → cycle published: p50 {p50:.0} µs, p90 {p90:.0} µs, p99 {p99:.0} µs, max {max:.0} µs"
        );
    }
    match write_error {
        Some(e) if e.kind() != std::io::ErrorKind::BrokenPipe => Err(e.into()),
        _ => Ok(()),
    }
}

/// The simulator's ROS 2 publisher, as a trial observer: every tick's telemetry out, in real
/// time unless `/clock` is published; with `--follow-gait` the gait received in.
#[cfg(feature = "ros2")]
pub struct SimOnRos2 {
    bridge: terrastride_ros2::dds::SimBridge,
    topics: terrastride_ros2::sim::SimTopics,
    messages: terrastride_ros2::sim::SimMessages,
    real_time: Option<(std::time::Instant, f64)>,
    bounds: GaitBounds,
    frequency_hz: f64,
    error: Option<String>,
    /// Gaits received and walked.
    pub gaits_followed: u64,
}

#[cfg(feature = "ros2")]
impl SimOnRos2 {
    /// Open the simulator's topics for `robot`, walking at `frequency_hz`.
    pub fn open(
        args: &SimRos2Args,
        robot: &RobotDescription,
        frequency_hz: f64,
    ) -> anyhow::Result<Self> {
        let network = network(args.discovery_range)?;
        let bridge = terrastride_ros2::dds::SimBridge::new(&network, args.clock, args.follow_gait)?;
        let epoch_s = if args.clock {
            0.0
        } else {
            std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map_or(0.0, |d| d.as_secs_f64())
        };
        eprintln!(
            "publishing /joint_states, /odom, /battery_state, /tf{} (domain {}, discovery {}){}",
            if args.clock { ", /clock" } else { "" },
            network.domain_id,
            network.range.name(),
            if args.follow_gait {
                "; following /terrastride/gait"
            } else {
                ""
            }
        );
        Ok(SimOnRos2 {
            bridge,
            topics: terrastride_ros2::sim::SimTopics::new(robot, epoch_s),
            messages: Default::default(),
            real_time: (!args.clock).then(|| (std::time::Instant::now(), f64::NAN)),
            bounds: GaitBounds::for_robot(robot),
            frequency_hz,
            error: None,
            gaits_followed: 0,
        })
    }

    fn publish(&mut self) -> Result<(), terrastride_ros2::dds::DdsError> {
        let m = &mut self.messages;
        for js in m.joint_states.drain(..) {
            self.bridge.joint_states.publish(js)?;
        }
        for o in m.odometry.drain(..) {
            self.bridge.odometry.publish(o)?;
        }
        for b in m.battery.drain(..) {
            self.bridge.battery.publish(b)?;
        }
        for t in m.tf.drain(..) {
            self.bridge.tf.publish(t)?;
        }
        if let Some(c) = &self.bridge.clock {
            c.publish(m.clock)?;
        }
        Ok(())
    }
}

#[cfg(feature = "ros2")]
impl terrastride_lab::trial::TrialObserver for SimOnRos2 {
    fn tick(
        &mut self,
        now_s: f64,
        _goals: &terrastride_gait::plant::JointGoals,
        telemetry: &terrastride_gait::plant::Telemetry,
    ) {
        if self.error.is_some() {
            return;
        }
        // Real time: the tick's end is published no earlier than its simulated time.
        if let Some((wall0, sim0)) = &mut self.real_time {
            if sim0.is_nan() {
                *sim0 = now_s;
            }
            let due = std::time::Duration::from_secs_f64((now_s - *sim0).max(0.0));
            if let Some(wait) = due.checked_sub(wall0.elapsed()) {
                std::thread::sleep(wait);
            }
        }
        self.messages.clear();
        self.topics.tick(now_s, telemetry, &mut self.messages);
        if let Err(e) = self.publish() {
            self.error = Some(format!("{:#}", anyhow::Error::from(e)));
        }
    }

    fn stop_requested(&mut self) -> Option<String> {
        self.error.clone()
    }

    fn gait_requested(&mut self) -> Option<GaitParams> {
        let g = self.bridge.latest_gait()?;
        let b = self.bounds;
        let (lh, sl) = (g.leg_height_m, g.stride_length_m);
        if !(lh.is_finite() && sl.is_finite()) {
            return None;
        }
        self.gaits_followed += 1;
        Some(GaitParams {
            leg_height_m: lh.clamp(b.leg_height_m[0], b.leg_height_m[1]),
            stride_m: sl.clamp(b.stride_m[0], b.stride_m[1]),
            frequency_hz: self.frequency_hz,
        })
    }
}

/// The simulator's ROS 2 observer the arguments ask for (none without `--ros2`), or the
/// refusal of a build without ROS 2.
pub fn open_sim(
    args: &SimRos2Args,
    robot: &RobotDescription,
    frequency_hz: f64,
) -> anyhow::Result<Option<Box<dyn terrastride_lab::trial::TrialObserver>>> {
    if !args.ros2 {
        return Ok(None);
    }
    #[cfg(feature = "ros2")]
    {
        Ok(Some(Box::new(SimOnRos2::open(args, robot, frequency_hz)?)))
    }
    #[cfg(not(feature = "ros2"))]
    {
        let _ = (robot, frequency_hz);
        bail!("--ros2: {NO_ROS2}")
    }
}
