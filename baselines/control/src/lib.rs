//! # ridegym-control
//!
//! What learned policies are compared with: speed controllers (constant speed, [`pid`],
//! [`lqr`] with its [`riccati`] solver), the [`policy`] interface that runs them in the env,
//! and the paper's evaluation [`protocol`] (methods A-D, Tables 6 and 7).
#![warn(missing_docs)]

pub mod lqr;
pub mod pid;
pub mod policy;
pub mod protocol;
pub mod riccati;
