//! `--live`: a session's topics served while it runs, over the Foxglove
//! WebSocket protocol (`foxglove.websocket.v1`), so the Foxglove app shows
//! it as it happens.
//!
//! The channels are the MCAP log's ([`crate::log::TOPICS`]): the same
//! topics, schema names, JSON Schemas and JSON messages, taken from one
//! [`crate::log::Message`] trait, and a message's timestamp is its log time
//! (the plant's clock), so one layout serves a live session and its log.
//!
//! The session never waits for a client. Each client has a queue of
//! [`BACKLOG`] messages that a task of the server's own thread writes to
//! its socket; the session only tries to put a message in it, and when the
//! queue is full (the client reads slower than the session writes, or not
//! at all) that message is dropped and counted for the client. Each
//! client's task writes what is queued in batches, one flush for up to 256
//! messages. At the end a client that has lost nothing is given at most
//! [`CLOSE_GRACE`] to take what is queued for it, one that has is let go at
//! once; what a client did not take counts as dropped. The counts are
//! printed and, with `--log`, written in the log's `live` metadata.
//!
//! Not the `foxglove` SDK's server: it drops a slow client's oldest
//! messages without a count anyone can read, and a count is what tells a
//! viewer that the plot is not the session (docs/architecture.md).

use std::net::{SocketAddr, ToSocketAddrs};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::time::Duration;

use tokio::sync::mpsc;
use tokio_tungstenite::tungstenite::Message as WsMessage;

use crate::error::CliError;
use crate::log::TOPICS;

mod server;

/// The address `--live` alone serves on (the Foxglove app's default).
pub const DEFAULT_ADDR: &str = "127.0.0.1:8765";
/// The WebSocket subprotocol.
pub const SUBPROTOCOL: &str = "foxglove.websocket.v1";
/// Messages queued for a client before the session drops its messages.
pub const BACKLOG: usize = 1024;
/// How long the end of a session waits for clients that lost nothing to
/// take what is queued for them.
pub const CLOSE_GRACE: Duration = Duration::from_secs(1);

/// `--live [ADDR]` and `--live-wait N`.
#[derive(Debug, clap::Args, Clone, Default)]
pub struct LiveArgs {
    /// Serve the session live to Foxglove (its WebSocket protocol) on ADDR,
    /// 127.0.0.1:8765 without one (port 0: any free port; the address is
    /// printed). The topics and schemas are those of `--log`. A client too
    /// slow to keep up loses messages, counted at the end; the session
    /// never waits for one.
    #[arg(long, value_name = "ADDR", num_args = 0..=1,
          default_missing_value = DEFAULT_ADDR, value_parser = parse_addr)]
    pub live: Option<SocketAddr>,
    /// With --live: before the session starts, wait until N clients have
    /// subscribed (to watch a short session from its start).
    #[arg(long, value_name = "N", requires = "live")]
    pub live_wait: Option<usize>,
}

/// Parses `HOST:PORT` (a name is resolved; the first address is taken).
fn parse_addr(text: &str) -> Result<SocketAddr, String> {
    text.to_socket_addrs()
        .map_err(|e| format!("not a HOST:PORT address to listen on ({e})"))?
        .next()
        .ok_or_else(|| "the name resolves to no address".to_string())
}

/// What one client got of the session.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct ClientReport {
    /// The client's address.
    pub peer: String,
    /// Messages written to its socket.
    pub sent: u64,
    /// Messages it subscribed to and did not get.
    pub dropped: u64,
}

/// What the clients of a session got, at its end.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct LiveReport {
    /// The address served.
    pub address: String,
    /// Every client that connected, in the order they left.
    pub clients: Vec<ClientReport>,
}

impl LiveReport {
    /// Messages dropped, all clients.
    pub fn dropped(&self) -> u64 {
        self.clients.iter().map(|c| c.dropped).sum()
    }

    /// One line for standard error.
    pub fn line(&self) -> String {
        let mut text = format!(
            "live: {} client(s) on ws://{}, {} message(s) dropped",
            self.clients.len(),
            self.address,
            self.dropped()
        );
        for c in &self.clients {
            text.push_str(&format!(
                "; {} got {}, dropped {}",
                c.peer, c.sent, c.dropped
            ));
        }
        text
    }
}

/// One connected client, as the session sees it.
struct Client {
    peer: SocketAddr,
    /// Subscription id per channel (index in [`TOPICS`]).
    subscriptions: Mutex<Vec<Option<u32>>>,
    sent: AtomicU64,
    dropped: AtomicU64,
    queued: AtomicU64,
}

impl Client {
    fn new(peer: SocketAddr) -> Self {
        Self {
            peer,
            subscriptions: Mutex::new(vec![None; TOPICS.len()]),
            sent: AtomicU64::new(0),
            dropped: AtomicU64::new(0),
            queued: AtomicU64::new(0),
        }
    }

    /// What it got: what it was not sent of what was queued is dropped.
    fn report(&self) -> ClientReport {
        let sent = self.sent.load(Ordering::SeqCst);
        let queued = self.queued.load(Ordering::SeqCst);
        ClientReport {
            peer: self.peer.to_string(),
            sent,
            dropped: self.dropped.load(Ordering::SeqCst) + queued.saturating_sub(sent),
        }
    }
}

/// The session's side of a client: its state and its queue.
struct Entry {
    client: Arc<Client>,
    queue: mpsc::Sender<WsMessage>,
}

/// What the session and the server's thread share.
struct Shared {
    clients: Mutex<Vec<Entry>>,
    left: Mutex<Vec<ClientReport>>,
    /// Clients that have subscribed to something, for `--live-wait`.
    subscribed: Mutex<usize>,
    subscribed_changed: Condvar,
    /// `serverInfo` and `advertise`, sent to each client first.
    hello: [String; 2],
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    // A panicked server task leaves counts that are still counts.
    m.lock().unwrap_or_else(|e| e.into_inner())
}

/// The live server of one session.
pub struct Live {
    address: SocketAddr,
    shared: Arc<Shared>,
    stop: Option<tokio::sync::watch::Sender<bool>>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl Live {
    /// Listens on `--live`'s address (if given) and says where on standard
    /// error; with `--live-wait N`, returns once N clients subscribed. A
    /// port that cannot be had is an error naming the flag and address.
    pub fn start(args: &LiveArgs, command: &str) -> Result<Option<Live>, CliError> {
        let Some(addr) = args.live else {
            return Ok(None);
        };
        let flag_err =
            |e: std::io::Error| CliError::Usage(format!("--live {addr}: cannot listen there: {e}"));
        let listener = std::net::TcpListener::bind(addr).map_err(flag_err)?;
        listener.set_nonblocking(true).map_err(flag_err)?;
        let address = listener.local_addr().map_err(flag_err)?;
        let shared = Arc::new(Shared {
            clients: Mutex::new(Vec::new()),
            left: Mutex::new(Vec::new()),
            subscribed: Mutex::new(0),
            subscribed_changed: Condvar::new(),
            hello: [server::server_info(command), server::advertise()],
        });
        let (stop, stopped) = tokio::sync::watch::channel(false);
        let thread = {
            let shared = shared.clone();
            std::thread::Builder::new()
                .name("live".into())
                .spawn(move || server::run(listener, shared, stopped))
                .map_err(|e| CliError::Plant(format!("--live {addr}: no server thread: {e}")))?
        };
        eprintln!(
            "live: serving on ws://{address}; open it in Foxglove: {}",
            app_url(address)
        );
        let live = Live {
            address,
            shared,
            stop: Some(stop),
            thread: Some(thread),
        };
        if let Some(n) = args.live_wait {
            live.wait(n)?;
        }
        Ok(Some(live))
    }

    /// Blocks until `n` clients have subscribed, or Ctrl-C.
    fn wait(&self, n: usize) -> Result<(), CliError> {
        eprintln!("live: waiting for {n} client(s) to subscribe (--live-wait)");
        let stop = crate::signals::stop_flag();
        let mut count = lock(&self.shared.subscribed);
        while *count < n {
            if stop.load(Ordering::Relaxed) {
                return Err(CliError::Interrupted);
            }
            count = self
                .shared
                .subscribed_changed
                .wait_timeout(count, Duration::from_millis(100))
                .unwrap_or_else(|e| e.into_inner())
                .0;
        }
        Ok(())
    }

    /// Offers a message of the channel of `topic` (JSON, as logged) to
    /// every client subscribed to it; never waits.
    pub fn publish(&self, topic: &str, log_time_ns: u64, json: &[u8]) {
        let Some(channel) = TOPICS.iter().position(|t| t.topic == topic) else {
            return;
        };
        let clients = lock(&self.shared.clients);
        for entry in clients.iter() {
            let Some(subscription) = lock(&entry.client.subscriptions)[channel] else {
                continue;
            };
            let mut frame = Vec::with_capacity(13 + json.len());
            frame.push(1); // messageData
            frame.extend_from_slice(&subscription.to_le_bytes());
            frame.extend_from_slice(&log_time_ns.to_le_bytes());
            frame.extend_from_slice(json);
            match entry.queue.try_send(WsMessage::Binary(frame.into())) {
                Ok(()) => entry.client.queued.fetch_add(1, Ordering::SeqCst),
                Err(_) => entry.client.dropped.fetch_add(1, Ordering::SeqCst),
            };
        }
    }

    /// Ends the session for every client: what is queued is sent within
    /// [`CLOSE_GRACE`], then the connections are closed.
    pub fn finish(mut self) -> LiveReport {
        self.stop_server();
        let mut clients = std::mem::take(&mut *lock(&self.shared.left));
        // Clients whose task did not get to unregister them.
        clients.extend(
            lock(&self.shared.clients)
                .drain(..)
                .map(|e| e.client.report()),
        );
        LiveReport {
            address: self.address.to_string(),
            clients,
        }
    }

    fn stop_server(&mut self) {
        // Closing the queues lets each client task send what is left, then close.
        lock(&self.shared.clients)
            .iter_mut()
            .for_each(|e| e.queue = mpsc::channel(1).0);
        if let Some(stop) = self.stop.take() {
            let _ = stop.send(true);
        }
        if let Some(thread) = self.thread.take() {
            let _ = thread.join();
        }
    }
}

impl Drop for Live {
    fn drop(&mut self) {
        self.stop_server();
    }
}

/// The Foxglove app's address that opens `address` as its data source.
pub fn app_url(address: SocketAddr) -> String {
    let mut ws = String::new();
    for c in format!("ws://{address}").chars() {
        match c {
            ':' | '/' | '[' | ']' => ws.push_str(&format!("%{:02X}", c as u32)),
            c => ws.push(c),
        }
    }
    format!("https://app.foxglove.dev?ds=foxglove-websocket&ds.url={ws}")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn addresses_parse_or_say_why() {
        assert_eq!(
            parse_addr("127.0.0.1:0").unwrap(),
            "127.0.0.1:0".parse::<SocketAddr>().unwrap()
        );
        assert!(parse_addr("127.0.0.1").unwrap_err().contains("HOST:PORT"));
        assert!(parse_addr("127.0.0.1:99999").is_err());
    }

    #[test]
    fn the_app_url_carries_the_address_encoded() {
        assert_eq!(
            app_url("127.0.0.1:8765".parse().unwrap()),
            "https://app.foxglove.dev?ds=foxglove-websocket&ds.url=ws%3A%2F%2F127.0.0.1%3A8765"
        );
        assert!(
            app_url("[::1]:8765".parse().unwrap()).ends_with("ws%3A%2F%2F%5B%3A%3A1%5D%3A8765")
        );
    }

    /// Every message path of `docs/foxglove-layout.json` names a field of a
    /// topic's schema (or is a number: a reference line), every panel of
    /// the tree is configured and every configured panel is in the tree.
    #[test]
    fn the_foxglove_layout_plots_fields_the_schemas_have() {
        let layout: serde_json::Value =
            serde_json::from_str(include_str!("../../../docs/foxglove-layout.json"))
                .expect("the layout is JSON");
        let configs = layout["configById"].as_object().expect("configById");
        let mut leaves = Vec::new();
        let mut stack = vec![&layout["layout"]];
        while let Some(node) = stack.pop() {
            match node {
                serde_json::Value::String(id) => leaves.push(id.clone()),
                node => {
                    assert!(matches!(node["direction"].as_str(), Some("row" | "column")));
                    stack.extend([&node["first"], &node["second"]]);
                }
            }
        }
        leaves.sort();
        let mut ids: Vec<String> = configs.keys().cloned().collect();
        ids.sort();
        assert_eq!(leaves, ids, "the tree's panels are the configured ones");
        let field = |path: &str| -> bool {
            let Some((topic, field)) = path.split_once('.') else {
                return false;
            };
            TOPICS
                .iter()
                .any(|t| t.topic == topic && (t.schema)()["properties"].get(field).is_some())
        };
        let mut checked = 0;
        let mut cutoff = None;
        for (id, c) in configs {
            assert!(id.starts_with("Plot!"), "{id}");
            let x = c["xAxisVal"].as_str().expect("xAxisVal");
            assert!(matches!(x, "timestamp" | "custom"), "{id}: {x}");
            if x == "custom" {
                let path = c["xAxisPath"]["value"].as_str().expect("xAxisPath");
                assert!(field(path), "{id}: x axis {path}");
            }
            for p in c["paths"].as_array().expect("paths") {
                let value = p["value"].as_str().expect("value");
                assert_eq!(p["timestampMethod"], "receiveTime", "{id}: log time");
                assert_eq!(p["enabled"], true);
                if let Ok(v) = value.parse::<f64>() {
                    cutoff = Some(v);
                } else {
                    assert!(field(value), "{id}: {value} is no field of a topic");
                }
                checked += 1;
            }
        }
        assert!(checked >= 10, "{checked} paths");
        assert!(!field("/sma/samples.no_such_field") && !field("/sma/nothing.t_s"));
        assert_eq!(
            cutoff,
            Some(sma_session::config::Safety::default().max_temperature_c),
            "the cutoff line is the default [safety] max_temperature_c"
        );
    }

    #[test]
    fn undelivered_queued_messages_count_as_dropped() {
        let c = Client::new("127.0.0.1:1".parse().unwrap());
        c.queued.store(10, Ordering::SeqCst);
        c.sent.store(7, Ordering::SeqCst);
        c.dropped.store(5, Ordering::SeqCst);
        let r = c.report();
        assert_eq!((r.sent, r.dropped), (7, 8));
    }
}
