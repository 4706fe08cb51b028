//! # ridegym-core
//!
//! The physics of ridegym: a general semi-recursive multibody engine ([`multibody`]), the
//! paper's 16-DOF vehicle built on it ([`vehicle`]), the two-track road of bumps, obstacles and
//! ISO 8608 random profiles ([`road`], [`iso8608`]), the
//! rigid-disc radial tyre ([`tyre`]), the driveline ([`driveline`]), fixed-step integration and
//! measured outputs ([`sim`]), the step-size stability check ([`stability`]) and ride-comfort metrics ([`comfort`]).
//!
//! Axes follow ISO 8855 (x forward, y left, z up); every quantity is SI unless its doc comment
//! says otherwise. This crate does no I/O beyond parsing TOML strings, and knows nothing of
//! Python or sockets.
#![warn(missing_docs)]

pub mod bench;
pub mod comfort;
pub mod driveline;
pub mod env;
pub mod enveloping;
pub mod error;
pub mod iso8608;
pub mod multibody;
pub mod road;
pub mod sim;
pub mod stability;
pub mod tyre;
pub mod vehicle;

pub use error::{CoreError, ErrorKind};
