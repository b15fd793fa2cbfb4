//! An Estimate written straight to CBOR from its parts, by the writer of
//! its JSON ([`Sink`]): the bytes [`json_to_cbor`](super::json_to_cbor)
//! makes of the JSON of the same members, without writing the decimal
//! digits only to read them back (the raw doubles are copied).

use super::push_head;
use crate::wire::estimate_json::{Parts, Sink, write_to};
use crate::wire::fields::{ESTIMATE_FIELDS, Field, Fields};

// The Estimate's map head is written before its members are counted, in
// one byte: it can hold up to 23.
const _: () = assert!(ESTIMATE_FIELDS.len() <= 23);

/// Appends the CBOR of the members `fields` of the Estimate of `parts` to
/// `out`: a map of definite length, every number a float64 (null if not
/// finite), seqs as integers.
pub fn write_cbor(parts: &Parts, fields: Fields, out: &mut Vec<u8>) {
    write_to(
        &mut Cbor {
            out,
            fields,
            head: 0,
            members: 0,
        },
        parts,
    );
}

/// The CBOR sink: one pass, the top-level map's length set at its end.
struct Cbor<'a> {
    out: &'a mut Vec<u8>,
    fields: Fields,
    /// Where the Estimate's map head is.
    head: usize,
    /// Its members written so far.
    members: u8,
}

impl Cbor<'_> {
    fn text(&mut self, s: &str) {
        push_head(self.out, 3, s.len() as u64);
        self.out.extend_from_slice(s.as_bytes());
    }
}

impl Sink for Cbor<'_> {
    fn fields(&self) -> Fields {
        self.fields
    }

    fn begin(&mut self) {
        self.head = self.out.len();
        self.out.push(0xa0);
    }

    fn member(&mut self, f: Field) -> bool {
        if !self.fields.has(f) {
            return false;
        }
        self.members += 1;
        self.text(f.name());
        true
    }

    fn end(&mut self) {
        self.out[self.head] = 0xa0 | self.members;
    }

    fn object(&mut self, entries: usize) {
        push_head(self.out, 5, entries as u64);
    }

    fn key(&mut self, _i: usize, name: &str) {
        self.text(name);
    }

    fn end_object(&mut self) {}

    fn array(&mut self, len: usize) {
        push_head(self.out, 4, len as u64);
    }

    fn item(&mut self, _i: usize) {}

    fn end_array(&mut self) {}

    fn num(&mut self, v: f64) {
        if v.is_finite() {
            self.out.push(0xfb);
            self.out.extend_from_slice(&v.to_be_bytes());
        } else {
            self.null();
        }
    }

    fn int(&mut self, v: u64) {
        push_head(self.out, 0, v);
    }

    fn flag(&mut self, b: bool) {
        self.out.push(if b { 0xf5 } else { 0xf4 });
    }

    fn null(&mut self) {
        self.out.push(0xf6);
    }
}

#[cfg(test)]
mod tests {
    use super::{Cbor, Sink};
    use crate::wire::cbor::json_to_cbor;
    use crate::wire::estimate_json::tests::EDGE_NUMBERS;
    use crate::wire::fields::Fields;

    /// `v` as the sink writes it, and as the JSON number serde writes is
    /// transcoded.
    fn both(v: f64) -> (Vec<u8>, Vec<u8>) {
        let mut direct = Vec::new();
        let mut w = Cbor {
            out: &mut direct,
            fields: Fields::ALL,
            head: 0,
            members: 0,
        };
        w.num(v);
        let mut transcoded = Vec::new();
        json_to_cbor(&serde_json::to_string(&v).unwrap(), &mut transcoded).unwrap();
        (direct, transcoded)
    }

    #[test]
    fn numbers_of_every_kind_as_their_json_transcodes() {
        for v in EDGE_NUMBERS {
            let (direct, transcoded) = both(v);
            assert_eq!(direct, transcoded, "{v:e}");
        }
    }

    proptest::proptest! {
        #[test]
        fn any_number_as_its_json_transcodes(bits in proptest::prelude::any::<u64>()) {
            let (direct, transcoded) = both(f64::from_bits(bits));
            proptest::prop_assert_eq!(direct, transcoded);
        }
    }
}
