//! A headless stand-in for the Foxglove app on `sma … --live`: N clients
//! (default 2), each subscribed to every topic, read until the session
//! ends (with `--check`, decoding each message against its channel's
//! schema); then each prints how many messages it got. For a rig checked from a terminal, and
//! for measuring what watching costs a session (docs/benchmarks.md):
//!
//! ```text
//! sma test --live 127.0.0.1:8765 --live-wait 2 & cargo run --example foxglove_watch -- 127.0.0.1:8765 2
//! ```
//!
//! With `--stall SECS` the first client reads nothing for SECS seconds
//! after subscribing, then reads on (a viewer whose machine froze): what
//! that costs the session is measured in docs/benchmarks.md.
//!
//! It waits up to 30 s for the server to listen, so it may start first.

#[allow(dead_code)]
#[path = "../tests/common/foxglove.rs"]
mod foxglove;

use std::net::SocketAddr;
use std::process::ExitCode;
use std::time::{Duration, Instant};

use futures_util::StreamExt;
use tokio_tungstenite::tungstenite::Message;

/// Messages read until the server closes, as a viewer that only draws
/// them would (`--check` decodes each against its schema as well).
async fn count(client: &mut foxglove::Client) -> usize {
    let mut n = 0;
    while let Some(Ok(message)) = client.ws.next().await {
        match message {
            Message::Binary(data) if data.first() == Some(&1) => n += 1,
            Message::Close(_) => break,
            _ => {}
        }
    }
    n
}

fn main() -> ExitCode {
    let mut args: Vec<String> = std::env::args().skip(1).collect();
    let usage = "usage: foxglove_watch [--check] [--stall SECS] HOST:PORT [CLIENTS]";
    let check = args.first().is_some_and(|a| a == "--check");
    if check {
        args.remove(0);
    }
    let mut stall = Duration::ZERO;
    if args.first().is_some_and(|a| a == "--stall") {
        let Some(secs) = args.get(1).and_then(|s| s.parse::<f64>().ok()) else {
            eprintln!("{usage}: --stall needs a number of seconds");
            return ExitCode::from(2);
        };
        stall = Duration::from_secs_f64(secs);
        args.drain(..2);
    }
    let Some(addr) = args.first().and_then(|a| a.parse::<SocketAddr>().ok()) else {
        eprintln!("{usage}");
        return ExitCode::from(2);
    };
    let Some(n) = args.get(1).map_or(Some(2), |n| n.parse::<usize>().ok()) else {
        eprintln!("{usage}: CLIENTS {:?} is not a count", args[1]);
        return ExitCode::from(2);
    };
    let begin = Instant::now();
    while std::net::TcpStream::connect(addr).is_err() {
        if begin.elapsed() > Duration::from_secs(30) {
            eprintln!("foxglove_watch: nothing listens on {addr}");
            return ExitCode::FAILURE;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .expect("a runtime");
    let counts = runtime.block_on(async {
        let mut clients = Vec::new();
        for _ in 0..n {
            clients.push(foxglove::connect(addr, None).await);
        }
        let reads = clients.iter_mut().enumerate().map(|(i, c)| async move {
            if i == 0 && !stall.is_zero() {
                tokio::time::sleep(stall).await;
            }
            if check {
                foxglove::read_all(c).await.len()
            } else {
                count(c).await
            }
        });
        futures_util::future::join_all(reads).await
    });
    for (i, got) in counts.iter().enumerate() {
        println!("client {}: {got} messages", i + 1);
    }
    ExitCode::SUCCESS
}
