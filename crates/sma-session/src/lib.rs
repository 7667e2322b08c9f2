//! The workflows of `sma`, written once for every front-end.
//!
//! The `sma` command and the Python module are thin layers over this
//! crate:
//! - [`plant`]: which plant a session drives (the simulated wire of the
//!   model, a preset wire, or a DAQ device on a serial port), connecting and
//!   setting up a device, and one plant type for all of them;
//! - [`learning`]: a learning session's options and their checks, the
//!   goals the wire reaches, the starting table (fresh, warm-started or
//!   resumed), the policy and the held-out and evaluation cases;
//! - [`config`]: a configuration file (the model and `[safety]`), read
//!   with a size bound;
//! - [`evaluation`]: testing a controller (`sma test`, `sma.evaluate`):
//!   options, cases, the run and its report;
//! - [`standalone`]: a device's standalone runs (`sma run`, `Daq.run`),
//!   measured on its stream, and their report;
//! - [`device`]: flashing a table and clearing a fault;
//! - [`DaqPlant`]: the learner's plant over a device;
//! - [`sensing`]: closing the loop on the wire's resistance (`--sensor`):
//!   calibrating its map, setting a plant to it;
//! - [`assembly`]: learning and testing an assembly of wires (the pair) in
//!   simulation;
//! - [`adapt`]: from a new rig to a working policy (record, fit, learn,
//!   test on the rig) within a rig-time budget.
#![warn(missing_docs)]

pub mod adapt;
pub mod assembly;
pub mod config;
pub mod daq_plant;
pub mod device;
pub mod evaluation;
pub mod learning;
pub mod plant;
pub mod sensing;
pub mod standalone;

pub use daq_plant::DaqPlant;
pub use learning::{LearnOptions, Learning, Param, Resume, RunParams, SetupError};
pub use plant::{AnyPlant, Link, OpenError, PlantError, PlantSource, StopFlags};
