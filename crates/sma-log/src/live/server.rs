//! The server's thread: accepts clients, speaks `foxglove.websocket.v1`
//! with each (serverInfo, advertise, subscribe, unsubscribe, messageData)
//! and writes each client's queue to its socket.

use std::net::SocketAddr;
use std::sync::Arc;
use std::sync::atomic::Ordering;

use futures_util::{SinkExt, StreamExt};
use tokio::net::TcpStream;
use tokio::sync::mpsc;
use tokio_tungstenite::tungstenite::handshake::server::{ErrorResponse, Request, Response};
use tokio_tungstenite::tungstenite::http::{HeaderValue, StatusCode};
use tokio_tungstenite::tungstenite::{Bytes, Message as WsMessage};

use super::{BACKLOG, CLOSE_GRACE, Client, Entry, SUBPROTOCOL, Shared, Sub, TICK, lock};
use crate::messages::TOPICS;

/// Serves until `stopped`, taking the session's outbox every [`TICK`] or
/// when it rings;
/// then sends what is left in it, closes the queues and gives the clients
/// that lost nothing so far [`CLOSE_GRACE`] to take what is queued for
/// them; a client that already lost messages (it does not keep up, or
/// reads nothing) is let go at once, so it cannot hold up the end either.
pub(super) fn run(
    listener: std::net::TcpListener,
    shared: Arc<Shared>,
    mut stopped: tokio::sync::watch::Receiver<bool>,
) {
    let Ok(runtime) = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
    else {
        return;
    };
    runtime.block_on(async move {
        let Ok(listener) = tokio::net::TcpListener::from_std(listener) else {
            return;
        };
        let mut clients = tokio::task::JoinSet::new();
        // The clients learn of the end only once the last of the outbox is
        // theirs (queued or counted), so that none leaves before it.
        let (end, ended) = tokio::sync::watch::channel(false);
        let mut tick = tokio::time::interval(TICK);
        tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
        loop {
            tokio::select! {
                accepted = listener.accept() => {
                    if let Ok((stream, peer)) = accepted {
                        clients.spawn(serve(stream, peer, shared.clone(), ended.clone()));
                    }
                }
                _ = tick.tick() => fan_out(&shared),
                () = shared.more.notified() => fan_out(&shared),
                _ = stopped.changed() => break,
            }
        }
        drop(listener);
        fan_out(&shared);
        // Closing the queues lets each client task send what is left, then close.
        lock(&shared.clients)
            .iter_mut()
            .for_each(|e| e.queue = mpsc::channel(1).0);
        let _ = end.send(true);
        let _ = tokio::time::timeout(CLOSE_GRACE, async {
            while clients.join_next().await.is_some() {}
        })
        .await;
        // Dropping the set aborts the clients that did not take their queue.
    });
}

/// Offers what the session published since the last tick to each client
/// subscribed to its channel: queued, or dropped and counted when the
/// client's queue is full. A message's frame is built once for all the
/// clients that gave its channel the same subscription id.
fn fan_out(shared: &Shared) {
    let published = std::mem::take(&mut *lock(&shared.outbox));
    if published.is_empty() {
        return;
    }
    let clients = lock(&shared.clients);
    let subscriptions: Vec<Vec<Option<u32>>> = clients
        .iter()
        .map(|e| {
            let subs = lock(&e.client.subscriptions);
            subs.iter().map(|s| s.map(|s| s.id)).collect()
        })
        .collect();
    let mut frames: Vec<(u32, Bytes)> = Vec::with_capacity(clients.len());
    for m in published {
        frames.clear();
        for (entry, subs) in clients.iter().zip(&subscriptions) {
            let Some(id) = subs[m.channel] else { continue };
            let frame = match frames.iter().find(|(i, _)| *i == id) {
                Some((_, f)) => f.clone(),
                None => {
                    let f = frame(id, m.log_time_ns, &m.json);
                    frames.push((id, f.clone()));
                    f
                }
            };
            match entry.queue.try_send(WsMessage::Binary(frame)) {
                Ok(()) => entry.client.queued.fetch_add(1, Ordering::SeqCst),
                Err(_) => entry.client.dropped.fetch_add(1, Ordering::SeqCst),
            };
        }
    }
}

/// A `messageData` frame: opcode 1, subscription id, log time, the JSON.
fn frame(subscription: u32, log_time_ns: u64, json: &[u8]) -> Bytes {
    let mut frame = Vec::with_capacity(13 + json.len());
    frame.push(1);
    frame.extend_from_slice(&subscription.to_le_bytes());
    frame.extend_from_slice(&log_time_ns.to_le_bytes());
    frame.extend_from_slice(json);
    frame.into()
}

/// Takes a client that offers the subprotocol; refuses any other.
#[allow(clippy::result_large_err)] // the handshake callback's type
fn select_subprotocol(
    request: &Request,
    mut response: Response,
) -> Result<Response, ErrorResponse> {
    let offered = request
        .headers()
        .get_all("Sec-WebSocket-Protocol")
        .iter()
        .filter_map(|v| v.to_str().ok())
        .flat_map(|v| v.split(','))
        .any(|p| p.trim() == SUBPROTOCOL);
    if !offered {
        let mut refusal = ErrorResponse::new(Some(format!(
            "this server speaks the WebSocket subprotocol {SUBPROTOCOL} only"
        )));
        *refusal.status_mut() = StatusCode::BAD_REQUEST;
        return Err(refusal);
    }
    response.headers_mut().insert(
        "Sec-WebSocket-Protocol",
        HeaderValue::from_static(SUBPROTOCOL),
    );
    Ok(response)
}

/// One client, from handshake to close.
async fn serve(
    stream: TcpStream,
    peer: SocketAddr,
    shared: Arc<Shared>,
    mut stopped: tokio::sync::watch::Receiver<bool>,
) {
    let _ = stream.set_nodelay(true);
    let Ok(ws) = tokio_tungstenite::accept_hdr_async(stream, select_subprotocol).await else {
        return;
    };
    let (mut sink, mut incoming) = ws.split();
    for text in &shared.hello {
        if sink.send(WsMessage::text(text.clone())).await.is_err() {
            return;
        }
    }
    let client = Arc::new(Client::new(peer));
    let (queue, mut frames) = mpsc::channel(BACKLOG);
    lock(&shared.clients).push(Entry {
        client: client.clone(),
        queue,
    });
    let mut subscribed = false;
    loop {
        tokio::select! {
            frame = frames.recv() => match frame {
                Some(frame) => {
                    let sent = tokio::select! {
                        sent = write_batch(&mut sink, frame, &mut frames) => sent,
                        () = let_go(&mut stopped, &client) => None,
                    };
                    let Some(sent) = sent else { break };
                    client.sent.fetch_add(sent, Ordering::SeqCst);
                }
                // The session ended: everything queued was sent.
                None => {
                    let _ = sink.close().await;
                    break;
                }
            },
            message = incoming.next() => match message {
                Some(Ok(WsMessage::Text(text))) => {
                    if request(&shared, &client, &text) && !subscribed {
                        subscribed = true;
                        *lock(&shared.subscribed) += 1;
                        shared.subscribed_changed.notify_all();
                    }
                }
                Some(Ok(WsMessage::Close(_)) | Err(_)) | None => break,
                Some(Ok(_)) => {}
            },
        }
    }
    lock(&shared.clients).retain(|e| !Arc::ptr_eq(&e.client, &client));
    client.unsubscribe_all(&shared.channels);
    lock(&shared.left).push(client.report(&shared.channels));
}

/// Resolves once the session has ended if `client` has lost messages:
/// what is queued for it then counts as dropped rather than wait for it.
async fn let_go(stopped: &mut tokio::sync::watch::Receiver<bool>, client: &Client) {
    loop {
        if *stopped.borrow() && client.dropped.load(Ordering::SeqCst) > 0 {
            return;
        }
        if stopped.changed().await.is_err() {
            // The session's side is gone: it ended (checked once more above).
            if client.dropped.load(Ordering::SeqCst) > 0 {
                return;
            }
            std::future::pending::<()>().await;
        }
    }
}

/// Frames written to a socket at a time, at most.
const BATCH: u64 = 256;

/// Writes `first` and what else is queued (up to [`BATCH`]) with one
/// flush: one system call for many messages, not one each. The count
/// written, or `None` if the client is gone.
async fn write_batch<S>(
    sink: &mut S,
    first: WsMessage,
    frames: &mut mpsc::Receiver<WsMessage>,
) -> Option<u64>
where
    S: futures_util::Sink<WsMessage> + Unpin,
{
    sink.feed(first).await.ok()?;
    let mut written = 1;
    while written < BATCH {
        let Ok(frame) = frames.try_recv() else { break };
        sink.feed(frame).await.ok()?;
        written += 1;
    }
    sink.flush().await.ok()?;
    Some(written)
}

#[derive(serde::Deserialize)]
#[serde(tag = "op", rename_all = "camelCase")]
enum ClientOp {
    Subscribe {
        subscriptions: Vec<Subscription>,
    },
    #[serde(rename_all = "camelCase")]
    Unsubscribe {
        subscription_ids: Vec<u32>,
    },
}

#[derive(serde::Deserialize)]
#[serde(rename_all = "camelCase")]
struct Subscription {
    id: u32,
    channel_id: u64,
}

/// Applies a client's (un)subscription; true when it subscribed to a
/// channel. Anything else a client sends is ignored (it asked for a
/// capability the server did not advertise).
fn request(shared: &Shared, client: &Client, text: &str) -> bool {
    let Ok(op) = serde_json::from_str::<ClientOp>(text) else {
        return false;
    };
    let mut subscriptions = lock(&client.subscriptions);
    match op {
        ClientOp::Subscribe { subscriptions: new } => {
            let mut any = false;
            for s in new {
                let channel = s.channel_id.checked_sub(1).map(|c| c as usize);
                let Some(c) = channel.filter(|c| *c < subscriptions.len()) else {
                    continue;
                };
                let counts = &shared.channels[c];
                match &mut subscriptions[c] {
                    // A new id for a channel it has: the same subscription.
                    Some(sub) => sub.id = s.id,
                    slot @ None => {
                        counts.subscribers.fetch_add(1, Ordering::SeqCst);
                        *slot = Some(Sub {
                            id: s.id,
                            thinned_at: counts.thinned.load(Ordering::SeqCst),
                            lost_at: counts.lost.load(Ordering::SeqCst),
                        });
                    }
                }
                any = true;
            }
            any
        }
        ClientOp::Unsubscribe { subscription_ids } => {
            for (c, slot) in subscriptions.iter_mut().enumerate() {
                if slot.is_some_and(|sub| subscription_ids.contains(&sub.id)) {
                    if let Some(sub) = slot.take() {
                        client.end(sub, &shared.channels[c]);
                    }
                }
            }
            false
        }
    }
}

/// The `serverInfo` message.
pub(super) fn server_info(name: &str) -> String {
    let session = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_millis());
    serde_json::json!({
        "op": "serverInfo",
        "name": name,
        "capabilities": [],
        "supportedEncodings": [],
        "metadata": { "version": env!("CARGO_PKG_VERSION") },
        "sessionId": session.to_string(),
    })
    .to_string()
}

/// The `advertise` message: every topic of the log, channel ids from 1 in
/// [`TOPICS`] order, each with its log schema.
pub(super) fn advertise() -> String {
    let channels: Vec<serde_json::Value> = TOPICS
        .iter()
        .enumerate()
        .map(|(i, t)| {
            serde_json::json!({
                "id": i + 1,
                "topic": t.topic,
                "encoding": "json",
                "schemaName": t.schema_name,
                "schemaEncoding": "jsonschema",
                "schema": (t.schema)().to_string(),
            })
        })
        .collect();
    serde_json::json!({ "op": "advertise", "channels": channels }).to_string()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn shared() -> Shared {
        Shared {
            clients: std::sync::Mutex::new(Vec::new()),
            left: std::sync::Mutex::new(Vec::new()),
            channels: TOPICS.iter().map(|_| Default::default()).collect(),
            outbox: std::sync::Mutex::new(Vec::new()),
            more: tokio::sync::Notify::new(),
            subscribed: std::sync::Mutex::new(0),
            subscribed_changed: std::sync::Condvar::new(),
            hello: [String::new(), String::new()],
        }
    }

    fn ids(c: &Client) -> Vec<Option<u32>> {
        lock(&c.subscriptions)
            .iter()
            .map(|s| s.map(|s| s.id))
            .collect()
    }

    fn subscribers(s: &Shared) -> Vec<usize> {
        s.channels
            .iter()
            .map(|c| c.subscribers.load(Ordering::SeqCst))
            .collect()
    }

    #[test]
    fn subscriptions_follow_the_client() {
        let s = shared();
        let c = Client::new("127.0.0.1:1".parse().unwrap());
        let sub = r#"{"op":"subscribe","subscriptions":[{"id":7,"channelId":1},{"id":8,"channelId":3},{"id":9,"channelId":99}]}"#;
        assert!(request(&s, &c, sub));
        assert_eq!(ids(&c), vec![Some(7), None, Some(8), None]);
        assert_eq!(subscribers(&s), vec![1, 0, 1, 0]);
        // Subscribing again under another id is no second subscriber.
        let again = r#"{"op":"subscribe","subscriptions":[{"id":10,"channelId":3}]}"#;
        assert!(request(&s, &c, again));
        assert_eq!(subscribers(&s), vec![1, 0, 1, 0]);
        assert!(!request(
            &s,
            &c,
            r#"{"op":"unsubscribe","subscriptionIds":[7]}"#
        ));
        assert_eq!(ids(&c), vec![None, None, Some(10), None]);
        assert_eq!(subscribers(&s), vec![0, 0, 1, 0]);
        assert!(!request(
            &s,
            &c,
            r#"{"op":"getParameters","parameterNames":[]}"#
        ));
        assert!(!request(&s, &c, "not json"));
        c.unsubscribe_all(&s.channels);
        assert_eq!(subscribers(&s), vec![0; 4]);
    }

    /// The session's messages reach each subscribed client's queue, in
    /// order, one frame for clients with the same subscription id; a full
    /// queue drops and counts.
    #[test]
    fn the_outbox_is_fanned_out_to_the_subscribers() {
        let s = shared();
        let mut receivers = Vec::new();
        for (port, channel, id, backlog) in [(1, 1, 5, 8), (2, 1, 5, 8), (3, 2, 5, 8), (4, 1, 6, 2)]
        {
            let c = Arc::new(Client::new(format!("127.0.0.1:{port}").parse().unwrap()));
            let text = format!(
                r#"{{"op":"subscribe","subscriptions":[{{"id":{id},"channelId":{channel}}}]}}"#
            );
            assert!(request(&s, &c, &text));
            let (queue, rx) = mpsc::channel(backlog);
            lock(&s.clients).push(Entry { client: c, queue });
            receivers.push(rx);
        }
        for t in 0..4u64 {
            lock(&s.outbox).push(super::super::Published {
                channel: 0,
                log_time_ns: t,
                json: Bytes::from(format!("{{\"t\":{t}}}")),
            });
        }
        fan_out(&s);
        assert!(lock(&s.outbox).is_empty());
        let mut got: Vec<Vec<Bytes>> = receivers
            .iter_mut()
            .map(|rx| {
                std::iter::from_fn(|| match rx.try_recv() {
                    Ok(WsMessage::Binary(b)) => Some(b),
                    _ => None,
                })
                .collect()
            })
            .collect();
        assert_eq!(got[0].len(), 4);
        assert_eq!(got[0], got[1], "the same frames");
        assert_eq!(got[0][0].as_ptr(), got[1][0].as_ptr(), "built once");
        assert!(got[2].is_empty(), "not subscribed to the channel");
        assert_eq!(got[3].len(), 2, "its queue holds two");
        let last = got[0].pop().unwrap();
        assert_eq!(
            &last[..13],
            &[&[1u8][..], &5u32.to_le_bytes(), &3u64.to_le_bytes()].concat()[..]
        );
        assert_eq!(&last[13..], br#"{"t":3}"#);
        assert_eq!(got[3][1][1..5], 6u32.to_le_bytes());
        let clients = lock(&s.clients);
        let dropped: Vec<u64> = clients
            .iter()
            .map(|e| e.client.dropped.load(Ordering::SeqCst))
            .collect();
        assert_eq!(dropped, vec![0, 0, 0, 2]);
    }

    #[test]
    fn the_advertisement_is_the_logs_topics() {
        let v: serde_json::Value = serde_json::from_str(&advertise()).unwrap();
        let channels = v["channels"].as_array().unwrap();
        assert_eq!(channels.len(), TOPICS.len());
        for (c, t) in channels.iter().zip(TOPICS) {
            assert_eq!(c["topic"], t.topic);
            assert_eq!(c["schemaName"], t.schema_name);
            let schema: serde_json::Value =
                serde_json::from_str(c["schema"].as_str().unwrap()).unwrap();
            assert_eq!(schema, (t.schema)());
        }
    }
}
