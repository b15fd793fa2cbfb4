//! Session ids, write tokens and the epochs of sessions' seqs.
//!
//! A token is 256 random bits in hex, shown once at creation. The server keeps
//! only its SHA-256 and compares digests in constant time.

use rand::RngCore;
use sha2::{Digest, Sha256};

fn hex(bytes: &[u8]) -> String {
    const DIGITS: &[u8; 16] = b"0123456789abcdef";
    let mut s = String::with_capacity(bytes.len() * 2);
    for b in bytes {
        s.push(DIGITS[(b >> 4) as usize] as char);
        s.push(DIGITS[(b & 15) as usize] as char);
    }
    s
}

/// A new random session id: 16 hex characters.
pub fn new_id() -> String {
    let mut b = [0u8; 8];
    rand::rng().fill_bytes(&mut b);
    hex(&b)
}

/// A new epoch for a session's seqs: 8 random hex characters.
pub fn new_epoch() -> String {
    let mut b = [0u8; 4];
    rand::rng().fill_bytes(&mut b);
    hex(&b)
}

/// A new random write token: 64 hex characters (256 bits).
pub fn new_token() -> String {
    let mut b = [0u8; 32];
    rand::rng().fill_bytes(&mut b);
    hex(&b)
}

/// What the server stores of a token.
#[derive(Clone)]
pub struct TokenHash([u8; 32]);

impl std::fmt::Debug for TokenHash {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("TokenHash(..)")
    }
}

impl TokenHash {
    /// The digest of `token`.
    pub fn of(token: &str) -> Self {
        Self(Sha256::digest(token.as_bytes()).into())
    }

    /// The digest in hex (what the store keeps).
    pub fn to_hex(&self) -> String {
        hex(&self.0)
    }

    /// The digest written by [`TokenHash::to_hex`].
    pub fn from_hex(s: &str) -> Option<Self> {
        if s.len() != 64 || !s.is_ascii() {
            return None;
        }
        let mut b = [0u8; 32];
        for (i, out) in b.iter_mut().enumerate() {
            *out = u8::from_str_radix(&s[2 * i..2 * i + 2], 16).ok()?;
        }
        Some(Self(b))
    }

    /// Whether `token` is the one this digest was made from (constant time).
    pub fn matches(&self, token: &str) -> bool {
        constant_time_eq(&self.0, &Self::of(token).0)
    }
}

/// Byte-wise equality whose time does not depend on where the inputs differ.
pub fn constant_time_eq(a: &[u8], b: &[u8]) -> bool {
    if a.len() != b.len() {
        return false;
    }
    let mut diff = 0u8;
    for (x, y) in a.iter().zip(b) {
        diff |= x ^ y;
    }
    std::hint::black_box(diff) == 0
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tokens_are_random_hex_and_verify() {
        let a = new_token();
        let b = new_token();
        assert_eq!(a.len(), 64);
        assert_ne!(a, b);
        assert!(a.bytes().all(|c| c.is_ascii_hexdigit()));
        let h = TokenHash::of(&a);
        assert!(h.matches(&a));
        assert!(!h.matches(&b));
        assert_eq!(new_id().len(), 16);
    }
}
