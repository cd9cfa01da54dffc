//! Numbers from the command line, checked the same way by both binaries: finite, in range,
//! and named in the message with the flag's own unit, so `--jitter-ms 1e300` is a clear
//! error and never a panic in a `Duration` conversion.

use std::time::Duration;

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{flag}: {rule} (got {got})")]
pub struct FlagError {
    pub flag: String,
    pub rule: String,
    pub got: String,
}

/// A number as a message shows it: plain when it reads well, in exponent form when it would
/// take dozens of digits.
pub fn show(v: f64) -> String {
    if v.is_finite() && v != 0.0 && !(1e-3..1e6).contains(&v.abs()) {
        format!("{v:e}")
    } else {
        format!("{v}")
    }
}

fn check(flag: &str, v: f64, ok: bool, rule: String) -> Result<f64, FlagError> {
    if ok && v.is_finite() {
        Ok(v)
    } else {
        Err(FlagError {
            flag: flag.to_owned(),
            rule,
            got: show(v),
        })
    }
}

/// Seconds in `0..=max`.
pub fn seconds(flag: &str, v: f64, max: f64) -> Result<Duration, FlagError> {
    let v = check(
        flag,
        v,
        (0.0..=max).contains(&v),
        format!("must be a number of seconds in 0..={}", show(max)),
    )?;
    Ok(Duration::from_secs_f64(v))
}

/// Milliseconds in `0..=max`.
pub fn millis(flag: &str, v: f64, max: f64) -> Result<Duration, FlagError> {
    let v = check(
        flag,
        v,
        (0.0..=max).contains(&v),
        format!("must be a number of milliseconds in 0..={}", show(max)),
    )?;
    Ok(Duration::from_secs_f64(v / 1e3))
}

/// A probability in `[0, 1]`.
pub fn probability(flag: &str, v: f64) -> Result<f64, FlagError> {
    check(
        flag,
        v,
        (0.0..=1.0).contains(&v),
        "must be a probability in [0, 1]".into(),
    )
}

/// A number in `(0, max]`.
pub fn positive(flag: &str, v: f64, max: f64) -> Result<f64, FlagError> {
    check(
        flag,
        v,
        v > 0.0 && v <= max,
        format!("must be in (0, {}]", show(max)),
    )
}

/// A number in `min..=max`.
pub fn within(flag: &str, v: f64, min: f64, max: f64) -> Result<f64, FlagError> {
    check(
        flag,
        v,
        (min..=max).contains(&v),
        format!("must be in {}..={}", show(min), show(max)),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn huge_nan_and_negative_values_are_named_briefly() {
        let e = millis("--jitter-ms", 1e300, 10_000.0).unwrap_err();
        assert_eq!(
            e.to_string(),
            "--jitter-ms: must be a number of milliseconds in 0..=10000 (got 1e300)"
        );
        assert!(millis("--jitter-ms", f64::NAN, 10.0).is_err());
        assert!(millis("--jitter-ms", f64::INFINITY, 10.0).is_err());
        assert!(millis("--jitter-ms", -5.0, 10.0).is_err());
        assert_eq!(
            millis("--jitter-ms", 20.0, 1e4),
            Ok(Duration::from_millis(20))
        );
        assert!(seconds("--kill", 1e300, 1e6).is_err());
        assert!(probability("--loss", 1.5).is_err());
        assert_eq!(positive("--speedup", 4.0, 1e4), Ok(4.0));
        assert_eq!(show(0.25), "0.25");
        assert_eq!(show(1e-9), "1e-9");
    }
}
