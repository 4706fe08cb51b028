//! Subcommands of the `ridegym` command line that live in their own files.

pub mod evaluate;
pub mod optimize;
pub mod reproduce;
