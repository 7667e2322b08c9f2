//! `sma`: simulate, validate and benchmark shape-memory-alloy wire models.
//!
//! `main` is the one place that turns an outcome into an exit code: 0 for
//! success, 2 for bad usage or configuration (as clap does), 1 for anything
//! that went wrong while running.

use std::process::ExitCode;

use clap::{ArgMatches, CommandFactory, FromArgMatches, Parser, Subcommand};

mod args;
mod atomic;
mod commands;
mod config;
mod error;
mod live;
mod log;
mod observer;
mod output;
mod plot;
mod readlog;
mod signals;

use error::CliError;

/// Learn to control shape-memory-alloy wire actuators.
///
/// Physics after Kirkpatrick (2009): tanh hysteresis with minor loops, a
/// lumped thermal model and a modified Preisach model. Strain is given in
/// percent at the command line and in reports; every other quantity in SI
/// units with the unit in its name.
#[derive(Debug, Parser)]
#[command(name = "sma", version, about, long_about = None, propagate_version = true)]
struct Args {
    /// Model configuration (TOML); `sma config` prints every key. Missing keys
    /// take the thesis defaults.
    #[arg(long, global = true, value_name = "FILE")]
    config: Option<std::path::PathBuf>,

    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Learn a policy that brings the wire to any goal strain (Sarsa, all goals).
    Learn(commands::learn::LearnArgs),
    /// Test a learned policy or a baseline controller on the simulated wire.
    Test(commands::test::TestArgs),
    /// Simulate the wire: a quasi-static temperature sweep or held voltages.
    Sim(commands::sim::SimArgs),
    /// Compare the tanh model with the modified Preisach model.
    Validate(commands::validate::ValidateArgs),
    /// Measure the speed of the model's hot paths.
    Bench(commands::bench::BenchArgs),
    /// Plot a session log: learning curve, hysteresis, time history, policy.
    Plot(commands::plot::PlotArgs),
    /// Find the hysteresis loops and transformation temperatures in a record.
    Characterize(commands::characterize::CharacterizeArgs),
    /// Serve the DAQ protocol with a simulated wire on a pseudo-terminal.
    VirtualDaq(commands::daq::VirtualDaqArgs),
    /// List serial ports.
    Ports,
    /// Write a policy as a binary table (or C, JSON, CSV) for a microcontroller.
    Export(commands::table::ExportArgs),
    /// Transfer a policy table to a device's flash, verified (A/B slots).
    Flash(commands::table::FlashArgs),
    /// Reach a goal by the device's own table lookup, no host in the loop.
    Run(commands::run::RunArgs),
    /// Clear a device's latched fault (watchdog trip or over-temperature
    /// cutoff) after checking the rig; sessions refuse a faulted device.
    ClearFault(commands::table::ClearFaultArgs),
    /// Check a device against the protocol's promises, one line a check.
    Conformance(commands::conformance::ConformanceArgs),
    /// Fit the tanh and thermal constants to a record; write a config.
    Fit(commands::fit::FitArgs),
    /// Calibrate the map from the wire's resistance to its strain from two
    /// known strains (cold and relaxed, hot and fully contracted), with no
    /// position sensor.
    Calibrate(commands::calibrate::CalibrateArgs),
    /// From a new rig to a working policy: record, fit, learn in
    /// simulation, test on the rig, refit, within a rig-time budget.
    Adapt(commands::adapt::AdaptArgs),
    /// Print the configuration (defaults, or the `--config` file's values) as
    /// TOML, every key with its unit and meaning.
    Config,
}

fn main() -> ExitCode {
    // The matches are kept: a resume tells a flag given from a default.
    let matches = Args::command().get_matches();
    let args =
        Args::from_arg_matches(&matches).unwrap_or_else(|e| e.format(&mut Args::command()).exit());
    match run(args, &matches) {
        Ok(()) => ExitCode::SUCCESS,
        // The reader of our output went away (`sma sim ... | head`): not an error.
        Err(e) if e.is_broken_pipe() => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(e.exit_code())
        }
    }
}

fn run(args: Args, matches: &ArgMatches) -> Result<(), CliError> {
    let loaded = config::load_all(args.config.as_deref())?;
    let cfg = loaded.model;
    config::set_safety(
        loaded.safety,
        args.config
            .as_deref()
            .map_or("default configuration".into(), |p| {
                format!("config file {}", p.display())
            }),
    );
    match args.command {
        Command::Learn(mut a) => {
            if let Some(m) = matches.subcommand_matches("learn") {
                a.note_given(m, args.config.is_some());
            }
            commands::learn::run(&cfg, &a)
        }
        Command::Test(a) => commands::test::run(&cfg, args.config.is_some(), &a),
        Command::Sim(a) => commands::sim::run(&cfg, &a),
        Command::Validate(a) => commands::validate::run(&cfg, &a),
        Command::Bench(a) => commands::bench::run(&cfg, &a),
        Command::Plot(a) => commands::plot::run(&cfg, &a),
        Command::Characterize(a) => commands::characterize::run(&cfg, &a),
        Command::VirtualDaq(a) => commands::daq::run(&cfg, &a),
        Command::Ports => commands::daq::ports(),
        Command::Fit(a) => commands::fit::run(&cfg, &a),
        Command::Conformance(a) => commands::conformance::run_checks(&a),
        Command::Calibrate(a) => commands::calibrate::run(&cfg, &a),
        Command::Adapt(a) => commands::adapt::run(&cfg, &a),
        Command::Export(a) => commands::table::export(&a),
        Command::Flash(a) => commands::table::flash(&cfg, &a),
        Command::Run(a) => commands::run::run(&cfg, &a),
        Command::ClearFault(a) => commands::table::clear_fault(&cfg, &a),
        Command::Config => {
            crate::output::stdout_fmt(format_args!("{}", config::render(&cfg)))?;
            Ok(())
        }
    }
}
