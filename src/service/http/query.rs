//! Query-string parameters (percent-decoded), without a rejection of their own.

use axum::http::Uri;

use crate::service::error::ApiError;

fn hex_value(c: u8) -> Option<u8> {
    match c {
        b'0'..=b'9' => Some(c - b'0'),
        b'a'..=b'f' => Some(c - b'a' + 10),
        b'A'..=b'F' => Some(c - b'A' + 10),
        _ => None,
    }
}

/// Decodes `%XX` and `+` of a query component; invalid escapes stay as they are.
pub fn percent_decode(s: &str) -> String {
    let b = s.as_bytes();
    let mut out = Vec::with_capacity(b.len());
    let mut i = 0;
    while i < b.len() {
        match b[i] {
            b'+' => out.push(b' '),
            b'%' => {
                let digit = |k: usize| b.get(k).copied().and_then(hex_value);
                match (digit(i + 1), digit(i + 2)) {
                    (Some(h), Some(l)) => {
                        out.push(h * 16 + l);
                        i += 2;
                    }
                    _ => out.push(b'%'),
                }
            }
            c => out.push(c),
        }
        i += 1;
    }
    String::from_utf8_lossy(&out).into_owned()
}

/// The value of the first `name=` parameter of the query, decoded.
pub fn query_param(uri: &Uri, name: &str) -> Option<String> {
    uri.query()?.split('&').find_map(|pair| {
        let (k, v) = pair.split_once('=').unwrap_or((pair, ""));
        (percent_decode(k) == name).then(|| percent_decode(v))
    })
}

/// A parameter parsed as `T`, or `invalid_request` naming it.
pub fn parsed<T: std::str::FromStr>(uri: &Uri, name: &str) -> Result<Option<T>, ApiError>
where
    T::Err: std::fmt::Display,
{
    match query_param(uri, name) {
        None => Ok(None),
        Some(v) => v
            .trim()
            .parse()
            .map(Some)
            .map_err(|e| ApiError::InvalidRequest(format!("query parameter {name}={v:?}: {e}"))),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn decodes() {
        assert_eq!(percent_decode("a%20b+c%2"), "a b c%2");
        assert_eq!(percent_decode("%4"), "%4");
        assert_eq!(percent_decode("%41"), "A");
        let uri: Uri = "/x?since=1.5&limit=3&t%6fken=a%2Bb".parse().unwrap();
        assert_eq!(query_param(&uri, "token").as_deref(), Some("a+b"));
        assert_eq!(parsed::<f64>(&uri, "since").unwrap(), Some(1.5));
        assert_eq!(parsed::<usize>(&uri, "limit").unwrap(), Some(3));
        assert!(parsed::<usize>(&uri, "since").is_err());
        assert_eq!(parsed::<usize>(&uri, "nope").unwrap(), None);
    }
}
