//! The error type of `mtpilco-core`.

/// What can go wrong in the numerics; every variant names the thing that failed.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A kernel matrix stayed indefinite after adding the largest jitter.
    #[error("{model}: the covariance of GP output {output} is not positive definite, even with jitter {jitter:e}")]
    NotPositiveDefinite { model: String, output: usize, jitter: f64 },
    /// A small matrix (an input covariance, a moment-matching system) could not be inverted.
    #[error("{what}: the matrix is singular")]
    Singular { what: String },
    /// Two things that must agree in size do not.
    #[error("{what}: expected {expected}, got {got}")]
    Dimension { what: String, expected: usize, got: usize },
    /// A value that must be finite is NaN or infinite.
    #[error("{what} is not finite")]
    NotFinite { what: String },
    /// An input that is out of its allowed range.
    #[error("{what}: {reason}")]
    Invalid { what: String, reason: String },
    /// A predicted covariance has a clearly negative eigenvalue.
    #[error("{what}: the predicted covariance is not positive semi-definite (smallest eigenvalue {min_eig:e})")]
    NotPsd { what: String, min_eig: f64 },
    /// The optimizer failed.
    #[error("optimizer: {0}")]
    Optimizer(String),
}

/// `Result` with the core error type.
pub type Result<T> = std::result::Result<T, Error>;

/// Fails with [`Error::Dimension`] when `got != expected`.
pub fn check_dim(what: &str, expected: usize, got: usize) -> Result<()> {
    if expected == got { Ok(()) } else { Err(Error::Dimension { what: what.to_string(), expected, got }) }
}

/// Refuses a value outside [lo, hi] (or not finite), naming the field.
pub fn in_range(field: &str, value: f64, lo: f64, hi: f64) -> Result<()> {
    if value.is_finite() && value >= lo && value <= hi {
        Ok(())
    } else {
        Err(Error::Invalid { what: field.to_string(), reason: format!("must be within [{lo}, {hi}], got {value}") })
    }
}

/// Refuses counts outside their ranges: `(field, value, lo, hi)` each, naming the field.
pub fn counts_in_range(checks: &[(&str, usize, usize, usize)]) -> Result<()> {
    match checks.iter().find(|(_, v, lo, hi)| v < lo || v > hi) {
        Some((field, v, lo, hi)) => {
            Err(Error::Invalid { what: field.to_string(), reason: format!("must be within [{lo}, {hi}], got {v}") })
        }
        None => Ok(()),
    }
}

/// Settings that can say whether they are valid; errors name the field.
pub trait Validate: Sized {
    /// Refuses values out of range, naming the field.
    fn validate(&self) -> Result<()>;

    /// The settings, once their validation has accepted them.
    fn checked(self) -> Result<Checked<Self>> {
        self.validate()?;
        Ok(Checked(self))
    }
}

/// Settings their validation accepted. Only [`Validate::checked`] (and deserializing, which
/// validates) makes one, so whatever takes a `Checked<T>` need not check again: validity is
/// proven once, by the type. Read through `Deref`; change with [`Checked::change`], which
/// checks again.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
#[serde(transparent)]
pub struct Checked<T>(T);

impl<T> std::ops::Deref for Checked<T> {
    type Target = T;
    fn deref(&self) -> &T {
        &self.0
    }
}

impl<T: Validate> Checked<T> {
    /// The settings changed by `edit`, checked again.
    pub fn change(self, edit: impl FnOnce(&mut T)) -> Result<Self> {
        let mut value = self.0;
        edit(&mut value);
        value.checked()
    }

    pub fn into_inner(self) -> T {
        self.0
    }
}

impl<'de, T: serde::Deserialize<'de> + Validate> serde::Deserialize<'de> for Checked<T> {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
        T::deserialize(d)?.checked().map_err(serde::de::Error::custom)
    }
}
