//! # ridegym-control
//!
//! What learned policies are compared with: speed controllers (constant speed, [`pid`],
//! [`lqr`] with its [`riccati`] solver), the [`policy`] interface that runs them in the env,
//! the paper's evaluation [`protocol`] (methods A-D, Tables 6 and 7), and [`batch`]: episodes
//! under a policy named by the user, one or many on a rayon pool.
#![warn(missing_docs)]

pub mod batch;
pub mod learned;
pub mod lqr;
pub mod mlp;
pub mod pid;
pub mod policy;
pub mod protocol;
pub mod riccati;
pub mod semi_active;
pub mod semi_active_lqr;
