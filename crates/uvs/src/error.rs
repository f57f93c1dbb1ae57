//! The uvs crate's one error type.

/// Everything that can go wrong in the controller. Every variant names what was wrong.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// A parameter outside its documented range (rejected at construction).
    #[error("parameter {field} = {value} is invalid: {expected}")]
    InvalidParam {
        /// The parameter.
        field: &'static str,
        /// Its value.
        value: f64,
        /// What is allowed, in words.
        expected: &'static str,
    },
    /// An input or a computed command that is NaN or infinite.
    #[error("{field}[{index}] is not finite ({value})")]
    NonFinite {
        /// Which vector.
        field: &'static str,
        /// The row.
        index: usize,
        /// The value.
        value: f64,
    },
    /// A vector of the wrong length.
    #[error("{field}: expected length {expected}, got {actual}")]
    Dimension {
        /// Which vector.
        field: &'static str,
        /// Required length.
        expected: usize,
        /// Given length.
        actual: usize,
    },
    /// A joint index outside the arm.
    #[error("joint {joint} does not exist (the arm has {joints} joints)")]
    UnknownJoint {
        /// The bad index.
        joint: usize,
        /// Joints on the arm.
        joints: usize,
    },
    /// The SVD did not converge or the matrix is empty.
    #[error("pseudo-inverse failed: {reason}")]
    Pseudoinverse {
        /// Why.
        reason: &'static str,
    },
}

/// The uvs crate's result type.
pub type Result<T> = std::result::Result<T, Error>;

/// Checks that every entry of `v` is finite.
pub(crate) fn check_finite(field: &'static str, v: &[f64]) -> Result<()> {
    match v.iter().position(|x| !x.is_finite()) {
        Some(index) => Err(Error::NonFinite {
            field,
            index,
            value: v[index],
        }),
        None => Ok(()),
    }
}

/// Checks a vector's length.
pub(crate) fn check_len(field: &'static str, expected: usize, actual: usize) -> Result<()> {
    if expected == actual {
        Ok(())
    } else {
        Err(Error::Dimension {
            field,
            expected,
            actual,
        })
    }
}
