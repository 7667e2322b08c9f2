//! The server's thread: accepts clients, speaks `foxglove.websocket.v1`
//! with each (serverInfo, advertise, subscribe, unsubscribe, messageData)
//! and writes each client's queue to its socket.

use std::net::SocketAddr;
use std::sync::Arc;
use std::sync::atomic::Ordering;

use futures_util::{SinkExt, StreamExt};
use tokio::net::TcpStream;
use tokio::sync::mpsc;
use tokio_tungstenite::tungstenite::Message as WsMessage;
use tokio_tungstenite::tungstenite::handshake::server::{ErrorResponse, Request, Response};
use tokio_tungstenite::tungstenite::http::{HeaderValue, StatusCode};

use super::{BACKLOG, CLOSE_GRACE, Client, Entry, SUBPROTOCOL, Shared, lock};
use crate::log::TOPICS;

/// Serves until `stopped`, then gives the clients that lost nothing so
/// far [`CLOSE_GRACE`] to take what is queued for them; a client that
/// already lost messages (it does not keep up, or reads nothing) is let go
/// at once, so it cannot hold up the end either.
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
        loop {
            tokio::select! {
                accepted = listener.accept() => {
                    if let Ok((stream, peer)) = accepted {
                        clients.spawn(serve(stream, peer, shared.clone(), stopped.clone()));
                    }
                }
                _ = stopped.changed() => break,
            }
        }
        drop(listener);
        let _ = tokio::time::timeout(CLOSE_GRACE, async {
            while clients.join_next().await.is_some() {}
        })
        .await;
        // Dropping the set aborts the clients that did not take their queue.
    });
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
                    if request(&client, &text) && !subscribed {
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
    lock(&shared.left).push(client.report());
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
fn request(client: &Client, text: &str) -> bool {
    let Ok(op) = serde_json::from_str::<ClientOp>(text) else {
        return false;
    };
    let mut subscriptions = lock(&client.subscriptions);
    match op {
        ClientOp::Subscribe { subscriptions: new } => {
            let mut any = false;
            for s in new {
                let channel = s.channel_id.checked_sub(1).map(|c| c as usize);
                if let Some(slot) = channel.and_then(|c| subscriptions.get_mut(c)) {
                    *slot = Some(s.id);
                    any = true;
                }
            }
            any
        }
        ClientOp::Unsubscribe { subscription_ids } => {
            for slot in subscriptions.iter_mut() {
                if slot.is_some_and(|id| subscription_ids.contains(&id)) {
                    *slot = None;
                }
            }
            false
        }
    }
}

/// The `serverInfo` message.
pub(super) fn server_info(command: &str) -> String {
    let session = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_millis());
    serde_json::json!({
        "op": "serverInfo",
        "name": format!("sma {command}"),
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

    #[test]
    fn subscriptions_follow_the_client() {
        let c = Client::new("127.0.0.1:1".parse().unwrap());
        let sub = r#"{"op":"subscribe","subscriptions":[{"id":7,"channelId":1},{"id":8,"channelId":3},{"id":9,"channelId":99}]}"#;
        assert!(request(&c, sub));
        assert_eq!(*lock(&c.subscriptions), vec![Some(7), None, Some(8), None]);
        assert!(!request(
            &c,
            r#"{"op":"unsubscribe","subscriptionIds":[7]}"#
        ));
        assert_eq!(*lock(&c.subscriptions), vec![None, None, Some(8), None]);
        assert!(!request(
            &c,
            r#"{"op":"getParameters","parameterNames":[]}"#
        ));
        assert!(!request(&c, "not json"));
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
