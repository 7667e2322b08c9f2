//! `--live [ADDR]`: the session's topics served to Foxglove while it runs,
//! by [`sma_log::live`] (the server, its counts and its report).

use std::net::SocketAddr;

pub use sma_log::live::{DEFAULT_ADDR, DEFAULT_RATE, Live, LiveOptions};

use crate::error::CliError;

/// `--live [ADDR]`, `--live-wait N` and `--live-rate N`.
#[derive(Debug, clap::Args, Clone, Default)]
pub struct LiveArgs {
    /// Serve the session live to Foxglove (its WebSocket protocol) on ADDR,
    /// 127.0.0.1:8765 without one (port 0: any free port; the address is
    /// printed). The topics and schemas are those of `--log`. A client too
    /// slow to keep up loses messages, counted at the end; the session
    /// never waits for one.
    #[arg(long, value_name = "ADDR", num_args = 0..=1,
          default_missing_value = DEFAULT_ADDR, value_parser = sma_log::parse_addr)]
    pub live: Option<SocketAddr>,
    /// With --live: before the session starts, wait until N clients have
    /// subscribed (to watch a short session from its start).
    #[arg(long, value_name = "N", requires = "live")]
    pub live_wait: Option<usize>,
    /// With --live: send the clients at most N messages of each topic a
    /// second (a burst of N); what comes faster is thinned, counted at the
    /// end. The log keeps every message. 0: send every message.
    #[arg(long, value_name = "N", requires = "live", default_value_t = DEFAULT_RATE)]
    pub live_rate: u32,
}

/// Listens on `--live`'s address (if given) and says where on standard
/// error; with `--live-wait N`, returns once N clients subscribed (or
/// Ctrl-C). A port that cannot be had is an error naming the flag and
/// address.
pub fn start(args: &LiveArgs, command: &str) -> Result<Option<Live>, CliError> {
    let Some(address) = args.live else {
        return Ok(None);
    };
    let options = LiveOptions {
        address,
        rate: args.live_rate,
    };
    let live = Live::start(options, &format!("sma {command}"))?;
    eprintln!("{}", live.serving_line());
    if let Some(n) = args.live_wait {
        eprintln!("live: waiting for {n} client(s) to subscribe (--live-wait)");
        live.wait(n, &crate::signals::stop_flag())?;
    }
    Ok(Some(live))
}
