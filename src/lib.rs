//! ridegym as a library: the environment server.
pub mod server;
