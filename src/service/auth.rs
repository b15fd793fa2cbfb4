//! Session ids, write tokens and API keys.
//!
//! A token is 256 random bits in hex, shown once at creation. The server keeps
//! only its SHA-256 and compares digests in constant time.

use axum::http::{HeaderMap, Uri, header};
use rand::RngCore;
use sha2::{Digest, Sha256};

use super::error::ApiError;
use super::query::query_param;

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

/// The bearer token of a request: `Authorization: Bearer <token>`, else
/// `?token=`. An `Authorization` header of another scheme (say `Basic`, added
/// by a proxy or a browser) does not hide `?token=`.
pub fn bearer(headers: &HeaderMap, uri: &Uri) -> Option<String> {
    let from_header = headers
        .get(header::AUTHORIZATION)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.trim().split_once(' '))
        .filter(|(scheme, _)| scheme.eq_ignore_ascii_case("bearer"))
        .map(|(_, token)| token.trim().to_string());
    from_header.or_else(|| query_param(uri, "token"))
}

/// Checks a write against the session's token: 401 without one, 403 if wrong.
pub fn authorize(hash: &TokenHash, headers: &HeaderMap, uri: &Uri) -> Result<(), ApiError> {
    check_token(
        hash,
        headers,
        uri,
        "this write needs the session's token: Authorization: Bearer <token> \
         (or ?token= on a WebSocket)",
    )
}

/// Checks a read against the session's token (`--read-access token`): 401
/// without one, 403 if wrong, exactly as [`authorize`] does for writes.
pub fn authorize_read(hash: &TokenHash, headers: &HeaderMap, uri: &Uri) -> Result<(), ApiError> {
    check_token(
        hash,
        headers,
        uri,
        "reading this session needs its token (the server runs with --read-access token): \
         Authorization: Bearer <token> or ?token=",
    )
}

fn check_token(
    hash: &TokenHash,
    headers: &HeaderMap,
    uri: &Uri,
    missing: &str,
) -> Result<(), ApiError> {
    match bearer(headers, uri) {
        None => Err(ApiError::Unauthorized(missing.into())),
        Some(t) if hash.matches(&t) => Ok(()),
        Some(_) => Err(ApiError::Forbidden(
            "the token is not this session's".into(),
        )),
    }
}

/// Checks the operator's API key (`X-Api-Key` header or `?api_key=`).
pub fn check_api_key(key: &str, headers: &HeaderMap, uri: &Uri) -> Result<(), ApiError> {
    let given = headers
        .get("x-api-key")
        .and_then(|v| v.to_str().ok())
        .map(str::to_string)
        .or_else(|| query_param(uri, "api_key"));
    match given {
        None => Err(ApiError::Unauthorized(
            "this server requires an API key: X-Api-Key header or ?api_key=".into(),
        )),
        Some(g)
            if constant_time_eq(
                &Sha256::digest(g.as_bytes()),
                &Sha256::digest(key.as_bytes()),
            ) =>
        {
            Ok(())
        }
        Some(_) => Err(ApiError::Forbidden("wrong API key".into())),
    }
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

    #[test]
    fn bearer_header_and_query() {
        let mut h = HeaderMap::new();
        let uri: Uri = "/x?token=abc".parse().unwrap();
        assert_eq!(bearer(&h, &uri).as_deref(), Some("abc"));
        h.insert(header::AUTHORIZATION, "Bearer  xyz ".parse().unwrap());
        assert_eq!(bearer(&h, &uri).as_deref(), Some("xyz"));
        h.insert(header::AUTHORIZATION, "Basic xyz".parse().unwrap());
        assert_eq!(bearer(&h, &uri).as_deref(), Some("abc"));
        let bare: Uri = "/x".parse().unwrap();
        assert_eq!(bearer(&h, &bare), None);
        h.insert(header::AUTHORIZATION, "Bearer".parse().unwrap());
        assert_eq!(bearer(&h, &uri).as_deref(), Some("abc"));
    }
}
