//! Typed configuration values: parse, don't validate.
//!
//! Each newtype here ([`Positive`], [`NonNegative`], [`Probability`], [`Finite`],
//! [`Metres`], [`FieldOfView`]) cannot hold a bad value: it is made only through
//! `TryFrom<f64>` (and deserialized through `#[serde(try_from = "f64")]`), which states its
//! rule once. Scenario fields keep plain `f64` (the simulator's arithmetic reads them), so
//! a field declares its rule with `#[serde(deserialize_with = "units::metres")]`: the value
//! is parsed into the newtype where the file is read, and a bad one is a TOML error naming
//! the line, column and field. [`Scenario::validate`](crate::Scenario::validate) applies
//! the same newtypes to scenarios built in code, so both paths share one rule per field.
//!
//! [`exact`] and friends read fixed-length arrays (`[x, y]`, `[x, y, heading]`, `[i, j]`)
//! and refuse any other length instead of ignoring extra elements.

use serde::de::Error as _;
use serde::{Deserialize, Deserializer, Serialize};

use crate::scenario::{limits, show};

macro_rules! newtype {
    ($(#[$doc:meta])* $name:ident, $reader:ident, $some_reader:ident, |$v:ident| $ok:expr, $rule:literal) => {
        $(#[$doc])*
        #[derive(Debug, Clone, Copy, PartialEq, PartialOrd, Serialize, Deserialize)]
        #[serde(try_from = "f64", into = "f64")]
        pub struct $name(f64);

        impl $name {
            /// What a value of this type must be.
            pub const RULE: &'static str = $rule;

            /// The value.
            pub fn get(self) -> f64 {
                self.0
            }
        }

        impl TryFrom<f64> for $name {
            type Error = String;
            fn try_from($v: f64) -> Result<Self, String> {
                if $ok {
                    Ok(Self($v))
                } else {
                    Err(format!("{} is invalid: {}", show($v), $rule))
                }
            }
        }

        impl From<$name> for f64 {
            fn from(x: $name) -> f64 {
                x.0
            }
        }

        /// Deserialize an `f64` field through the newtype of the same name.
        pub fn $reader<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
            $name::deserialize(d).map(f64::from)
        }

        /// Deserialize an `Option<f64>` field through the newtype of the same name.
        pub fn $some_reader<'de, D: Deserializer<'de>>(d: D) -> Result<Option<f64>, D::Error> {
            Option::<$name>::deserialize(d).map(|x| x.map(f64::from))
        }
    };
}

newtype!(
    /// A finite number > 0 (gains, rates, speeds, times).
    Positive, positive, some_positive,
    |v| v.is_finite() && v > 0.0,
    "must be a finite number > 0"
);
newtype!(
    /// A finite number ≥ 0.
    NonNegative, non_negative, some_non_negative,
    |v| v.is_finite() && v >= 0.0,
    "must be a finite number >= 0"
);
newtype!(
    /// A probability in [0, 1].
    Probability, probability, some_probability,
    |v| (0.0..=1.0).contains(&v),
    "must be a probability in [0, 1]"
);
newtype!(
    /// Any finite number (biases, offsets, signed rates).
    Finite, finite, some_finite,
    |v| v.is_finite(),
    "must be finite"
);
newtype!(
    /// A physical length in (0, 1e4] m.
    Metres, metres, some_metres,
    |v| v.is_finite() && v > 0.0 && v <= limits::MAX_LENGTH_M,
    "must be a length in (0, 10000] m"
);
newtype!(
    /// A field of view in (0, 2π] rad.
    FieldOfView, field_of_view, some_field_of_view,
    |v| v.is_finite() && v > 0.0 && v <= std::f64::consts::TAU + 1e-9,
    "must be an angle in (0, 2π] rad"
);

/// Deserialize a `Vec<f64>` whose every element is finite.
pub fn finite_each<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<f64>, D::Error> {
    Ok(Vec::<Finite>::deserialize(d)?
        .into_iter()
        .map(f64::from)
        .collect())
}

/// Check `value` of `field` against newtype `T` (for scenarios built in code).
pub fn check<T: TryFrom<f64, Error = String>>(
    field: &'static str,
    value: f64,
    rule: &'static str,
) -> Result<(), formation_core::FormationError> {
    T::try_from(value)
        .map(|_| ())
        .map_err(|_| formation_core::FormationError::BadParameter {
            field,
            value,
            reason: rule,
        })
}

/// An array of exactly `N` elements.
fn array<T, const N: usize>(v: Vec<T>) -> Result<[T; N], String> {
    let len = v.len();
    v.try_into()
        .map_err(|_| format!("must have exactly {N} elements, not {len}"))
}

/// Deserialize `[T; N]`, refusing any other length.
pub fn exact<'de, D, T, const N: usize>(d: D) -> Result<[T; N], D::Error>
where
    D: Deserializer<'de>,
    T: Deserialize<'de>,
{
    array(Vec::<T>::deserialize(d)?).map_err(D::Error::custom)
}

/// Deserialize `Vec<[T; N]>`, refusing any element of another length (naming it).
pub fn exact_each<'de, D, T, const N: usize>(d: D) -> Result<Vec<[T; N]>, D::Error>
where
    D: Deserializer<'de>,
    T: Deserialize<'de>,
{
    Vec::<Vec<T>>::deserialize(d)?
        .into_iter()
        .enumerate()
        .map(|(k, v)| array(v).map_err(|e| D::Error::custom(format!("element [{k}] {e}"))))
        .collect()
}

/// Deserialize `Option<Vec<[T; N]>>`, as [`exact_each`].
pub fn some_exact_each<'de, D, T, const N: usize>(d: D) -> Result<Option<Vec<[T; N]>>, D::Error>
where
    D: Deserializer<'de>,
    T: Deserialize<'de>,
{
    exact_each(d).map(Some)
}
