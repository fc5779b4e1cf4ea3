//! The DDS side, on `ros2-client` over RustDDS (pure Rust, no ROS install): the network
//! settings, typed publishers and subscriptions of [`crate::msgs`], the terrain node's loop
//! ([`run_node`]) and the simulator's topics ([`SimBridge`]).
//!
//! Topic and type names follow the ROS 2 DDS mapping (topic `/joint_states` is DDS topic
//! `rt/joint_states`, type `sensor_msgs/msg/JointState` is `sensor_msgs::msg::dds_::JointState_`),
//! and the payload is CDR, so any ROS 2 node and any DDS implementation that speaks that
//! mapping interoperates.
//!
//! **Network.** `ROS_DOMAIN_ID` (0–232, default 0) picks the domain.
//! `ROS_AUTOMATIC_DISCOVERY_RANGE` picks how far discovery reaches: `LOCALHOST` (this host
//! only; terrastride's default when the variable is unset, unlike ROS's own default, so that a
//! node started on a lab network does not join a robot it was not meant for), `SUBNET` or
//! `SYSTEM_DEFAULT` (the local networks, ROS's default). `OFF` is refused: the node needs
//! discovery to find its publisher. `--discovery` on the command line overrides the variable.

use std::net::{IpAddr, Ipv4Addr};
use std::time::{Duration, Instant};

use ros2_client::dds::rustdds::DomainParticipantBuilder;
use ros2_client::dds::rustdds::mio1::{Events, Interest, Poll, Token};
use ros2_client::dds::{Context, Node, Publisher, Subscription};
use ros2_client::qos::{Durability, History, WhenFull};
use ros2_client::{MessageTypeName, Name, NodeName, NodeOptions, QosProfile};
use serde::Serialize;
use serde::de::DeserializeOwned;

use crate::msgs::{
    BatteryState, Clock, DiagnosticArray, GaitParameters, JointState, Odometry, RosMessage,
    TerrainCharacteristics, TfMessage,
};
use crate::node::{NodeCounters, NodeOutput, Silence, TerrainNode};

/// How far DDS discovery reaches.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DiscoveryRange {
    /// This host only (the loopback interface).
    Localhost,
    /// The host's networks.
    Subnet,
}

impl DiscoveryRange {
    /// Parse `ROS_AUTOMATIC_DISCOVERY_RANGE`'s values (case-insensitive).
    pub fn parse(s: &str) -> Result<Self, DdsError> {
        match s.trim().to_ascii_uppercase().as_str() {
            "LOCALHOST" => Ok(DiscoveryRange::Localhost),
            "SUBNET" | "SYSTEM_DEFAULT" => Ok(DiscoveryRange::Subnet),
            _ => Err(DdsError::Discovery {
                value: s.to_string(),
            }),
        }
    }

    /// Lower-case name.
    pub fn name(self) -> &'static str {
        match self {
            DiscoveryRange::Localhost => "localhost",
            DiscoveryRange::Subnet => "subnet",
        }
    }
}

/// The DDS domain and discovery range.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Network {
    /// `ROS_DOMAIN_ID`.
    pub domain_id: u16,
    /// How far discovery reaches.
    pub range: DiscoveryRange,
}

/// The largest `ROS_DOMAIN_ID` whose ports fit in the RTPS port mapping.
pub const MAX_DOMAIN_ID: u16 = 232;

impl Network {
    /// From `ROS_DOMAIN_ID` and `ROS_AUTOMATIC_DISCOVERY_RANGE` (localhost when unset), with
    /// `range` overriding the latter.
    pub fn from_env(range: Option<DiscoveryRange>) -> Result<Self, DdsError> {
        let domain_id = match std::env::var("ROS_DOMAIN_ID") {
            Ok(v) if !v.trim().is_empty() => v
                .trim()
                .parse::<u16>()
                .ok()
                .filter(|d| *d <= MAX_DOMAIN_ID)
                .ok_or(DdsError::DomainId { value: v })?,
            _ => 0,
        };
        let range = match (range, std::env::var("ROS_AUTOMATIC_DISCOVERY_RANGE")) {
            (Some(r), _) => r,
            (None, Ok(v)) if !v.trim().is_empty() => DiscoveryRange::parse(&v)?,
            _ => DiscoveryRange::Localhost,
        };
        Ok(Network { domain_id, range })
    }

    /// A ROS 2 context on this network.
    pub fn context(&self) -> Result<Context, DdsError> {
        let mut builder = DomainParticipantBuilder::new(self.domain_id);
        if self.range == DiscoveryRange::Localhost {
            builder = builder.with_only_networks([IpAddr::V4(Ipv4Addr::LOCALHOST)]);
        }
        let participant = builder.build().map_err(|e| DdsError::Create {
            what: "the DDS participant".into(),
            source: e.into(),
        })?;
        Context::from_domain_participant(participant).map_err(|e| DdsError::Create {
            what: "the ROS 2 context".into(),
            source: e.into(),
        })
    }
}

/// A DDS failure.
#[derive(Debug, thiserror::Error)]
pub enum DdsError {
    /// `ROS_DOMAIN_ID` is not a domain.
    #[error("ROS_DOMAIN_ID={value:?} is not a domain id (a whole number 0–{MAX_DOMAIN_ID})")]
    DomainId {
        /// The value.
        value: String,
    },
    /// `ROS_AUTOMATIC_DISCOVERY_RANGE` is not one terrastride uses.
    #[error(
        "ROS_AUTOMATIC_DISCOVERY_RANGE={value:?}: use LOCALHOST (this host, the default) or SUBNET (the local networks); OFF leaves the node nothing to discover"
    )]
    Discovery {
        /// The value.
        value: String,
    },
    /// A name that ROS 2 does not allow.
    #[error("{what}: {source}")]
    Name {
        /// Which name.
        what: String,
        /// Why.
        #[source]
        source: ros2_client::names::NameError,
    },
    /// A DDS entity could not be created.
    #[error("could not create {what}")]
    Create {
        /// Which.
        what: String,
        /// Why.
        #[source]
        source: Box<dyn std::error::Error + Send + Sync>,
    },
    /// A publish failed.
    #[error("could not publish on {topic}")]
    Publish {
        /// The topic.
        topic: String,
        /// Why.
        #[source]
        source: Box<dyn std::error::Error + Send + Sync>,
    },
    /// Waiting for messages failed.
    #[error("waiting for messages")]
    Poll(#[source] std::io::Error),
}

/// Quality of service of the input subscriptions.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum InputQos {
    /// Best effort, keep the last 1000: matches every publisher, reliable or not (ROS's
    /// sensor-data profile).
    BestEffort,
    /// Reliable, keep the last 1000: no sample lost to a reliable publisher; does not match a
    /// best-effort one.
    Reliable,
}

impl InputQos {
    fn profile(self) -> QosProfile {
        let base = QosProfile::subscription_default()
            .durability(Durability::Volatile)
            .history(History::KeepLast { depth: 1000 });
        match self {
            InputQos::BestEffort => base.reliability_best_effort(),
            InputQos::Reliable => base.reliability_reliable(WhenFull::DEFAULT),
        }
    }
}

/// The outputs' QoS: reliable, volatile, keep the last 10 (ROS's default profile).
fn output_qos() -> QosProfile {
    QosProfile::publisher_default()
        .reliability_reliable(WhenFull::DEFAULT)
        .durability(Durability::Volatile)
        .history(History::KeepLast { depth: 10 })
}

fn name(topic: &str) -> Result<Name, DdsError> {
    let t = topic.trim_start_matches('/');
    let (ns, base) = match t.rsplit_once('/') {
        Some((ns, base)) => (format!("/{ns}"), base),
        None => ("/".to_string(), t),
    };
    Name::new(&ns, base).map_err(|source| DdsError::Name {
        what: format!("topic {topic:?}"),
        source,
    })
}

/// The DDS topic of ROS 2 topic `topic` carrying `M`.
fn ros_topic<M: RosMessage>(
    node: &mut Node,
    topic: &str,
    qos: &QosProfile,
) -> Result<ros2_client::dds::rustdds::Topic, DdsError> {
    node.create_topic(
        &name(topic)?,
        MessageTypeName::new(M::PACKAGE, M::NAME),
        qos,
    )
    .map_err(|e| DdsError::Create {
        what: format!("topic {topic}"),
        source: e.into(),
    })
}

/// A typed publisher that names its topic in errors.
pub struct Out<M: Serialize> {
    topic: String,
    publisher: Publisher<M>,
}

impl<M: Serialize + RosMessage + std::fmt::Debug + Send + Sync + 'static> Out<M> {
    fn new(node: &mut Node, topic: &str, qos: QosProfile) -> Result<Self, DdsError> {
        let t = ros_topic::<M>(node, topic, &qos)?;
        let publisher =
            node.create_publisher::<M>(&t, Some(qos))
                .map_err(|e| DdsError::Create {
                    what: format!("a publisher on {topic}"),
                    source: e.into(),
                })?;
        Ok(Out {
            topic: topic.to_string(),
            publisher,
        })
    }

    /// Publish one message.
    pub fn publish(&self, m: M) -> Result<(), DdsError> {
        self.publisher.publish(m).map_err(|e| DdsError::Publish {
            topic: self.topic.clone(),
            source: Box::new(e),
        })
    }
}

/// A typed subscription.
pub struct In<M> {
    subscription: Subscription<M>,
}

impl<M: DeserializeOwned + RosMessage + 'static> In<M> {
    fn new(node: &mut Node, topic: &str, qos: QosProfile) -> Result<Self, DdsError> {
        let t = ros_topic::<M>(node, topic, &qos)?;
        let subscription =
            node.create_subscription::<M>(&t, Some(qos))
                .map_err(|e| DdsError::Create {
                    what: format!("a subscription to {topic}"),
                    source: e.into(),
                })?;
        Ok(In { subscription })
    }

    /// The next message: `Some(Ok)`, `Some(Err(()))` for one that could not be decoded (it
    /// is skipped), `None` when there is none waiting.
    pub fn take(&self) -> Option<Result<M, ()>> {
        match self.subscription.take() {
            Ok(Some((m, _))) => Some(Ok(m)),
            Ok(None) => None,
            Err(_) => Some(Err(())),
        }
    }
}

fn new_node(context: &Context, node_name: &str) -> Result<Node, DdsError> {
    let name = NodeName::new("/", node_name).map_err(|source| DdsError::Name {
        what: format!("node name {node_name:?}"),
        source,
    })?;
    context
        .new_node(name, NodeOptions::new())
        .map_err(|e| DdsError::Create {
            what: format!("node {node_name}"),
            source: e.into(),
        })
}

/// The terrain node's topics.
#[derive(Clone, Debug)]
pub struct NodeTopics {
    /// `sensor_msgs/JointState` in.
    pub joint_states: String,
    /// `nav_msgs/Odometry` in (none: not subscribed).
    pub odometry: Option<String>,
    /// `sensor_msgs/BatteryState` in.
    pub battery: Option<String>,
    /// `terrastride_msgs/TerrainCharacteristics` out.
    pub characteristics: String,
    /// `terrastride_msgs/GaitParameters` out.
    pub gait: String,
    /// `diagnostic_msgs/DiagnosticArray` out.
    pub diagnostics: String,
}

impl Default for NodeTopics {
    fn default() -> Self {
        NodeTopics {
            joint_states: "/joint_states".into(),
            odometry: Some("/odom".into()),
            battery: Some("/battery_state".into()),
            characteristics: "/terrastride/characteristics".into(),
            gait: "/terrastride/gait".into(),
            diagnostics: "/diagnostics".into(),
        }
    }
}

/// What the loop tells its caller as it runs.
#[derive(Debug)]
pub enum NodeEvent<'a> {
    /// A cycle closed and was published; `latency` from the receipt of the message that
    /// closed it to the end of its publishing.
    Cycle {
        /// What was published.
        output: &'a NodeOutput,
        /// Receipt → published.
        latency: Duration,
    },
    /// A recommendation held back from a cycle's leg starts was published.
    Gait(&'a GaitParameters),
    /// The joint states stopped.
    Silence(&'a Silence),
}

/// Run the terrain node on `network` until `stop()` says so (a signal arrived), or,
/// with `max_cycles`, until that many cycles were published.
pub fn run_node(
    mut node: TerrainNode,
    network: &Network,
    topics: &NodeTopics,
    qos: InputQos,
    stop: impl Fn() -> bool,
    max_cycles: Option<u64>,
    mut on_event: impl FnMut(NodeEvent<'_>),
) -> Result<NodeCounters, DdsError> {
    let context = network.context()?;
    let mut ros = new_node(&context, "terrastride")?;
    let input = qos.profile();
    let mut joint_states = In::<JointState>::new(&mut ros, &topics.joint_states, input.clone())?;
    let mut odometry = topics
        .odometry
        .as_deref()
        .map(|t| In::<Odometry>::new(&mut ros, t, input.clone()))
        .transpose()?;
    let mut battery = topics
        .battery
        .as_deref()
        .map(|t| In::<BatteryState>::new(&mut ros, t, input.clone()))
        .transpose()?;
    let characteristics =
        Out::<TerrainCharacteristics>::new(&mut ros, &topics.characteristics, output_qos())?;
    let gait = Out::<GaitParameters>::new(&mut ros, &topics.gait, output_qos())?;
    let diagnostics = Out::<DiagnosticArray>::new(&mut ros, &topics.diagnostics, output_qos())?;

    let mut poll = Poll::new().map_err(DdsError::Poll)?;
    let registry = poll.registry();
    registry
        .register(&mut joint_states.subscription, Token(0), Interest::READABLE)
        .map_err(DdsError::Poll)?;
    if let Some(o) = odometry.as_mut() {
        registry
            .register(&mut o.subscription, Token(1), Interest::READABLE)
            .map_err(DdsError::Poll)?;
    }
    if let Some(b) = battery.as_mut() {
        registry
            .register(&mut b.subscription, Token(2), Interest::READABLE)
            .map_err(DdsError::Poll)?;
    }
    let mut events = Events::with_capacity(16);
    let epoch = Instant::now();
    let mut outputs = Vec::new();
    let publish = |o: &NodeOutput| -> Result<(), DdsError> {
        characteristics.publish(o.characteristics.clone())?;
        if let Some(g) = &o.gait {
            gait.publish(g.clone())?;
        }
        diagnostics.publish(o.diagnostics.clone())
    };
    while !stop() {
        // Edge-triggered readiness, and a timeout so that silence and `stop` are seen.
        poll.poll(&mut events, Some(Duration::from_millis(20)))
            .or_else(|e| {
                if e.kind() == std::io::ErrorKind::Interrupted {
                    Ok(())
                } else {
                    Err(e)
                }
            })
            .map_err(DdsError::Poll)?;
        // Side topics first, so that a cycle closed by a joint state sees its odometry and
        // current.
        while let Some(m) = odometry.as_ref().and_then(In::take) {
            match m {
                Ok(m) => node.odometry(&m),
                Err(()) => node.malformed(),
            }
        }
        while let Some(m) = battery.as_ref().and_then(In::take) {
            match m {
                Ok(m) => node.battery(&m),
                Err(()) => node.malformed(),
            }
        }
        while let Some(m) = joint_states.take() {
            let received = Instant::now();
            match m {
                Ok(m) => node.joint_state(&m, (received - epoch).as_secs_f64(), &mut outputs),
                Err(()) => node.malformed(),
            }
            for o in outputs.drain(..) {
                publish(&o)?;
                on_event(NodeEvent::Cycle {
                    output: &o,
                    latency: received.elapsed(),
                });
            }
            for g in node.take_due_gaits() {
                gait.publish(g.clone())?;
                on_event(NodeEvent::Gait(&g));
            }
            if max_cycles.is_some_and(|m| node.counters().cycles >= m) {
                return Ok(node.counters());
            }
        }
        if let Some(s) = node.idle(epoch.elapsed().as_secs_f64()) {
            if let Some(g) = &s.gait {
                gait.publish(g.clone())?;
            }
            diagnostics.publish(s.diagnostics.clone())?;
            on_event(NodeEvent::Silence(&s));
        }
    }
    Ok(node.counters())
}

/// The simulator's topics: its state out, a recommended gait in.
pub struct SimBridge {
    _context: Context,
    _node: Node,
    /// `/joint_states`.
    pub joint_states: Out<JointState>,
    /// `/odom`.
    pub odometry: Out<Odometry>,
    /// `/battery_state`.
    pub battery: Out<BatteryState>,
    /// `/tf`.
    pub tf: Out<TfMessage>,
    /// `/clock`, with `--clock`.
    pub clock: Option<Out<Clock>>,
    /// `/terrastride/gait`, with `--follow-gait`.
    pub gait: Option<In<GaitParameters>>,
}

impl SimBridge {
    /// The simulator's publishers (and, with `follow_gait`, the gait subscription) on
    /// `network`.
    pub fn new(network: &Network, clock: bool, follow_gait: bool) -> Result<Self, DdsError> {
        let context = network.context()?;
        let mut node = new_node(&context, "terrastride_sim")?;
        // The robot's state as a driver publishes it: reliable, so that the loop's figures
        // lose nothing on one host; a best-effort subscriber matches it too.
        let state = output_qos().history(History::KeepLast { depth: 1000 });
        let joint_states = Out::new(&mut node, "/joint_states", state.clone())?;
        let odometry = Out::new(&mut node, "/odom", state.clone())?;
        let battery = Out::new(&mut node, "/battery_state", state.clone())?;
        let tf = Out::new(&mut node, "/tf", state.clone())?;
        let clock = clock
            .then(|| Out::new(&mut node, "/clock", output_qos()))
            .transpose()?;
        let gait = follow_gait
            .then(|| In::new(&mut node, "/terrastride/gait", output_qos()))
            .transpose()?;
        Ok(SimBridge {
            _context: context,
            _node: node,
            joint_states,
            odometry,
            battery,
            tf,
            clock,
            gait,
        })
    }

    /// The newest gait received since the last call, if any (older ones are superseded).
    pub fn latest_gait(&self) -> Option<GaitParameters> {
        let sub = self.gait.as_ref()?;
        let mut latest = None;
        while let Some(m) = sub.take() {
            if let Ok(m) = m {
                latest = Some(m);
            }
        }
        latest
    }
}
