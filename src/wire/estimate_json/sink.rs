//! Where an Estimate is written: the operations the writer needs of an
//! encoding ([`Sink`]), and its JSON text ([`Json`]), which also notes
//! where each top-level member lies. The CBOR sink is `wire::cbor::estimate`.

use crate::wire::fields::{Field, Fields, Members};

/// An encoding the Estimate's writer writes to, one value at a time, in
/// the order of the text: separators and lengths are the sink's to write.
pub trait Sink {
    /// The top-level members to write; the others are skipped.
    fn fields(&self) -> Fields;
    /// Begins the Estimate's object.
    fn begin(&mut self);
    /// Begins top-level member `f` (ending the one before); false, writing
    /// nothing, if `f` is not selected (its value is then not to be written).
    fn member(&mut self, f: Field) -> bool;
    /// Ends the Estimate's object (and its last member).
    fn end(&mut self);
    /// Begins a nested object of `entries` members, each a [`Sink::key`]
    /// and a value.
    fn object(&mut self, entries: usize);
    /// The key of member `i` (from 0) of the nested object being written.
    fn key(&mut self, i: usize, name: &str);
    /// Ends the nested object.
    fn end_object(&mut self);
    /// Begins an array of `len` items, each after its [`Sink::item`].
    fn array(&mut self, len: usize);
    /// Before item `i` (from 0) of the array being written.
    fn item(&mut self, i: usize);
    /// Ends the array.
    fn end_array(&mut self);
    /// A number; null if not finite (JSON has no other way to say it).
    fn num(&mut self, v: f64);
    /// An integer (a seq).
    fn int(&mut self, v: u64);
    /// `true` or `false`.
    fn flag(&mut self, b: bool);
    /// `null`.
    fn null(&mut self);

    /// `[v0,v1,...]`, each element given by `at(i)`.
    fn list(&mut self, len: usize, mut at: impl FnMut(usize) -> f64) {
        self.array(len);
        for i in 0..len {
            self.item(i);
            self.num(at(i));
        }
        self.end_array();
    }

    /// An n x n matrix as rows, element (i, j) given by `at(i, j)`.
    fn rows(&mut self, n: usize, mut at: impl FnMut(usize, usize) -> f64) {
        self.array(n);
        for i in 0..n {
            self.item(i);
            self.list(n, |j| at(i, j));
        }
        self.end_array();
    }

    /// Member `f`: `value`, or null.
    fn field(&mut self, f: Field, value: Option<impl FnOnce(&mut Self)>)
    where
        Self: Sized,
    {
        if !self.member(f) {
            return;
        }
        match value {
            Some(write) => write(self),
            None => self.null(),
        }
    }

    /// Members `fs`, each null.
    fn nulls(&mut self, fs: &[Field]) {
        for &f in fs {
            if self.member(f) {
                self.null();
            }
        }
    }

    /// Member `f`: the flag `b`.
    fn literal(&mut self, f: Field, b: bool) {
        if self.member(f) {
            self.flag(b);
        }
    }
}

/// JSON text with numbers in serde_json's format (shortest round-trip
/// digits, `null` for NaN and infinities), noting where each top-level
/// member of the Estimate lies.
pub struct Json<'a> {
    out: &'a mut String,
    digits: zmij::Buffer,
    /// The members written; the others are skipped.
    fields: Fields,
    /// Where the Estimate's text begins in `out`.
    base: usize,
    /// The member being written and its start, relative to `base`.
    open: Option<(Field, usize)>,
    /// Where the members written lie.
    pub members: Members,
}

impl<'a> Json<'a> {
    /// A writer appending to `out`.
    pub fn new(out: &'a mut String, fields: Fields) -> Self {
        Self {
            base: out.len(),
            out,
            digits: zmij::Buffer::new(),
            fields,
            open: None,
            members: Members::default(),
        }
    }

    /// Ends the member being written, if any.
    fn end_member(&mut self) {
        if let Some((f, start)) = self.open.take() {
            self.members.set(f, start, self.out.len() - self.base);
        }
    }
}

impl Sink for Json<'_> {
    fn fields(&self) -> Fields {
        self.fields
    }

    fn begin(&mut self) {
        self.out.push('{');
    }

    fn member(&mut self, f: Field) -> bool {
        if !self.fields.has(f) {
            return false;
        }
        let first = self.open.is_none();
        self.end_member();
        if !first {
            self.out.push(',');
        }
        self.open = Some((f, self.out.len() - self.base));
        self.out.push('"');
        self.out.push_str(f.name());
        self.out.push_str("\":");
        true
    }

    fn end(&mut self) {
        self.end_member();
        self.out.push('}');
    }

    fn object(&mut self, _entries: usize) {
        self.out.push('{');
    }

    fn key(&mut self, i: usize, name: &str) {
        if i > 0 {
            self.out.push(',');
        }
        self.out.push('"');
        self.out.push_str(name);
        self.out.push_str("\":");
    }

    fn end_object(&mut self) {
        self.out.push('}');
    }

    fn array(&mut self, _len: usize) {
        self.out.push('[');
    }

    fn item(&mut self, i: usize) {
        if i > 0 {
            self.out.push(',');
        }
    }

    fn end_array(&mut self) {
        self.out.push(']');
    }

    fn num(&mut self, v: f64) {
        if v.is_finite() {
            self.out.push_str(self.digits.format_finite(v));
        } else {
            self.out.push_str("null");
        }
    }

    fn int(&mut self, v: u64) {
        use std::fmt::Write;
        let _ = write!(self.out, "{v}");
    }

    fn flag(&mut self, b: bool) {
        self.out.push_str(if b { "true" } else { "false" });
    }

    fn null(&mut self) {
        self.out.push_str("null");
    }
}
