//! `--vary` is a small language of its own, so its grammar and its errors are kept together.

use std::str::FromStr;

/// A parameter `--vary` can sweep.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Param {
    /// `world.narrow_passage.width` (m).
    PassageWidth,
    /// `formation.d` (m).
    D,
    /// `formation.n`.
    N,
    /// `formation.alpha_deg` (degrees).
    AlphaDeg,
}

impl Param {
    pub const ALL: [Param; 4] = [Param::PassageWidth, Param::D, Param::N, Param::AlphaDeg];

    pub fn name(self) -> &'static str {
        match self {
            Param::PassageWidth => "passage_width",
            Param::D => "d",
            Param::N => "n",
            Param::AlphaDeg => "alpha_deg",
        }
    }

    /// The scenario-file field it sets, for messages.
    pub fn field(self) -> &'static str {
        match self {
            Param::PassageWidth => "world.narrow_passage.width",
            Param::D => "formation.d",
            Param::N => "formation.n",
            Param::AlphaDeg => "formation.alpha_deg",
        }
    }

    pub(super) fn unit(self) -> &'static str {
        match self {
            Param::PassageWidth | Param::D => " (m)",
            Param::N => "",
            Param::AlphaDeg => " (°)",
        }
    }
}

/// Why a `--vary` argument was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum VaryError {
    #[error("expected NAME=START:STOP:STEP or NAME=V1,V2,... (got `{0}`)")]
    Syntax(String),
    #[error("unknown parameter `{0}`; it can be one of: passage_width, d, n, alpha_deg")]
    UnknownParameter(String),
    #[error("`{0}` is not a finite number")]
    NotANumber(String),
    #[error("in `{spec}`: the step must be > 0 (got {step})")]
    Step { spec: String, step: f64 },
    #[error("in `{spec}`: start {start} is greater than stop {stop}")]
    Reversed { spec: String, start: f64, stop: f64 },
    #[error("in `{spec}`: {count} values is too many (at most {max})")]
    TooMany {
        spec: String,
        count: usize,
        max: usize,
    },
    #[error("n takes whole numbers (got {0})")]
    NotWhole(f64),
}

/// One parameter and the values it takes.
#[derive(Clone, Debug, PartialEq)]
pub struct Vary {
    pub param: Param,
    pub values: Vec<f64>,
}

/// A sweep that needs more runs than this is almost certainly a typo in the step.
const MAX_VALUES: usize = 1000;

fn number(s: &str) -> Result<f64, VaryError> {
    s.trim()
        .parse::<f64>()
        .ok()
        .filter(|v| v.is_finite())
        .ok_or_else(|| VaryError::NotANumber(s.trim().to_owned()))
}

/// Rounds away the binary noise of `start + k * step` so that 0.6 + 3 * 0.1 prints as 0.9.
fn tidy(v: f64) -> f64 {
    (v * 1e9).round() / 1e9
}

impl FromStr for Vary {
    type Err = VaryError;

    fn from_str(arg: &str) -> Result<Self, VaryError> {
        let (name, spec) = arg
            .split_once('=')
            .ok_or_else(|| VaryError::Syntax(arg.to_owned()))?;
        let name = name.trim();
        let param = Param::ALL
            .into_iter()
            .find(|p| p.name() == name)
            .ok_or_else(|| VaryError::UnknownParameter(name.to_owned()))?;
        let spec = spec.trim();
        if spec.is_empty() {
            return Err(VaryError::Syntax(arg.to_owned()));
        }
        let values = if spec.contains(':') {
            let parts: Vec<&str> = spec.split(':').collect();
            let [a, b, s] = parts[..] else {
                return Err(VaryError::Syntax(arg.to_owned()));
            };
            let (start, stop, step) = (number(a)?, number(b)?, number(s)?);
            if step <= 0.0 {
                return Err(VaryError::Step {
                    spec: spec.to_owned(),
                    step,
                });
            }
            if start > stop {
                return Err(VaryError::Reversed {
                    spec: spec.to_owned(),
                    start,
                    stop,
                });
            }
            // Inclusive of `stop`, with room for rounding in (stop - start) / step.
            let count = ((stop - start) / step + 1e-9).floor() + 1.0;
            if count > MAX_VALUES as f64 {
                return Err(VaryError::TooMany {
                    spec: spec.to_owned(),
                    count: count as usize,
                    max: MAX_VALUES,
                });
            }
            (0..count as usize)
                .map(|k| tidy(start + k as f64 * step))
                .collect()
        } else {
            spec.split(',')
                .map(number)
                .collect::<Result<Vec<f64>, _>>()?
        };
        if values.len() > MAX_VALUES {
            return Err(VaryError::TooMany {
                spec: spec.to_owned(),
                count: values.len(),
                max: MAX_VALUES,
            });
        }
        if param == Param::N
            && let Some(&v) = values.iter().find(|v| v.fract() != 0.0 || **v < 0.0)
        {
            return Err(VaryError::NotWhole(v));
        }
        Ok(Vary { param, values })
    }
}
pub(super) fn format_value(v: f64) -> String {
    format!("{}", tidy(v))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ranges_include_their_stop_without_rounding_noise() {
        let v: Vary = "passage_width=0.6:1.4:0.1".parse().unwrap();
        assert_eq!(v.param, Param::PassageWidth);
        assert_eq!(v.values, vec![0.6, 0.7, 0.8, 0.9, 1.0, 1.1, 1.2, 1.3, 1.4]);
        let v: Vary = "n=3:7:2".parse().unwrap();
        assert_eq!(v.values, vec![3.0, 5.0, 7.0]);
        let v: Vary = "d=0.8,1.0".parse().unwrap();
        assert_eq!((v.param, v.values), (Param::D, vec![0.8, 1.0]));
        let v: Vary = "alpha_deg=135".parse().unwrap();
        assert_eq!(v.values, vec![135.0]);
    }

    #[test]
    fn bad_vary_arguments_say_what_is_wrong() {
        let e = |s: &str| s.parse::<Vary>().unwrap_err();
        assert!(
            matches!(e("d=1:0:0.1"), VaryError::Reversed { start, stop, .. } if start == 1.0 && stop == 0.0)
        );
        assert!(
            e("d=1:0:0.1")
                .to_string()
                .contains("start 1 is greater than stop 0")
        );
        assert!(matches!(e("d=0:1:0"), VaryError::Step { .. }));
        assert!(matches!(e("d=0:1:-0.1"), VaryError::Step { .. }));
        assert_eq!(
            e("width=0.6:1.4:0.1"),
            VaryError::UnknownParameter("width".into())
        );
        assert!(
            e("width=1")
                .to_string()
                .contains("passage_width, d, n, alpha_deg")
        );
        assert!(matches!(e("d"), VaryError::Syntax(_)));
        assert!(matches!(e("d="), VaryError::Syntax(_)));
        assert!(matches!(e("d=1:2"), VaryError::Syntax(_)));
        assert_eq!(e("d=0.5:x:0.1"), VaryError::NotANumber("x".into()));
        assert_eq!(e("d=NaN"), VaryError::NotANumber("NaN".into()));
        assert_eq!(e("n=2.5"), VaryError::NotWhole(2.5));
        assert!(matches!(e("d=0:1:0.00001"), VaryError::TooMany { .. }));
    }
}
