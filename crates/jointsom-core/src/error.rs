//! The one error type of the core crate: one variant per rule.

use thiserror::Error;

/// Everything that can go wrong in `jointsom-core`.
///
/// Each variant names the rule that was broken, what was expected and what
/// came, so that the bindings can pass the message on unchanged.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum Error {
    /// A quaternion (or vector) whose norm is zero: it has no direction.
    #[error("{what} {index} has zero norm; expected a non-zero {what} (a rotation needs one); remove or replace that row")]
    ZeroNorm {
        /// What the row holds (`quaternion`, `vector`, ...).
        what: &'static str,
        /// The row.
        index: usize,
    },

    /// A quaternion (or vector) with a NaN or infinite component.
    #[error("{what} {index} has a non-finite component (NaN or infinity); expected finite numbers; remove or replace that row")]
    NonFinite {
        /// What the row holds.
        what: &'static str,
        /// The row.
        index: usize,
    },

    /// An input that must hold at least one row was empty.
    #[error("{what} is empty; expected at least one row")]
    Empty {
        /// What was empty.
        what: &'static str,
    },

    /// Two inputs that must have the same number of rows do not.
    #[error("{what}: expected equal lengths, got {left} and {right}")]
    LengthMismatch {
        /// The two inputs compared.
        what: &'static str,
        /// The first one's length.
        left: usize,
        /// The second one's length.
        right: usize,
    },

    /// A parameter outside its allowed range.
    #[error("invalid parameter `{name}`: expected {expected}, got {got}")]
    InvalidParameter {
        /// The parameter.
        name: &'static str,
        /// What it may be.
        expected: String,
        /// What it was.
        got: String,
    },

    /// Training was stopped by its progress callback.
    #[error("training was cancelled by the caller")]
    Cancelled,
}

/// Shorthand for results of this crate.
pub type Result<T> = std::result::Result<T, Error>;

pub(crate) fn invalid(name: &'static str, expected: impl Into<String>, got: impl ToString) -> Error {
    Error::InvalidParameter { name, expected: expected.into(), got: got.to_string() }
}
