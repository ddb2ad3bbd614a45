//! The crate's error type: every fallible public function returns [`Result`].
//!
//! Each variant says what was wrong and, where there is one, how to fix it.

use std::path::PathBuf;

/// Result alias used throughout the crate.
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// What went wrong, with enough context to fix it.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The operating-system error.
        #[source]
        source: std::io::Error,
    },

    /// A URDF document is malformed or describes something the model cannot represent.
    #[error("{origin}{}: {message}", line.map(|l| format!(":{l}")).unwrap_or_default())]
    Urdf {
        /// The file name, or `<string>` for in-memory documents.
        origin: String,
        /// 1-based line of the offending element, when known.
        line: Option<u32>,
        /// What is wrong and how to fix it.
        message: String,
    },

    /// A joint name that the model does not have.
    #[error("unknown joint '{name}' (the model has: {available})")]
    UnknownJoint {
        /// The name asked for.
        name: String,
        /// The joint names of the model, comma separated.
        available: String,
    },

    /// A frame name that the model does not have.
    #[error("unknown frame '{name}'{hint}")]
    UnknownFrame {
        /// The name asked for.
        name: String,
        /// Close names, or the list of frames if none is close.
        hint: String,
    },

    /// A vector or matrix argument of the wrong size.
    #[error("{what} has length {got}, expected {expected}")]
    Dimension {
        /// Which argument.
        what: String,
        /// The length the model needs.
        expected: usize,
        /// The length given.
        got: usize,
    },

    /// An argument with a NaN or infinite entry.
    #[error("{what}[{index}] is {value}: inputs must be finite")]
    NonFinite {
        /// Which argument.
        what: String,
        /// The first offending index.
        index: usize,
        /// The offending value.
        value: f64,
    },

    /// A setting or problem parameter outside its valid range.
    #[error("invalid {what}: {message}")]
    Invalid {
        /// Which parameter.
        what: String,
        /// Why it is invalid and what is accepted.
        message: String,
    },

    /// A numerical breakdown (for example a singular mass matrix).
    #[error("numerical failure in {what}: {message}")]
    Numerical {
        /// Which computation.
        what: String,
        /// What happened and the likely cause.
        message: String,
    },

    /// The caller stopped a solve (for example Ctrl-C in a Python session).
    #[error("the solve was interrupted after {iterations} iterations")]
    Interrupted {
        /// Iterations done when it stopped.
        iterations: usize,
    },
}

impl Error {
    /// Shorthand for [`Error::Invalid`].
    pub fn invalid(what: impl Into<String>, message: impl Into<String>) -> Self {
        Error::Invalid { what: what.into(), message: message.into() }
    }
}

/// Checks that `x` has length `expected` and only finite entries.
pub fn check_vector(what: &str, x: &[f64], expected: usize) -> Result<()> {
    if x.len() != expected {
        return Err(Error::Dimension { what: what.to_string(), expected, got: x.len() });
    }
    check_finite(what, x)
}

/// Checks that every entry of `x` is finite.
pub fn check_finite(what: &str, x: &[f64]) -> Result<()> {
    match x.iter().position(|v| !v.is_finite()) {
        Some(index) => Err(Error::NonFinite { what: what.to_string(), index, value: x[index] }),
        None => Ok(()),
    }
}

/// The names in `names` closest to `name` (by edit distance), for "did you mean" hints.
pub(crate) fn suggest<'a>(name: &str, names: impl Iterator<Item = &'a str>) -> Vec<&'a str> {
    let mut scored: Vec<(usize, &str)> = names.map(|n| (strsim::levenshtein(name, n), n)).collect();
    scored.sort();
    let limit = (name.len() / 3).max(2);
    scored.into_iter().filter(|(d, _)| *d <= limit).take(3).map(|(_, n)| n).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn checks_report_length_and_first_non_finite_entry() {
        assert!(check_vector("q", &[0.0, 1.0], 2).is_ok());
        let e = check_vector("q", &[0.0], 2).unwrap_err().to_string();
        assert_eq!(e, "q has length 1, expected 2");
        let e = check_vector("v", &[0.0, f64::NAN, f64::INFINITY], 3).unwrap_err().to_string();
        assert_eq!(e, "v[1] is NaN: inputs must be finite");
    }

    #[test]
    fn suggestions_are_close_names() {
        let names = ["l_wrist", "r_wrist", "torso", "LElbj"];
        assert_eq!(suggest("l_wirst", names.iter().copied()), vec!["l_wrist"]);
        assert!(suggest("completely_else", names.iter().copied()).is_empty());
    }
}
