//! `--live`: a session's topics served while it runs, over the Foxglove
//! WebSocket protocol (`foxglove.websocket.v1`), so the Foxglove app shows
//! it as it happens.
//!
//! The channels are the MCAP log's ([`crate::TOPICS`]): the same
//! topics, schema names, JSON Schemas and JSON messages, taken from one
//! [`crate::Message`] trait, and a message's timestamp is its log time
//! (the plant's clock), so one layout serves a live session and its log.
//!
//! The session never waits for a client, and does little for them. For
//! each message it checks that some client subscribed to the topic and that
//! the topic is under its rate (`--live-rate`, [`DEFAULT_RATE`] messages a
//! wall-clock second by default, `live/rate.rs`): if not, the message is
//! not even encoded for the clients (with `--log` it is encoded once, for
//! the log, and the same bytes are handed over). Then it appends the
//! message to an outbox, one lock and no wake-up. The server's thread
//! takes the outbox every [`TICK`] (or when [`WAKE_AT`] messages wait) and
//! does the rest: each client has a
//! queue of [`BACKLOG`] messages that a task of that thread writes to its
//! socket, in batches of up to 256 messages a flush; when a client's queue
//! is full (it reads slower than the session writes, or not at all) the
//! message is dropped and counted for that client. The frame of a message
//! is built once for every client that uses the same subscription id.
//!
//! A message thinned by the rate is counted for every client subscribed to
//! its topic, apart from those dropped; the log (`--log`) has every
//! message. At the end a client that has lost nothing is given at most
//! [`CLOSE_GRACE`] to take what is queued for it, one that has is let go at
//! once; what a client did not take counts as dropped. The counts are
//! printed and, with `--log`, written in the log's `live` metadata.
//!
//! Not the `foxglove` SDK's server: it drops a slow client's oldest
//! messages without a count anyone can read, and a count is what tells a
//! viewer that the plot is not the session (docs/architecture.md).

use std::net::{SocketAddr, ToSocketAddrs};
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::time::{Duration, Instant};

use tokio::sync::mpsc;
use tokio_tungstenite::tungstenite::{Bytes, Message as WsMessage};

use crate::Error;
use crate::messages::TOPICS;

mod rate;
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
/// Messages of one topic a wall-clock second the clients are sent at most
/// (a burst of one second's worth), unless `--live-rate` says otherwise.
pub const DEFAULT_RATE: u32 = 1000;
/// How often the server's thread takes what the session published.
pub const TICK: Duration = Duration::from_millis(10);
/// Messages in the outbox that wake the server's thread before its tick
/// (one wake-up for this many messages, so that a fast session's tick
/// does not bring more than a client's queue holds).
pub const WAKE_AT: usize = 256;
/// Messages the outbox holds; more (the server's thread had no CPU for
/// that long) are dropped, counted for each subscribed client.
const OUTBOX: usize = 1 << 16;

/// What to serve a session on: `--live ADDR --live-rate N` of the CLI,
/// `live=` of Python.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LiveOptions {
    /// The address to listen on (port 0: any free port).
    pub address: SocketAddr,
    /// Messages of each topic a wall-clock second the clients are sent at
    /// most (a burst of this many); 0: every message.
    pub rate: u32,
}

impl LiveOptions {
    /// `address` at the [`DEFAULT_RATE`].
    pub fn new(address: SocketAddr) -> Self {
        Self {
            address,
            rate: DEFAULT_RATE,
        }
    }
}

/// Parses `HOST:PORT` (a name is resolved; the first address is taken);
/// the error says why, for the caller to name where the text came from.
pub fn parse_addr(text: &str) -> Result<SocketAddr, String> {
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
    /// Messages it subscribed to and did not get because it did not keep up.
    pub dropped: u64,
    /// Messages it subscribed to that were over the topic's rate.
    pub thinned: u64,
}

/// What the clients of a session got, at its end.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct LiveReport {
    /// The address served.
    pub address: String,
    /// `--live-rate` (0: every message).
    pub rate: u32,
    /// Every client that connected, in the order they left.
    pub clients: Vec<ClientReport>,
}

impl LiveReport {
    /// Messages dropped, all clients.
    pub fn dropped(&self) -> u64 {
        self.clients.iter().map(|c| c.dropped).sum()
    }

    /// Messages thinned, all clients.
    pub fn thinned(&self) -> u64 {
        self.clients.iter().map(|c| c.thinned).sum()
    }

    /// One line for standard error.
    pub fn line(&self) -> String {
        let rate = match self.rate {
            0 => "no rate".to_string(),
            r => format!("at most {r}/s a topic; the log has every message"),
        };
        let mut text = format!(
            "live: {} client(s) on ws://{}, {} message(s) dropped, {} thinned ({rate})",
            self.clients.len(),
            self.address,
            self.dropped(),
            self.thinned(),
        );
        for c in &self.clients {
            text.push_str(&format!(
                "; {} got {}, dropped {}, thinned {}",
                c.peer, c.sent, c.dropped, c.thinned
            ));
        }
        text
    }
}

/// One topic's counts, shared by the session and the server's thread.
#[derive(Default)]
struct ChannelCounts {
    /// Clients subscribed to it.
    subscribers: AtomicUsize,
    /// Messages thinned while someone was subscribed.
    thinned: AtomicU64,
    /// Messages the outbox had no room for while someone was subscribed.
    lost: AtomicU64,
}

/// A client's subscription to a channel, with the channel's counts when
/// it began (what was thinned or lost since is the client's).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Sub {
    id: u32,
    thinned_at: u64,
    lost_at: u64,
}

/// One connected client, as the server sees it.
struct Client {
    peer: SocketAddr,
    /// Its subscription per channel (index in [`TOPICS`]).
    subscriptions: Mutex<Vec<Option<Sub>>>,
    sent: AtomicU64,
    dropped: AtomicU64,
    queued: AtomicU64,
    /// Thinned and lost on subscriptions that ended.
    thinned: AtomicU64,
    lost: AtomicU64,
}

impl Client {
    fn new(peer: SocketAddr) -> Self {
        Self {
            peer,
            subscriptions: Mutex::new(vec![None; TOPICS.len()]),
            sent: AtomicU64::new(0),
            dropped: AtomicU64::new(0),
            queued: AtomicU64::new(0),
            thinned: AtomicU64::new(0),
            lost: AtomicU64::new(0),
        }
    }

    /// Ends a subscription to the channel of `counts`: what was thinned or
    /// lost on it meanwhile becomes the client's.
    fn end(&self, sub: Sub, counts: &ChannelCounts) {
        self.thinned.fetch_add(
            counts.thinned.load(Ordering::SeqCst) - sub.thinned_at,
            Ordering::SeqCst,
        );
        self.lost.fetch_add(
            counts.lost.load(Ordering::SeqCst) - sub.lost_at,
            Ordering::SeqCst,
        );
        counts.subscribers.fetch_sub(1, Ordering::SeqCst);
    }

    /// Ends every subscription (the client left).
    fn unsubscribe_all(&self, channels: &[ChannelCounts]) {
        let mut subs = lock(&self.subscriptions);
        for (c, slot) in subs.iter_mut().enumerate() {
            if let Some(sub) = slot.take() {
                self.end(sub, &channels[c]);
            }
        }
    }

    /// What it got: what it was not sent of what was queued is dropped.
    fn report(&self, channels: &[ChannelCounts]) -> ClientReport {
        let sent = self.sent.load(Ordering::SeqCst);
        let queued = self.queued.load(Ordering::SeqCst);
        let (mut thinned, mut lost) = (
            self.thinned.load(Ordering::SeqCst),
            self.lost.load(Ordering::SeqCst),
        );
        for (sub, counts) in lock(&self.subscriptions).iter().zip(channels) {
            if let Some(sub) = sub {
                thinned += counts.thinned.load(Ordering::SeqCst) - sub.thinned_at;
                lost += counts.lost.load(Ordering::SeqCst) - sub.lost_at;
            }
        }
        ClientReport {
            peer: self.peer.to_string(),
            sent,
            dropped: self.dropped.load(Ordering::SeqCst) + lost + queued.saturating_sub(sent),
            thinned,
        }
    }
}

/// The server's side of a client: its state and its queue.
struct Entry {
    client: Arc<Client>,
    queue: mpsc::Sender<WsMessage>,
}

/// A message the session published, for the server's thread to send.
struct Published {
    channel: usize,
    log_time_ns: u64,
    json: Bytes,
}

/// What the session and the server's thread share.
struct Shared {
    clients: Mutex<Vec<Entry>>,
    left: Mutex<Vec<ClientReport>>,
    /// Per channel (index in [`TOPICS`]).
    channels: Vec<ChannelCounts>,
    /// What the session published since the server's last tick.
    outbox: Mutex<Vec<Published>>,
    /// Rung when the outbox holds [`WAKE_AT`] messages.
    more: tokio::sync::Notify,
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
    rate: u32,
    shared: Arc<Shared>,
    /// Per channel, the session's own: what passes the rate.
    buckets: Vec<rate::Bucket>,
    stop: Option<tokio::sync::watch::Sender<bool>>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl Live {
    /// Listens on `options.address` and serves the topics there, as
    /// `name` (the `serverInfo` name: `sma learn`, `sma.learn`, …). A port
    /// that cannot be had is [`Error::Listen`], naming the address.
    pub fn start(options: LiveOptions, name: &str) -> Result<Live, Error> {
        let addr = options.address;
        let listen = |source: std::io::Error| Error::Listen {
            address: addr,
            source,
        };
        let listener = std::net::TcpListener::bind(addr).map_err(listen)?;
        listener.set_nonblocking(true).map_err(listen)?;
        let address = listener.local_addr().map_err(listen)?;
        let shared = Arc::new(Shared {
            clients: Mutex::new(Vec::new()),
            left: Mutex::new(Vec::new()),
            channels: TOPICS.iter().map(|_| ChannelCounts::default()).collect(),
            outbox: Mutex::new(Vec::new()),
            more: tokio::sync::Notify::new(),
            subscribed: Mutex::new(0),
            subscribed_changed: Condvar::new(),
            hello: [server::server_info(name), server::advertise()],
        });
        let (stop, stopped) = tokio::sync::watch::channel(false);
        let thread = {
            let shared = shared.clone();
            std::thread::Builder::new()
                .name("live".into())
                .spawn(move || server::run(listener, shared, stopped))
                .map_err(|source| Error::Thread {
                    address: addr,
                    source,
                })?
        };
        Ok(Live {
            address,
            rate: options.rate,
            shared,
            buckets: vec![rate::Bucket::new(options.rate); TOPICS.len()],
            stop: Some(stop),
            thread: Some(thread),
        })
    }

    /// The address served (the port chosen when asked for port 0).
    pub fn address(&self) -> SocketAddr {
        self.address
    }

    /// Where it serves and how to watch it, one line for standard error.
    pub fn serving_line(&self) -> String {
        format!(
            "live: serving on ws://{}; open it in Foxglove: {}",
            self.address,
            app_url(self.address)
        )
    }

    /// Clients that have subscribed to something so far.
    pub fn subscribed(&self) -> usize {
        *lock(&self.shared.subscribed)
    }

    /// Blocks until `n` clients have subscribed; [`Error::Interrupted`]
    /// once `stop` is set (Ctrl-C), looked at every 100 ms.
    pub fn wait(&self, n: usize, stop: &AtomicBool) -> Result<(), Error> {
        let mut count = lock(&self.shared.subscribed);
        while *count < n {
            if stop.load(Ordering::Relaxed) {
                return Err(Error::Interrupted);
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

    /// The channel of `topic` if a message of it at `now` is for the clients:
    /// someone subscribed to it and it is under its rate (one over the rate
    /// is counted as thinned). `None`: do not even encode it for them.
    pub fn admit(&mut self, topic: &str, now: Instant) -> Option<usize> {
        let channel = TOPICS.iter().position(|t| t.topic == topic)?;
        let counts = &self.shared.channels[channel];
        if counts.subscribers.load(Ordering::Relaxed) == 0 {
            return None;
        }
        if self.buckets[channel].admit(now) {
            Some(channel)
        } else {
            // The session alone writes it: no read-modify-write needed.
            let thinned = counts.thinned.load(Ordering::Relaxed);
            counts.thinned.store(thinned + 1, Ordering::Relaxed);
            None
        }
    }

    /// Hands a message of `channel` ([`Live::admit`]) to the server's
    /// thread, which sends it to every client subscribed; never waits.
    pub fn publish(&self, channel: usize, log_time_ns: u64, json: Vec<u8>) {
        let mut outbox = lock(&self.shared.outbox);
        if outbox.len() >= OUTBOX {
            drop(outbox);
            self.shared.channels[channel]
                .lost
                .fetch_add(1, Ordering::SeqCst);
            return;
        }
        outbox.push(Published {
            channel,
            log_time_ns,
            json: Bytes::from(json),
        });
        let wake = outbox.len() == WAKE_AT;
        drop(outbox);
        if wake {
            self.shared.more.notify_one();
        }
    }

    /// Ends the session for every client: what is published is sent within
    /// [`CLOSE_GRACE`], then the connections are closed.
    pub fn finish(mut self) -> LiveReport {
        self.stop_server();
        let mut clients = std::mem::take(&mut *lock(&self.shared.left));
        // Clients whose task did not get to unregister them.
        let channels = &self.shared.channels;
        clients.extend(
            lock(&self.shared.clients)
                .drain(..)
                .map(|e| e.client.report(channels)),
        );
        LiveReport {
            address: self.address.to_string(),
            rate: self.rate,
            clients,
        }
    }

    fn stop_server(&mut self) {
        // The server's thread sends what is in the outbox, closes the
        // queues (each client task sends what is left, then closes) and
        // gives the clients their grace.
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
mod tests;
