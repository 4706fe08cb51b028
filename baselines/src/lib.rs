//! # ridegym-baselines
//!
//! What learned policies are compared with, and the paper's suspension study: speed
//! controllers (constant speed, PID, LQR with its Riccati solver), design of experiments
//! ([`doe`]: Latin hypercubes, full factorials), response surfaces ([`rsm`]) and NLPQL
//! ([`nlpql`], an SQP method on the clarabel QP solver).
#![warn(missing_docs)]

pub mod doe;
pub mod learned;
pub mod lqr;
pub mod mlp;
pub mod nlpql;
pub mod pid;
pub mod policy;
pub mod protocol;
pub mod report;
pub mod riccati;
pub mod rsm;
pub mod study;
