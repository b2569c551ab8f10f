//! Integer fields as JSON Schema reads them: any number with no fractional part, `500` and
//! `500.0` alike. serde's integer types refuse `500.0`, which the OpenAPI document's `integer`
//! allows; the integer fields of a scenario and a sweep use these deserializers so that every
//! document the schema allows parses.

use serde::de::{self, Deserializer, Unexpected, Visitor};
use std::fmt;

/// 2^64: the first `f64` above `u64::MAX`.
const TWO_POW_64: f64 = 18_446_744_073_709_551_616.0;

/// A `u64` written as any integral JSON number in `[0, 2^64)`.
pub(crate) fn u64<'de, D: Deserializer<'de>>(d: D) -> Result<u64, D::Error> {
    d.deserialize_any(Integer)
}

/// A `usize` written as any integral JSON number.
pub(crate) fn usize<'de, D: Deserializer<'de>>(d: D) -> Result<usize, D::Error> {
    let v = u64(d)?;
    usize::try_from(v).map_err(|_| {
        de::Error::invalid_value(Unexpected::Unsigned(v), &"an integer up to usize::MAX")
    })
}

struct Integer;

impl Visitor<'_> for Integer {
    type Value = u64;

    fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("a non-negative integer")
    }

    fn visit_u64<E: de::Error>(self, v: u64) -> Result<u64, E> {
        Ok(v)
    }

    fn visit_i64<E: de::Error>(self, v: i64) -> Result<u64, E> {
        u64::try_from(v).map_err(|_| E::invalid_value(Unexpected::Signed(v), &self))
    }

    fn visit_f64<E: de::Error>(self, v: f64) -> Result<u64, E> {
        if v.fract() == 0.0 && (0.0..TWO_POW_64).contains(&v) {
            // Exact: an integral f64 below 2^64 is a u64.
            Ok(v as u64)
        } else {
            Err(E::invalid_value(Unexpected::Float(v), &self))
        }
    }
}

#[cfg(test)]
mod tests {
    use serde::Deserialize;

    #[derive(Debug, Deserialize)]
    struct S {
        #[serde(deserialize_with = "super::u64")]
        n: u64,
    }

    fn n(json: &str) -> Result<u64, String> {
        serde_json::from_str::<S>(json)
            .map(|s| s.n)
            .map_err(|e| e.to_string())
    }

    #[test]
    fn integral_numbers_in_any_notation() {
        assert_eq!(n(r#"{"n": 500}"#), Ok(500));
        assert_eq!(n(r#"{"n": 500.0}"#), Ok(500));
        assert_eq!(n(r#"{"n": 5e2}"#), Ok(500));
        assert_eq!(n(r#"{"n": -0.0}"#), Ok(0));
        assert_eq!(n(r#"{"n": 18446744073709551615}"#), Ok(u64::MAX));
        assert_eq!(n(r#"{"n": 9007199254740992.0}"#), Ok(1 << 53));
    }

    #[test]
    fn fractions_negatives_and_overflow_are_refused() {
        for bad in [
            "1.5",
            "-1",
            "-1.0",
            "18446744073709551616",
            "1.8446744073709552e19",
            "\"3\"",
        ] {
            let e = n(&format!(r#"{{"n": {bad}}}"#)).expect_err(bad);
            assert!(
                e.contains("expected a non-negative integer") || e.contains("invalid type"),
                "{bad}: {e}"
            );
        }
    }
}
