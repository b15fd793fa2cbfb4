//! The Sample wire format: `{"t": 0.01, "y": [0.29, null], "u": [12.5]}`.

use serde::de::{self, Deserializer, SeqAccess, Visitor};
use serde::{Deserialize, Serialize, Serializer};

use crate::core::Measurement;

/// One measurement/control sample as it appears on the wire.
#[derive(Clone, Debug, Default, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Sample {
    /// Sample time t_j, s; must not decrease.
    pub t: f64,
    /// y_j; absent or null = no measurement, a null entry = that output missing.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub y: Option<Vec<Option<f64>>>,
    /// Control applied from t_j on; absent = unchanged. A bare number means `[u]`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub u: Option<Control>,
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
            fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Control, A::Error> {
                let mut v = Vec::with_capacity(seq.size_hint().unwrap_or(1).min(64));
                while let Some(x) = seq.next_element::<f64>()? {
                    if v.len() >= crate::wire::model::MAX_DIMENSION {
                        return Err(de::Error::custom("u has too many entries"));
                    }
                    v.push(x);
                }
                Ok(Control(v))
            }
        }
        d.deserialize_any(ControlVisitor)
    }
}
