//! A request's credentials: the session token of a write (or of a read with
//! `--read-access token`) and the operator's API key, from the
//! `Authorization` header or the query string, compared in constant time.

use axum::http::{HeaderMap, Uri, header};
use sha2::{Digest, Sha256};

use crate::service::app::App;
use crate::service::config::ReadAccess;
use crate::service::error::ApiError;
use crate::service::http::query::query_param;
use crate::service::session::Session;
use crate::service::session::token::{TokenHash, constant_time_eq};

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

/// Checks a read of `session` (its view, estimates, subscription): always
/// allowed with `--read-access public`; with `token`, it needs the session's
/// token exactly as a write does (401 without, 403 with a wrong one).
pub fn authorize_read_of(
    app: &App,
    session: &Session,
    headers: &HeaderMap,
    uri: &Uri,
) -> Result<(), ApiError> {
    match app.config.read_access {
        ReadAccess::Public => Ok(()),
        ReadAccess::Token => authorize_read(session.token(), headers, uri),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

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
