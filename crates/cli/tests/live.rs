//! `--live` serves the streams on Foxglove's WebSocket protocol (subprotocol
//! `foxglove.sdk.v1`), from the same channels that `--record` writes to MCAP. Built with
//! `cargo test --workspace --features terrastride/live --test live`.
#![cfg(feature = "live")]

use std::collections::BTreeMap;
use std::io::{BufRead, BufReader};
use std::net::TcpStream;
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::Duration;

use tungstenite::client::IntoClientRequest;
use tungstenite::{Message, WebSocket};

mod common;
use common::{temp_file, walk};

/// Every wait below is a failure guard, not a timing assertion.
const GUARD: Duration = Duration::from_secs(180);

/// The server process; killed if the test fails before it exits.
struct Server {
    child: Child,
    stderr: mpsc::Receiver<String>,
}

impl Drop for Server {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

impl Server {
    fn start(args: &[&str]) -> (Server, String) {
        let mut child = Command::new(env!("CARGO_BIN_EXE_terrastride"))
            .args(args)
            .args(["--live", "--live-port", "0", "--live-wait"])
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .expect("run terrastride");
        let (tx, rx) = mpsc::channel();
        let err = child.stderr.take().unwrap();
        std::thread::spawn(move || {
            for line in BufReader::new(err).lines() {
                let Ok(line) = line else { break };
                if tx.send(line).is_err() {
                    break;
                }
            }
        });
        let server = Server { child, stderr: rx };
        // It prints the address it bound (port 0: a free one) before waiting for a client.
        let url = loop {
            let line = server
                .stderr
                .recv_timeout(GUARD)
                .expect("terrastride printed no live address");
            if let Some(i) = line.find("ws://") {
                let url: String = line[i..]
                    .chars()
                    .take_while(|c| !c.is_whitespace())
                    .collect();
                break url;
            }
        };
        (server, url)
    }

    /// Wait for the run to end; its stderr.
    fn finish(mut self) -> String {
        let mut lines = Vec::new();
        while let Ok(l) = self.stderr.recv_timeout(GUARD) {
            lines.push(l);
        }
        let status = self.child.wait().unwrap();
        let err = lines.join("\n");
        assert!(status.success(), "{err}");
        err
    }
}

type Client = WebSocket<TcpStream>;

fn connect(url: &str) -> Client {
    let addr = url.trim_start_matches("ws://");
    let tcp = TcpStream::connect(addr).unwrap();
    tcp.set_read_timeout(Some(GUARD)).unwrap();
    let mut req = url.into_client_request().unwrap();
    req.headers_mut()
        .insert("sec-websocket-protocol", "foxglove.sdk.v1".parse().unwrap());
    let (ws, response) = tungstenite::client(req, tcp).unwrap();
    assert_eq!(
        response.headers()["sec-websocket-protocol"],
        "foxglove.sdk.v1"
    );
    ws
}

enum Frame {
    Json(serde_json::Value),
    /// A `messageData` frame: subscription id, log time, payload.
    Data(u32, u64, Vec<u8>),
}

fn next(ws: &mut Client) -> Frame {
    loop {
        match ws.read().expect("no message from the live server") {
            Message::Text(t) => return Frame::Json(serde_json::from_str(&t).unwrap()),
            Message::Binary(b) if b.first() == Some(&1) && b.len() >= 13 => {
                let id = u32::from_le_bytes(b[1..5].try_into().unwrap());
                let t = u64::from_le_bytes(b[5..13].try_into().unwrap());
                return Frame::Data(id, t, b[13..].to_vec());
            }
            _ => {}
        }
    }
}

/// Topic → channel id, from `advertise` messages, until every one of `topics` is advertised.
fn advertised(ws: &mut Client, topics: &[&str]) -> BTreeMap<String, u64> {
    let mut channels = BTreeMap::new();
    while !topics.iter().all(|t| channels.contains_key(*t)) {
        if let Frame::Json(m) = next(ws)
            && m["op"] == "advertise"
        {
            for c in m["channels"].as_array().unwrap() {
                channels.insert(
                    c["topic"].as_str().unwrap().to_string(),
                    c["id"].as_u64().unwrap(),
                );
            }
        }
    }
    channels
}

fn subscribe(ws: &mut Client, id: u32, channel: u64) {
    let m =
        serde_json::json!({"op": "subscribe", "subscriptions": [{"id": id, "channelId": channel}]});
    ws.send(Message::text(m.to_string())).unwrap();
}

#[test]
fn live_walk_serves_the_recorded_streams_to_a_foxglove_client() {
    let log = temp_file("live-walk.mcap");
    let (server, url) = Server::start(&walk("2", &["--record", log.to_str().unwrap()]));
    assert!(url.starts_with("ws://127.0.0.1:"), "{url}");
    let mut ws = connect(&url);
    let channels = advertised(&mut ws, &common::TOPICS);
    // The servo stream first: its subscription starts the walk (--live-wait), so it gets
    // every tick; then the frame transforms.
    subscribe(&mut ws, 1, channels["/telemetry/servo"]);
    subscribe(&mut ws, 2, channels["/tf"]);
    let mut servo: Vec<(u64, Vec<u8>)> = Vec::new();
    let mut tf = 0;
    while servo.len() < 100 || tf == 0 {
        match next(&mut ws) {
            Frame::Data(1, t, payload) => {
                let m: serde_json::Value = serde_json::from_slice(&payload).unwrap();
                assert!(m["samples"].is_array() && m["now_s"].is_f64(), "{m}");
                assert_eq!(
                    m["tick"].as_u64(),
                    Some(servo.len() as u64),
                    "ticks from the first"
                );
                servo.push((t, payload));
            }
            Frame::Data(2, _, payload) => {
                // foxglove.FrameTransforms (protobuf): the robot's frames by name.
                let has = |s: &[u8]| payload.windows(s.len()).any(|w| w == s);
                assert!(has(b"world") && has(b"base_link") && has(b"_foot"));
                tf += 1;
            }
            Frame::Data(id, ..) => panic!("data for subscription {id}, never made"),
            Frame::Json(_) => {}
        }
    }
    assert!(servo.iter().any(|(_, p)| p.len() > 100), "no servo samples");
    drop(ws);
    let err = server.finish();
    assert!(err.contains("recorded"), "{err}");

    // The MCAP file got the same messages: one Recorder, both sinks.
    let bytes = std::fs::read(&log).unwrap();
    let recorded: Vec<(u64, Vec<u8>)> = mcap::MessageStream::new(&bytes)
        .unwrap()
        .map(|m| m.unwrap())
        .filter(|m| m.channel.topic == "/telemetry/servo")
        .map(|m| (m.log_time, m.data.to_vec()))
        .collect();
    assert!(recorded.len() >= 190, "{} ticks recorded", recorded.len());
    assert_eq!(&recorded[..servo.len()], &servo[..]);
    std::fs::remove_file(&log).ok();
}

#[test]
fn live_characterise_announces_every_trial() {
    let (server, url) = Server::start(&[
        "characterise",
        "--terrain",
        "mulch",
        "--leg-heights",
        "25",
        "--strides",
        "150",
        "--cycles",
        "2",
        "--live-fast",
    ]);
    let mut ws = connect(&url);
    let channels = advertised(
        &mut ws,
        &[
            "/terrastride/trial",
            "/terrastride/trial_result",
            "/gait/cycle",
        ],
    );
    subscribe(&mut ws, 1, channels["/terrastride/trial"]);
    subscribe(&mut ws, 2, channels["/terrastride/trial_result"]);
    let mut trials = Vec::new();
    let mut results = 0;
    // Trial 1 starts after trial 0's result; the last result may be cut off when the run
    // ends and the server stops, so it is not waited for.
    while trials.len() < 2 {
        match next(&mut ws) {
            Frame::Data(1, _, p) => {
                let m: serde_json::Value = serde_json::from_slice(&p).unwrap();
                let g = &m["trial"]["params"];
                trials.push((
                    m["trial"]["index"].as_u64().unwrap(),
                    (g["leg_height_m"].as_f64().unwrap() * 1e3).round(),
                    (g["stride_m"].as_f64().unwrap() * 1e3).round(),
                ));
            }
            Frame::Data(2, _, p) => {
                let m: serde_json::Value = serde_json::from_slice(&p).unwrap();
                assert!(m["report"]["window"]["cost_of_transport"].is_f64(), "{m}");
                results += 1;
            }
            _ => {}
        }
    }
    assert_eq!(trials, [(0, 25.0, 120.0), (1, 30.0, 150.0)]);
    assert!(results >= 1, "trial 0's result came before trial 1 started");
    drop(ws);
    server.finish();
}
