//! A Foxglove WebSocket client (`foxglove.websocket.v1`), not the
//! server's code: what the Foxglove app does on connecting, subscribing
//! and decoding, for the live tests and `examples/foxglove_watch.rs`.

use std::collections::BTreeMap;
use std::net::SocketAddr;

use futures_util::{SinkExt, StreamExt};
use tokio::net::{TcpSocket, TcpStream};
use tokio_tungstenite::WebSocketStream;
use tokio_tungstenite::tungstenite::Message;
use tokio_tungstenite::tungstenite::client::IntoClientRequest;
use tokio_tungstenite::tungstenite::http::HeaderValue;

/// A client: the connection, what the server announced, its local address.
pub struct Client {
    pub ws: WebSocketStream<TcpStream>,
    /// Channel id → (topic, schema).
    pub channels: BTreeMap<u64, (String, serde_json::Value)>,
    pub local: SocketAddr,
}

async fn text(ws: &mut WebSocketStream<TcpStream>) -> serde_json::Value {
    match ws.next().await.expect("a message").expect("no error") {
        Message::Text(t) => serde_json::from_str(&t).expect("JSON"),
        other => panic!("expected a text message, got {other:?}"),
    }
}

/// Connects (with a small receive buffer if `recv_buffer`), reads
/// `serverInfo` and `advertise`, subscribes to every channel as
/// subscription `100 + channel id`.
pub async fn connect(addr: SocketAddr, recv_buffer: Option<u32>) -> Client {
    let socket = TcpSocket::new_v4().expect("socket");
    if let Some(n) = recv_buffer {
        socket.set_recv_buffer_size(n).expect("buffer size");
    }
    let stream = socket.connect(addr).await.expect("connects");
    let local = stream.local_addr().expect("local address");
    let mut request = format!("ws://{addr}")
        .into_client_request()
        .expect("request");
    request.headers_mut().insert(
        "Sec-WebSocket-Protocol",
        HeaderValue::from_static("foxglove.websocket.v1"),
    );
    let (mut ws, response) = tokio_tungstenite::client_async(request, stream)
        .await
        .expect("handshake");
    assert_eq!(
        response.headers()["sec-websocket-protocol"],
        "foxglove.websocket.v1"
    );
    let info = text(&mut ws).await;
    assert_eq!(info["op"], "serverInfo", "{info}");
    assert!(info["name"].as_str().is_some_and(|n| n.starts_with("sma ")));
    let advertise = text(&mut ws).await;
    assert_eq!(advertise["op"], "advertise", "{advertise}");
    let mut channels = BTreeMap::new();
    let mut subscriptions = Vec::new();
    for c in advertise["channels"].as_array().expect("channels") {
        assert_eq!(c["encoding"], "json");
        assert_eq!(c["schemaEncoding"], "jsonschema");
        let id = c["id"].as_u64().expect("id");
        let schema = serde_json::from_str(c["schema"].as_str().expect("schema text"))
            .expect("the schema is JSON");
        channels.insert(
            id,
            (c["topic"].as_str().expect("topic").to_string(), schema),
        );
        subscriptions.push(serde_json::json!({ "id": 100 + id, "channelId": id }));
    }
    let subscribe = serde_json::json!({ "op": "subscribe", "subscriptions": subscriptions });
    ws.send(Message::text(subscribe.to_string()))
        .await
        .expect("subscribes");
    Client {
        ws,
        channels,
        local,
    }
}

/// A decoded `messageData`: topic, timestamp, the JSON as sent.
pub type Received = (String, u64, Vec<u8>);

/// Reads until the server closes, checking each message against its
/// channel's schema.
pub async fn read_all(client: &mut Client) -> Vec<Received> {
    let validators: BTreeMap<u64, jsonschema::Validator> = client
        .channels
        .iter()
        .map(|(id, (topic, schema))| {
            let v = jsonschema::validator_for(schema)
                .unwrap_or_else(|e| panic!("{topic}: not a JSON Schema: {e}"));
            (*id, v)
        })
        .collect();
    let mut got = Vec::new();
    while let Some(message) = client.ws.next().await {
        let data = match message {
            Ok(Message::Binary(data)) => data,
            Ok(Message::Close(_)) => break,
            // At the end a server lets a client that lost messages go at
            // once, without waiting to write a close frame: what it wrote
            // before is all here (its count says how much).
            Err(tokio_tungstenite::tungstenite::Error::Protocol(
                tokio_tungstenite::tungstenite::error::ProtocolError::ResetWithoutClosingHandshake,
            )) => break,
            Ok(other) => panic!("unexpected {other:?}"),
            Err(e) => panic!("no error: {e}"),
        };
        assert_eq!(data[0], 1, "opcode messageData");
        let subscription = u32::from_le_bytes(data[1..5].try_into().unwrap());
        let time = u64::from_le_bytes(data[5..13].try_into().unwrap());
        let channel = u64::from(subscription) - 100;
        let (topic, _) = &client.channels[&channel];
        let payload = &data[13..];
        let value: serde_json::Value = serde_json::from_slice(payload).expect("JSON");
        if let Err(e) = validators[&channel].validate(&value) {
            panic!("{topic}: a message not valid against its schema: {e}: {value}");
        }
        got.push((topic.clone(), time, payload.to_vec()));
    }
    got
}
