//! Query-string parameters (percent-decoded), without a rejection of their own.

use axum::http::Uri;

use crate::service::error::ApiError;
use crate::wire::fields::Fields;

/// The value of the first `name=` parameter of the query, decoded (`%XX`
/// and `+`; an invalid escape stays as it is).
pub fn query_param(uri: &Uri, name: &str) -> Option<String> {
    form_urlencoded::parse(uri.query()?.as_bytes())
        .find(|(k, _)| k == name)
        .map(|(_, v)| v.into_owned())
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

/// `?fields=` (default: all of them); a clear error naming the bad name.
pub fn fields_of(uri: &Uri) -> Result<Fields, ApiError> {
    match query_param(uri, "fields") {
        None => Ok(Fields::ALL),
        Some(list) => Fields::parse(&list).map_err(|e| ApiError::InvalidRequest(e.to_string())),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn decodes() {
        let q = |s: &str| query_param(&format!("/x?v={s}").parse().unwrap(), "v");
        assert_eq!(q("a%20b+c%2").as_deref(), Some("a b c%2"));
        assert_eq!(q("%4").as_deref(), Some("%4"));
        assert_eq!(q("%41").as_deref(), Some("A"));
        let uri: Uri = "/x?since=1.5&limit=3&t%6fken=a%2Bb".parse().unwrap();
        assert_eq!(query_param(&uri, "token").as_deref(), Some("a+b"));
        assert_eq!(parsed::<f64>(&uri, "since").unwrap(), Some(1.5));
        assert_eq!(parsed::<usize>(&uri, "limit").unwrap(), Some(3));
        assert!(parsed::<usize>(&uri, "since").is_err());
        assert_eq!(parsed::<usize>(&uri, "nope").unwrap(), None);
    }
}
