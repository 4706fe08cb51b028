//! Subcommands of the `ridegym` command line that live in their own files.

pub mod evaluate;
pub mod reproduce;
