//! Selecting top-level fields of an Estimate (`?fields=t,centre,bounds`):
//! their names, and the members cut from a JSON text. A text the server
//! wrote comes with where each member lies
//! ([`Members`](crate::wire::fields::Members)), so its selection is a few
//! copies; any other text is scanned, its values copied without parsing.

use std::fmt;

use crate::wire::ErrorCode;

#[cfg(test)]
pub(crate) mod tests;

/// The top-level fields of an [`Estimate`](super::Estimate), in their order
/// on the wire.
pub const ESTIMATE_FIELDS: [&str; 17] = [
    "seq",
    "revises",
    "t",
    "centre",
    "p",
    "rho",
    "shape",
    "bounds",
    "semi_axes",
    "axes",
    "volume",
    "realizable",
    "verifiable",
    "identification",
    "gated",
    "diagnostics",
    "truth",
];

/// A top-level field of an Estimate, by its position in [`ESTIMATE_FIELDS`].
#[allow(missing_docs)]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Field {
    Seq,
    Revises,
    T,
    Centre,
    P,
    Rho,
    Shape,
    Bounds,
    SemiAxes,
    Axes,
    Volume,
    Realizable,
    Verifiable,
    Identification,
    Gated,
    Diagnostics,
    Truth,
}

impl Field {
    /// Its name on the wire.
    pub const fn name(self) -> &'static str {
        ESTIMATE_FIELDS[self as usize]
    }
}

/// Where each top-level member of one written Estimate lies in its text:
/// the byte range of `"key":value` (empty for a member left out), as the
/// writer recorded it.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Members([(u32, u32); ESTIMATE_FIELDS.len()]);

impl Members {
    /// Records that member `f` spans bytes `start..end` of the text.
    pub fn set(&mut self, f: Field, start: usize, end: usize) {
        // An Estimate's text is bounded by its model's size, far below 4 GiB.
        self.0[f as usize] = (start as u32, end as u32);
    }

    /// Appends to `out` what [`select`]`(json, fields, out)` appends, for
    /// the `json` these members were recorded from: the selected members
    /// copied by their ranges, no scan. Ranges that do not fit `json` are
    /// skipped.
    pub fn select(&self, json: &str, fields: Fields, out: &mut String) {
        if fields.is_all() {
            out.push_str(json);
            return;
        }
        out.push('{');
        let mut first = true;
        for (i, &(start, end)) in self.0.iter().enumerate() {
            if start == end || fields.0 & 1 << i == 0 {
                continue;
            }
            let Some(member) = json.get(start as usize..end as usize) else {
                continue;
            };
            if !first {
                out.push(',');
            }
            first = false;
            out.push_str(member);
        }
        out.push('}');
    }
}

/// A set of top-level Estimate fields: bit `i` is `ESTIMATE_FIELDS[i]`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Fields(u32);

/// Why a `fields` list was refused.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum FieldsError {
    /// No name at all.
    #[error("fields: the list is empty (give one or more of: {})", ESTIMATE_FIELDS.join(", "))]
    Empty,
    /// Two commas in a row, or one at an end.
    #[error("fields: an empty name in \"{list}\" (names are separated by single commas)")]
    EmptyName {
        /// The list as given.
        list: String,
    },
    /// A name that is not a field of an Estimate.
    #[error("fields: no field \"{name}\" in an Estimate (its fields: {})", ESTIMATE_FIELDS.join(", "))]
    Unknown {
        /// The name as given (trimmed).
        name: String,
    },
}

impl FieldsError {
    /// The error's code in the API's vocabulary: a bad query.
    pub fn code(&self) -> ErrorCode {
        ErrorCode::InvalidRequest
    }
}

impl Fields {
    /// Every field: the Estimate as written.
    pub const ALL: Fields = Fields((1 << ESTIMATE_FIELDS.len()) - 1);
    /// No field: an empty object.
    pub const NONE: Fields = Fields(0);

    /// The fields of a comma-separated list of names (spaces around a name
    /// are trimmed; a name may repeat).
    pub fn parse(list: &str) -> Result<Fields, FieldsError> {
        if list.trim().is_empty() {
            return Err(FieldsError::Empty);
        }
        list.split(',').try_fold(Fields::NONE, |f, name| {
            let name = name.trim();
            if name.is_empty() {
                return Err(FieldsError::EmptyName { list: list.into() });
            }
            f.with(name)
        })
    }

    /// The position of a field in [`ESTIMATE_FIELDS`].
    pub fn position(name: &str) -> Option<usize> {
        ESTIMATE_FIELDS.iter().position(|&f| f == name)
    }

    /// These fields and `name`, or an error if `name` is no field.
    pub fn with(self, name: &str) -> Result<Fields, FieldsError> {
        match Self::position(name) {
            Some(i) => Ok(Fields(self.0 | 1 << i)),
            None => Err(FieldsError::Unknown { name: name.into() }),
        }
    }

    /// The fields of the bits of `bits` (those beyond the 17 ignored).
    pub const fn from_bits(bits: u32) -> Fields {
        Fields(bits & Self::ALL.0)
    }

    /// The set as bits (bit `i` for `ESTIMATE_FIELDS[i]`).
    pub const fn bits(self) -> u32 {
        self.0
    }

    /// Whether `f` is selected.
    pub const fn has(self, f: Field) -> bool {
        self.0 & 1 << f as usize != 0
    }

    /// Whether every field is selected.
    pub const fn is_all(self) -> bool {
        self.0 == Self::ALL.0
    }

    /// Whether no field is selected.
    pub const fn is_empty(self) -> bool {
        self.0 == 0
    }

    /// Whether `name` is a selected field (false for a name that is no field).
    pub fn contains(self, name: &str) -> bool {
        Self::position(name).is_some_and(|i| self.0 & 1 << i != 0)
    }

    /// The selected names, in their order on the wire.
    pub fn names(self) -> impl Iterator<Item = &'static str> {
        (0..ESTIMATE_FIELDS.len())
            .filter(move |i| self.0 & 1 << i != 0)
            .map(|i| ESTIMATE_FIELDS[i])
    }
}

impl fmt::Display for Fields {
    /// The canonical list: the names in their order on the wire, comma-separated
    /// (empty for [`Fields::NONE`]).
    fn fmt(&self, f: &mut fmt::Formatter) -> fmt::Result {
        for (i, name) in self.names().enumerate() {
            if i > 0 {
                f.write_str(",")?;
            }
            f.write_str(name)?;
        }
        Ok(())
    }
}

fn skip_ws(s: &[u8], mut i: usize) -> usize {
    while matches!(s.get(i), Some(b' ' | b'\t' | b'\n' | b'\r')) {
        i += 1;
    }
    i
}

/// The index just past the string that starts (with its quote) at `i`.
fn string_end(s: &[u8], mut i: usize) -> Option<usize> {
    i += 1;
    loop {
        match s.get(i)? {
            b'"' => return Some(i + 1),
            b'\\' => i += 2,
            _ => i += 1,
        }
    }
}

/// The index of the `,` or `}` that ends the member value starting at `i`
/// (or of a stray closing bracket, or the end of the text).
fn value_end(s: &[u8], mut i: usize) -> usize {
    let mut depth = 0usize;
    while let Some(&b) = s.get(i) {
        match b {
            b'"' => match string_end(s, i) {
                Some(end) => {
                    i = end;
                    continue;
                }
                None => return s.len(),
            },
            b'[' | b'{' => depth += 1,
            b']' | b'}' if depth == 0 => return i,
            b']' | b'}' => depth -= 1,
            b',' if depth == 0 => return i,
            _ => {}
        }
        i += 1;
    }
    s.len()
}

/// Appends to `out` the JSON object holding the selected top-level members
/// of the object `json`, in their order in `json`: the same bytes as serde's
/// output of those fields. Members are copied as they are (one scan over the
/// text, no value built); keys that are no Estimate field are dropped (a
/// key is compared as it is written, escapes and all). Text
/// that is not an object is appended unchanged, and so is any text with
/// [`Fields::ALL`]. Malformed text gives the members read before the fault.
pub fn select(json: &str, fields: Fields, out: &mut String) {
    let s = json.as_bytes();
    if fields.is_all() || s.first() != Some(&b'{') {
        out.push_str(json);
        return;
    }
    out.push('{');
    let mut first = true;
    let mut i = 1;
    loop {
        i = skip_ws(s, i);
        if s.get(i) != Some(&b'"') {
            break;
        }
        let Some(key_end) = string_end(s, i) else {
            break;
        };
        let colon = skip_ws(s, key_end);
        if s.get(colon) != Some(&b':') {
            break;
        }
        let end = value_end(s, colon + 1);
        if fields.contains(&json[i + 1..key_end - 1]) {
            if !first {
                out.push(',');
            }
            first = false;
            out.push_str(json[i..end].trim_end());
        }
        if s.get(end) != Some(&b',') {
            break;
        }
        i = end + 1;
    }
    out.push('}');
}
