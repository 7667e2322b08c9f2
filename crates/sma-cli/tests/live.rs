//! `--live`: a WebSocket client of its own (tokio-tungstenite, speaking
//! `foxglove.websocket.v1` as the Foxglove app does) subscribes to a real
//! `sma` process and decodes what it gets against the advertised schemas;
//! a second client that never reads must cost the session nothing but the
//! messages it is counted as dropping.

mod common;

use std::collections::BTreeMap;
use std::io::BufRead;
use std::net::SocketAddr;
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;

use common::foxglove::{Received, connect, read_all};
use tokio::net::TcpStream;
use tokio_tungstenite::tungstenite::client::IntoClientRequest;

fn workdir(name: &str) -> common::Scratch {
    common::workdir("live", name)
}

/// A running `sma` whose standard error is read line by line.
struct Session {
    child: Child,
    lines: mpsc::Receiver<String>,
    stderr: Vec<String>,
}

impl Session {
    fn start(dir: &Path, args: &[&str]) -> Self {
        let mut child = Command::new(env!("CARGO_BIN_EXE_sma"))
            .current_dir(dir)
            .args(args)
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .expect("sma starts");
        let stderr = child.stderr.take().expect("stderr");
        let (tx, lines) = mpsc::channel();
        std::thread::spawn(move || {
            for line in std::io::BufReader::new(stderr).lines() {
                let Ok(line) = line else { break };
                if tx.send(line).is_err() {
                    break;
                }
            }
        });
        Self {
            child,
            lines,
            stderr: Vec::new(),
        }
    }

    /// The address of the "live: serving on ws://ADDR; ..." line.
    fn address(&mut self) -> SocketAddr {
        loop {
            let line = self
                .lines
                .recv()
                .unwrap_or_else(|_| panic!("sma ended before serving: {}", self.stderr.join("\n")));
            self.stderr.push(line.clone());
            if let Some(rest) = line.strip_prefix("live: serving on ws://") {
                let addr = rest.split(';').next().expect("address");
                assert!(
                    line.contains(
                        "https://app.foxglove.dev?ds=foxglove-websocket&ds.url=ws%3A%2F%2F"
                    ),
                    "{line}"
                );
                return addr.parse().expect("a socket address");
            }
        }
    }

    /// Waits for the end; its standard error, whole.
    fn finish(mut self) -> Vec<String> {
        let status = self.child.wait().expect("sma ends");
        self.stderr.extend(self.lines.iter());
        assert!(status.success(), "sma failed: {}", self.stderr.join("\n"));
        self.stderr
    }
}

/// The log's messages in order, and its schemas by topic.
fn logged(
    path: &Path,
) -> (
    Vec<Received>,
    BTreeMap<String, serde_json::Value>,
    mcap::Summary,
    Vec<u8>,
) {
    let bytes = std::fs::read(path).expect("log");
    let summary = mcap::Summary::read(&bytes).expect("mcap").expect("summary");
    let schemas = summary
        .channels
        .values()
        .map(|c| {
            let s = c.schema.as_ref().expect("schema");
            (
                c.topic.clone(),
                serde_json::from_slice(&s.data).expect("JSON"),
            )
        })
        .collect();
    let messages = mcap::MessageStream::new(&bytes)
        .expect("readable")
        .map(|m| {
            let m = m.expect("message");
            (m.channel.topic.clone(), m.log_time, m.data.to_vec())
        })
        .collect();
    (messages, schemas, summary, bytes)
}

/// (sent, dropped, thinned) the end-of-session line gives for `peer`.
fn reported(stderr: &[String], peer: SocketAddr) -> (u64, u64, u64) {
    let line = stderr
        .iter()
        .find(|l| l.starts_with("live: ") && l.contains(" client(s) on "))
        .unwrap_or_else(|| panic!("no live report: {}", stderr.join("\n")));
    let part = line
        .split("; ")
        .find(|p| p.starts_with(&format!("{peer} got ")))
        .unwrap_or_else(|| panic!("{peer} not in {line}"));
    let words: Vec<&str> = part.split([' ', ',']).filter(|w| !w.is_empty()).collect();
    assert_eq!(
        (words[1], words[3], words[5]),
        ("got", "dropped", "thinned")
    );
    (
        words[2].parse().unwrap(),
        words[4].parse().unwrap(),
        words[6].parse().unwrap(),
    )
}

/// `sub` is `all` in order with some left out.
fn is_subsequence(sub: &[Received], all: &[Received]) -> bool {
    let mut it = all.iter();
    sub.iter().all(|m| it.any(|a| a == m))
}

fn runtime() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .expect("runtime")
}

/// A client stalled for the whole session (it never reads, from its first
/// message to the end): the longest stall there is, so the case of 60 s
/// (docs/benchmarks.md measures it by hand) is within it. The session's
/// side is the same at any second of a stall: the client's queue and
/// sockets are full, each message more is a counted drop.
#[test]
fn a_reader_gets_the_logs_messages_and_a_stuck_client_only_drops_its_own() {
    let dir = workdir("sim");
    // 4 holds of 30 s sampled every ms: 120,000 samples, far more than a
    // client that never reads can buffer (its queue and both sockets);
    // every one of them offered to the clients (no rate).
    let mut session = Session::start(
        &dir,
        &common::words(
            "sim --voltages 0,2.8,1.2,0 --hold 30 --sample 0.001 --log s.mcap \
             --live 127.0.0.1:0 --live-wait 2 --live-rate 0",
        ),
    );
    let addr = session.address();
    let rt = runtime();
    let (stuck, reader, got) = rt.block_on(async {
        // A 4 KiB receive buffer, then never read.
        let stuck = connect(addr, Some(4096)).await;
        let mut reader = connect(addr, None).await;
        let got = read_all(&mut reader).await;
        (stuck, reader.local, got)
    });
    let stderr = session.finish();
    drop(stuck.ws);
    let (messages, schemas, summary, bytes) = logged(&dir.join("s.mcap"));
    for (topic, schema) in stuck.channels.values() {
        assert_eq!(
            &schemas[topic], schema,
            "{topic}: advertised = logged schema"
        );
    }
    assert!(messages.len() > 120_000, "every sample logged");
    // The reader: what it got is the log's messages, in order, with their
    // log times; what it did not get is counted.
    let (sent, dropped, thinned) = reported(&stderr, reader);
    assert_eq!(thinned, 0, "--live-rate 0 thins nothing");
    assert_eq!(got.len() as u64, sent, "{}", stderr.join("\n"));
    assert_eq!(sent + dropped, messages.len() as u64);
    assert!(
        is_subsequence(&got, &messages),
        "the reader's messages are the log's"
    );
    assert!(got.iter().any(|m| m.0 == "/sma/samples"));
    // The stuck client lost most of it, counted; the session did not wait.
    let (stuck_sent, stuck_dropped, _) = reported(&stderr, stuck.local);
    assert!(stuck_dropped > 0, "{}", stderr.join("\n"));
    assert_eq!(stuck_sent + stuck_dropped, messages.len() as u64);
    // The log says so too.
    let index = summary
        .metadata_indexes
        .iter()
        .find(|m| m.name == "live")
        .expect("a live metadata record");
    let live = mcap::read::metadata(&bytes, index)
        .expect("metadata")
        .metadata;
    assert_eq!(live["clients"], "2");
    assert_eq!(live["dropped"], (dropped + stuck_dropped).to_string());
    assert_eq!(
        (live["thinned"].as_str(), live["rate"].as_str()),
        ("0", "0")
    );
}

/// Over its rate a topic is thinned for the viewer, counted for each
/// client; the log still has every message. At 10 messages a second (a
/// burst of 10), 120,000 samples are thinned unless the session took
/// more than three hours.
#[test]
fn a_topic_over_its_rate_is_thinned_for_the_clients_and_counted() {
    let dir = workdir("rate");
    let mut session = Session::start(
        &dir,
        &common::words(
            "sim --voltages 0,2.8,1.2,0 --hold 30 --sample 0.001 --log s.mcap \
             --live 127.0.0.1:0 --live-wait 1 --live-rate 10",
        ),
    );
    let addr = session.address();
    let rt = runtime();
    let (local, got) = rt.block_on(async {
        let mut reader = connect(addr, None).await;
        let got = read_all(&mut reader).await;
        (reader.local, got)
    });
    let stderr = session.finish();
    let (messages, _, summary, bytes) = logged(&dir.join("s.mcap"));
    assert!(messages.len() > 120_000, "the log has every sample");
    let (sent, dropped, thinned) = reported(&stderr, local);
    assert_eq!(got.len() as u64, sent);
    assert_eq!(sent + dropped + thinned, messages.len() as u64);
    assert!(thinned > 100_000, "{}", stderr.join("\n"));
    assert!(sent >= 10, "the first second's burst at least");
    assert!(is_subsequence(&got, &messages));
    assert!(
        stderr
            .iter()
            .any(|l| l.contains("at most 10/s a topic; the log has every message")),
        "{}",
        stderr.join("\n")
    );
    let index = summary
        .metadata_indexes
        .iter()
        .find(|m| m.name == "live")
        .expect("a live metadata record");
    let live = mcap::read::metadata(&bytes, index)
        .expect("metadata")
        .metadata;
    assert_eq!(live["thinned"], thinned.to_string());
    assert_eq!(live["rate"], "10");
}

/// `sma test` with `extra` (a device, say): a client gets every message
/// of the log, on every topic (`--live-rate 0`: none thinned). One case: fewer messages than a client's
/// queue holds, so none can be dropped however slowly this test reads.
fn a_client_gets_a_test_run(name: &str, extra: &str) {
    let dir = workdir(name);
    let mut session = Session::start(
        &dir,
        &common::words(&format!(
            "test --controller inverse --goals 1.2 --initial 0.1 --initial-branch heating --tolerance 0.5 \
             --log t.mcap --quiet --live 127.0.0.1:0 --live-wait 1 --live-rate 0 {extra}"
        )),
    );
    let addr = session.address();
    let rt = runtime();
    let (local, got) = rt.block_on(async {
        let mut client = connect(addr, None).await;
        let got = read_all(&mut client).await;
        (client.local, got)
    });
    let stderr = session.finish();
    let (messages, ..) = logged(&dir.join("t.mcap"));
    assert!(
        messages.len() < 1024,
        "{} messages: more than a queue",
        messages.len()
    );
    assert_eq!(reported(&stderr, local), (messages.len() as u64, 0, 0));
    assert_eq!(
        got, messages,
        "a client that keeps up gets the log, message for message"
    );
    for topic in ["/sma/samples", "/sma/actions", "/sma/episodes", "/sma/goal"] {
        assert!(got.iter().any(|m| m.0 == topic), "{topic}");
    }
}

#[test]
fn a_test_run_serves_every_topic_of_its_log() {
    a_client_gets_a_test_run("test", "");
}

#[test]
fn a_test_run_on_a_device_serves_every_topic_of_its_log() {
    let dev = common::virtual_daq::VirtualDaq::start("1000");
    a_client_gets_a_test_run("device", &format!("--port {}", dev.port));
}

#[test]
fn a_busy_port_or_a_bad_address_is_named_before_the_session() {
    let dir = workdir("busy");
    let busy = std::net::TcpListener::bind("127.0.0.1:0").expect("a port");
    let port = busy.local_addr().unwrap().port();
    let addr = format!("127.0.0.1:{port}");
    let o = common::sma(
        &dir,
        &[
            "sim",
            "--voltages",
            "0,2",
            "--log",
            "s.mcap",
            "--live",
            &addr,
        ],
    );
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains(&format!("--live {addr}: cannot listen there")),
        "{err}"
    );
    assert!(o.stdout.is_empty(), "the session did not start");
    assert!(!dir.join("s.mcap").exists(), "no log begun");
    let o = common::sma(&dir, &["sim", "--voltages", "0,2", "--live", "127.0.0.1"]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains("'127.0.0.1'") && err.contains("--live"),
        "{err}"
    );
}

#[test]
fn a_client_without_the_subprotocol_is_refused() {
    let dir = workdir("refused");
    let mut session = Session::start(
        &dir,
        &common::words("sim --voltages 0,2 --live 127.0.0.1:0 --live-wait 1"),
    );
    let addr = session.address();
    let rt = runtime();
    rt.block_on(async {
        let stream = TcpStream::connect(addr).await.expect("connects");
        let request = format!("ws://{addr}")
            .into_client_request()
            .expect("request");
        let refused = tokio_tungstenite::client_async(request, stream).await;
        assert!(refused.is_err(), "a plain WebSocket client is refused");
        // Then a real client lets the session go on and end.
        let mut client = connect(addr, None).await;
        read_all(&mut client).await;
    });
    session.finish();
}
