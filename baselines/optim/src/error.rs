//! The one error type of the optimisation crate: bad input to, or an impossible request of, the
//! design of experiments ([`crate::doe`]), the response surfaces ([`crate::rsm`]) and NLPQL
//! ([`crate::nlpql`]).

use thiserror::Error;

use crate::rsm::SelectionCriterion;

/// Bad input to, or an impossible request of, a DOE, RSM or NLPQL function.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum OptimError {
    /// A slice, matrix or vector of the wrong size.
    #[error("{what} must have {expected} entries, got {got}")]
    DimensionMismatch {
        /// What was mis-sized.
        what: String,
        /// Expected size.
        expected: usize,
        /// Size given.
        got: usize,
    },
    /// A NaN or infinite input.
    #[error("non-finite value in {what}")]
    NonFinite {
        /// Where it was found.
        what: String,
    },
    /// An option out of its allowed range.
    #[error("invalid option `{name}` = {value} (allowed: {allowed})")]
    InvalidOption {
        /// Option name.
        name: String,
        /// Value given, as text.
        value: String,
        /// Allowed range, as text.
        allowed: String,
    },

    // Design of experiments.
    /// A design needs at least two samples.
    #[error("a design needs at least 2 samples, got {samples}")]
    TooFewSamples {
        /// Samples requested.
        samples: usize,
    },
    /// A design needs at least one factor.
    #[error("a design needs at least one factor")]
    NoFactors,
    /// Factor bounds that are not finite or not strictly increasing.
    #[error("factor `{factor}`: bounds must be finite with lower < upper, got [{lower}, {upper}]")]
    InvalidBounds {
        /// Factor name.
        factor: String,
        /// Lower bound as given.
        lower: f64,
        /// Upper bound as given.
        upper: f64,
    },
    /// Fewer than two levels for a discrete factor or a full factorial.
    #[error("factor `{factor}`: {levels} levels given, at least 2 are needed")]
    TooFewLevels {
        /// Factor name.
        factor: String,
        /// Levels given.
        levels: usize,
    },
    /// A discrete factor whose level count differs from the Latin hypercube's sample count.
    #[error(
        "factor `{factor}` has {levels} discrete levels but the Latin hypercube has {samples} \
         samples (each level is used exactly once, so they must be equal)"
    )]
    LevelsMismatch {
        /// Factor name.
        factor: String,
        /// Discrete levels of the factor.
        levels: usize,
        /// Samples requested.
        samples: usize,
    },
    /// A sample outside its factor's bounds.
    #[error("sample {sample}: factor `{factor}` = {value} is outside [{lower}, {upper}]")]
    OutOfBounds {
        /// Sample (row) index.
        sample: usize,
        /// Factor name.
        factor: String,
        /// Offending value (physical units).
        value: f64,
        /// Lower bound.
        lower: f64,
        /// Upper bound.
        upper: f64,
    },
    /// Two samples coincide, so `phi_p` is infinite and cannot be optimised.
    #[error("samples {first} and {second} coincide")]
    CoincidentSamples {
        /// First sample index.
        first: usize,
        /// Second sample index.
        second: usize,
    },

    // Response surfaces.
    /// Fewer samples than terms.
    #[error("{samples} samples cannot determine {terms} terms")]
    Underdetermined {
        /// Samples given.
        samples: usize,
        /// Terms of the model.
        terms: usize,
    },
    /// A term whose column is (numerically) a linear combination of the earlier ones.
    #[error(
        "rank-deficient design matrix: term `{term}` (position {position}) is linearly dependent on the terms before it"
    )]
    RankDeficient {
        /// Label of the term, e.g. `k_f^2`.
        term: String,
        /// Its position in the model's term list.
        position: usize,
    },
    /// A term that refers to a missing factor, an interaction of a factor with itself, or a
    /// duplicated term.
    #[error("invalid term {term}: {reason}")]
    InvalidTerm {
        /// The term, debug-printed.
        term: String,
        /// What is wrong.
        reason: String,
    },
    /// A model without terms.
    #[error("a model needs at least one term")]
    NoTerms,
    /// Term selection found no candidate set that can be fitted with a defined criterion.
    #[error("no candidate term set could be fitted with a defined {criterion:?}")]
    NoFeasibleModel {
        /// The criterion used.
        criterion: SelectionCriterion,
    },

    // NLPQL.
    /// `lower[index] > upper[index]` for a variable of an NLP, or a bound is NaN.
    #[error("bounds of variable {index}: lower {lower} > upper {upper} (or NaN)")]
    InvalidVariableBounds {
        /// Variable index.
        index: usize,
        /// Lower bound.
        lower: f64,
        /// Upper bound.
        upper: f64,
    },
    /// A start component is NaN or infinite.
    #[error("start point component {index} is not finite: {value}")]
    NonFiniteStart {
        /// Variable index.
        index: usize,
        /// The value.
        value: f64,
    },
    /// The objective, a constraint or a derivative is not finite at the (projected) start.
    #[error("{what} is not finite at the start point")]
    NonFiniteAtStart {
        /// Which function.
        what: &'static str,
    },
    /// [`crate::nlpql::solve_multistart`] got no start point.
    #[error("no start points given")]
    NoStarts,
    /// The problem has no variables.
    #[error("the problem has no variables")]
    NoVariables,
}
