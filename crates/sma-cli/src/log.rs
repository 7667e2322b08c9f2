//! MCAP session logs and `--live`: the messages, schemas, writer and
//! server are [`sma_log`]'s (shared with the Python module); this opens
//! them from the command's flags and configuration.

use std::path::Path;

#[allow(unused_imports)] // what the tests and the readers use
pub use sma_log::{
    ACTIONS, CHUNK_SIZE, Electrical, Goal, Message, Sample, TOPICS, plant_ns, schema,
};
pub use sma_log::{Action, EPISODES, Episode, GOAL, Log, SAMPLES};

use crate::error::CliError;
use crate::live::LiveArgs;

/// The log of a session: the file `path`, the live server of `live`
/// (`--live`, started first: a busy port refuses the session before any
/// file is begun), both, or none of them.
pub fn open(
    path: Option<&Path>,
    live: &LiveArgs,
    command: &str,
    seed: Option<u64>,
    config: &sma_model::ModelConfig,
) -> Result<Option<Log>, CliError> {
    let live = crate::live::start(live, command)?;
    if let Some(path) = path {
        crate::atomic::check_target(path)?;
    }
    let header = sma_log::Header {
        command,
        seed,
        config_toml: crate::config::render(config),
        max_temperature_c: crate::config::safety().0.max_temperature_c,
    };
    Ok(Log::open(path, live, &header)?)
}
