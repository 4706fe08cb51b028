//! # ridegym-optim
//!
//! The optimisation behind the paper's suspension study: design of experiments ([`doe`]: Latin
//! hypercubes, full factorials), response surfaces ([`rsm`]) and NLPQL ([`nlpql`], an SQP method
//! on the clarabel QP solver). Every function reports bad input with the one [`OptimError`].
#![warn(missing_docs)]

pub mod doe;
mod error;
pub mod nlpql;
pub mod rsm;

pub use error::OptimError;
