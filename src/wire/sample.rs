//! The Sample wire format: `{"t": 0.01, "y": [0.29, null], "u": [12.5]}`.

use serde::de::{self, Deserializer, SeqAccess, Visitor};
use serde::{Deserialize, Serialize, Serializer};

use crate::core::Measurement;
use crate::core::model::Sensor;

/// One measurement/control sample as it appears on the wire.
#[derive(Clone, Debug, Default, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Sample {
    /// Sample time t_j, s; must not decrease.
    #[serde(deserialize_with = "number")]
    pub t: f64,
    /// y_j; absent or null = no measurement, a null entry = that output missing.
    #[serde(
        default,
        skip_serializing_if = "Option::is_none",
        deserialize_with = "numbers"
    )]
    pub y: Option<Vec<Option<f64>>>,
    /// Control applied from t_j on; absent = unchanged. A bare number means `[u]`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub u: Option<Control>,
    /// The named sensor y comes from; absent = the default sensor.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sensor: Option<String>,
}

/// Why a sample's sensor cannot take its y.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum SensorError {
    /// The model has no sensor of that name.
    #[error("sensor: the model has no sensor \"{name}\" (its named sensors: {known})")]
    Unknown {
        /// The name the sample gave.
        name: String,
        /// The model's named sensors, comma-separated.
        known: String,
    },
    /// y does not have the sensor's number of outputs.
    #[error("y has {got} entries, {which} has {expected} outputs")]
    WrongLength {
        /// The sensor: `sensor "gps"` or `the default sensor`.
        which: String,
        /// Its outputs.
        expected: usize,
        /// y's entries.
        got: usize,
    },
}

/// A number of a sample, read from a float or an integer alike: JSON's
/// reader turns either into an f64, but a binary format keeps them apart
/// (ciborium's f64 takes CBOR floats only), so it is read as any value.
struct Num(f64);

impl<'de> Deserialize<'de> for Num {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct NumVisitor;
        impl Visitor<'_> for NumVisitor {
            type Value = Num;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                // As serde's own f64, whose messages the JSON errors keep.
                f.write_str("f64")
            }
            fn visit_f64<E: de::Error>(self, v: f64) -> Result<Num, E> {
                Ok(Num(v))
            }
            fn visit_i64<E: de::Error>(self, v: i64) -> Result<Num, E> {
                Ok(Num(v as f64))
            }
            fn visit_u64<E: de::Error>(self, v: u64) -> Result<Num, E> {
                Ok(Num(v as f64))
            }
            fn visit_i128<E: de::Error>(self, v: i128) -> Result<Num, E> {
                Ok(Num(v as f64))
            }
            fn visit_u128<E: de::Error>(self, v: u128) -> Result<Num, E> {
                Ok(Num(v as f64))
            }
        }
        d.deserialize_any(NumVisitor)
    }
}

/// A sample's `t`: any number.
fn number<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Num::deserialize(d).map(|n| n.0)
}

/// A sample's `y`: null, or an array of numbers and nulls.
fn numbers<'de, D: Deserializer<'de>>(d: D) -> Result<Option<Vec<Option<f64>>>, D::Error> {
    let y: Option<Vec<Option<Num>>> = Deserialize::deserialize(d)?;
    Ok(y.map(|y| y.into_iter().map(|v| v.map(|n| n.0)).collect()))
}

/// A control vector; on the wire a number or an array of numbers.
#[derive(Clone, Debug, PartialEq)]
pub struct Control(pub Vec<f64>);

impl Sample {
    /// The core's view of this sample (borrows).
    pub fn measurement(&self) -> Measurement<'_> {
        Measurement {
            t: self.t,
            y: self.y.as_deref().unwrap_or(&[]),
            u: self.u.as_ref().map(|c| c.0.as_slice()),
        }
    }
}

impl Sample {
    /// The core's view of this sample for a model with `outputs` outputs
    /// and named `sensors`: the sensor's y (the default sensor's when none
    /// is named) is placed among the model's outputs in `buf`, the other
    /// outputs missing; a model without named sensors borrows y as it is.
    pub fn measurement_of<'a>(
        &'a self,
        sensors: &[Sensor],
        outputs: usize,
        buf: &'a mut Vec<Option<f64>>,
    ) -> Result<Measurement<'a>, SensorError> {
        let y = self.y.as_deref().unwrap_or(&[]);
        let (offset, len, which) = match &self.sensor {
            // Without named sensors the default sensor's y is all of y.
            None if sensors.is_empty() || y.is_empty() => return Ok(self.measurement()),
            None => (0, sensors[0].offset, "the default sensor".to_string()),
            Some(name) => match sensors.iter().find(|s| &s.name == name) {
                Some(s) => (s.offset, s.len, format!("sensor \"{name}\"")),
                None => {
                    let known: Vec<&str> = sensors.iter().map(|s| s.name.as_str()).collect();
                    return Err(SensorError::Unknown {
                        name: name.clone(),
                        known: if known.is_empty() {
                            "none".into()
                        } else {
                            known.join(", ")
                        },
                    });
                }
            },
        };
        buf.clear();
        if !y.is_empty() {
            if y.len() != len {
                return Err(SensorError::WrongLength {
                    which,
                    expected: len,
                    got: y.len(),
                });
            }
            buf.resize(outputs, None);
            buf[offset..offset + len].copy_from_slice(y);
        }
        Ok(Measurement {
            t: self.t,
            y: buf,
            u: self.u.as_ref().map(|c| c.0.as_slice()),
        })
    }
}

impl Serialize for Control {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        self.0.serialize(s)
    }
}

impl<'de> Deserialize<'de> for Control {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct ControlVisitor;
        impl<'de> Visitor<'de> for ControlVisitor {
            type Value = Control;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("a number or an array of numbers")
            }
            fn visit_f64<E: de::Error>(self, v: f64) -> Result<Control, E> {
                Ok(Control(vec![v]))
            }
            fn visit_i64<E: de::Error>(self, v: i64) -> Result<Control, E> {
                Ok(Control(vec![v as f64]))
            }
            fn visit_u64<E: de::Error>(self, v: u64) -> Result<Control, E> {
                Ok(Control(vec![v as f64]))
            }
            fn visit_i128<E: de::Error>(self, v: i128) -> Result<Control, E> {
                Ok(Control(vec![v as f64]))
            }
            fn visit_u128<E: de::Error>(self, v: u128) -> Result<Control, E> {
                Ok(Control(vec![v as f64]))
            }
            fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Control, A::Error> {
                let mut v = Vec::with_capacity(seq.size_hint().unwrap_or(1).min(64));
                while let Some(x) = seq.next_element::<Num>()? {
                    if v.len() >= crate::wire::model::MAX_DIMENSION {
                        return Err(de::Error::custom("u has too many entries"));
                    }
                    v.push(x.0);
                }
                Ok(Control(v))
            }
        }
        d.deserialize_any(ControlVisitor)
    }
}
