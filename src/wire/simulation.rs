//! The input signal of a simulated linear or parametric plant, as the server
//! takes it in JSON (`{"kind": "multisine", "amplitude": 1}`) and the command
//! line as text (`multisine:1`, `sine:1,0.5`, `step:2`, `zero`).

use std::str::FromStr;

use serde::{Deserialize, Serialize};

use crate::core::linear_simulation::InputSignal;

/// The control of a simulated linear or parametric plant.
#[derive(Clone, Copy, Debug, Deserialize, Serialize, PartialEq)]
#[serde(tag = "kind", rename_all = "lowercase", deny_unknown_fields)]
pub enum InputSpec {
    /// u = 0.
    Zero,
    /// u = amplitude.
    Step {
        /// Level.
        amplitude: f64,
    },
    /// u = amplitude sin(2 pi frequency t).
    Sine {
        /// Amplitude.
        amplitude: f64,
        /// Hz.
        frequency: f64,
    },
    /// A sum of sines at 0.1 to 2.3 Hz peaking near `amplitude` (the default, amplitude 1).
    Multisine {
        /// Peak, about.
        #[serde(default = "one")]
        amplitude: f64,
    },
}

fn one() -> f64 {
    1.0
}

impl InputSpec {
    /// The signal, or what is wrong with a number (named `input.<field>`).
    pub fn signal(&self) -> Result<InputSignal, String> {
        let finite = |field: &str, v: f64| {
            if v.is_finite() {
                Ok(v)
            } else {
                Err(format!("input.{field}: must be a finite number, got {v}"))
            }
        };
        Ok(match *self {
            InputSpec::Zero => InputSignal::Zero,
            InputSpec::Step { amplitude } => InputSignal::Step {
                amplitude: finite("amplitude", amplitude)?,
            },
            InputSpec::Sine {
                amplitude,
                frequency,
            } => {
                let frequency = finite("frequency", frequency)?;
                if frequency < 0.0 {
                    return Err(format!("input.frequency: must be >= 0, got {frequency}"));
                }
                InputSignal::Sine {
                    amplitude: finite("amplitude", amplitude)?,
                    frequency,
                }
            }
            InputSpec::Multisine { amplitude } => InputSignal::MultiSine {
                amplitude: finite("amplitude", amplitude)?,
            },
        })
    }
}

impl FromStr for InputSpec {
    type Err = String;

    /// `zero`, `step:A`, `sine:A,F`, `multisine` or `multisine:A`.
    fn from_str(s: &str) -> Result<Self, String> {
        let (kind, args) = s.split_once(':').unwrap_or((s, ""));
        let numbers: Vec<f64> = if args.is_empty() {
            Vec::new()
        } else {
            args.split(',')
                .map(|a| a.trim().parse().map_err(|e| format!("{a}: {e}")))
                .collect::<Result<_, String>>()?
        };
        let spec = match (kind.trim(), &numbers[..]) {
            ("zero", []) => InputSpec::Zero,
            ("step", &[amplitude]) => InputSpec::Step { amplitude },
            ("sine", &[amplitude, frequency]) => InputSpec::Sine {
                amplitude,
                frequency,
            },
            ("multisine", []) => InputSpec::Multisine { amplitude: 1.0 },
            ("multisine", &[amplitude]) => InputSpec::Multisine { amplitude },
            _ => {
                return Err(format!(
                    "{s}: expected zero, step:AMPLITUDE, sine:AMPLITUDE,HZ or multisine[:AMPLITUDE]"
                ));
            }
        };
        spec.signal()?;
        Ok(spec)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_text_form_parses_every_kind_and_names_what_is_wrong() {
        assert_eq!("zero".parse(), Ok(InputSpec::Zero));
        assert_eq!("step:2".parse(), Ok(InputSpec::Step { amplitude: 2.0 }));
        assert_eq!(
            "sine:1, 0.5".parse(),
            Ok(InputSpec::Sine {
                amplitude: 1.0,
                frequency: 0.5
            })
        );
        assert_eq!(
            "multisine".parse(),
            Ok(InputSpec::Multisine { amplitude: 1.0 })
        );
        assert!(
            "sine:1"
                .parse::<InputSpec>()
                .unwrap_err()
                .contains("sine:AMPLITUDE,HZ")
        );
        assert!(
            "sine:1,-2"
                .parse::<InputSpec>()
                .unwrap_err()
                .contains("input.frequency")
        );
        assert!("step:x".parse::<InputSpec>().is_err());
    }

    #[test]
    fn the_json_form_has_a_default_amplitude_and_refuses_unknown_fields() {
        let m: InputSpec = serde_json::from_str(r#"{"kind": "multisine"}"#).unwrap();
        assert_eq!(m, InputSpec::Multisine { amplitude: 1.0 });
        assert!(
            serde_json::from_str::<InputSpec>(r#"{"kind": "step", "amplitude": 1, "x": 2}"#)
                .is_err()
        );
    }
}
