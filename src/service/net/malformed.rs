//! hyper's own answers to requests it cannot parse (400 for a malformed
//! request line or header, 414 for a target too long, 431 for headers too
//! large) carry no body; every other error of the API carries the stable
//! `{"error": {"code", "message"}}`. [`rewrite`] recognises those answers
//! as hyper writes them (a bare head with `content-length: 0`, written
//! while the connection still awaits a request's head: never one of the
//! service's, which all have a body) and gives the same status with the
//! API's error body instead.

use crate::service::error::ErrorCode;

/// The answer to write instead of `written`, if `written` is hyper's bare
/// answer to an unparsable request.
pub fn rewrite(written: &[u8]) -> Option<Vec<u8>> {
    let head = std::str::from_utf8(written).ok()?;
    let status_line = head.strip_prefix("HTTP/1.")?.get(2..)?;
    let status: u16 = status_line.get(..3)?.parse().ok()?;
    let bare = head.ends_with("\r\n\r\n")
        && head
            .to_ascii_lowercase()
            .contains("\r\ncontent-length: 0\r\n");
    if !bare {
        return None;
    }
    let (code, message) = match status {
        400 => (
            ErrorCode::InvalidRequest,
            "malformed HTTP request: its request line or a header could not be parsed",
        ),
        414 => (
            ErrorCode::UriTooLong,
            "the request target is longer than the server reads",
        ),
        431 => (
            ErrorCode::HeadersTooLarge,
            "the request's headers are larger than the server reads",
        ),
        _ => return None,
    };
    let reason = status_line.get(4..)?.split("\r\n").next()?;
    let body =
        serde_json::json!({"error": {"code": code.as_str(), "message": message}}).to_string();
    Some(
        format!(
            "HTTP/1.1 {status} {reason}\r\ncontent-type: application/json\r\n\
             content-length: {}\r\nconnection: close\r\n\r\n{body}",
            body.len()
        )
        .into_bytes(),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hypers_bare_answers_get_the_error_body() {
        let bare = b"HTTP/1.1 431 Request Header Fields Too Large\r\ncontent-length: 0\r\n\
                     date: Thu, 17 Dec 2026 18:00:00 GMT\r\n\r\n";
        let out = String::from_utf8(rewrite(bare).unwrap()).unwrap();
        assert!(out.starts_with("HTTP/1.1 431 Request Header Fields Too Large\r\n"));
        let (head, body) = out.split_once("\r\n\r\n").unwrap();
        assert!(head.contains(&format!("content-length: {}", body.len())));
        let v: serde_json::Value = serde_json::from_str(body).unwrap();
        assert_eq!(v["error"]["code"], "headers_too_large");
        let bad = b"HTTP/1.1 400 Bad Request\r\ncontent-length: 0\r\n\r\n";
        let v = String::from_utf8(rewrite(bad).unwrap()).unwrap();
        assert!(v.contains("\"invalid_request\""));
    }

    #[test]
    fn the_services_answers_are_left_alone() {
        let ours = b"HTTP/1.1 400 Bad Request\r\ncontent-type: application/json\r\n\
                     content-length: 52\r\n\r\n";
        assert_eq!(rewrite(ours), None, "a head with a body to follow");
        assert_eq!(
            rewrite(b"HTTP/1.1 200 OK\r\ncontent-length: 0\r\n\r\n"),
            None
        );
        assert_eq!(
            rewrite(b"HTTP/1.1 400 Bad Request\r\ncontent-length: 0\r\n"),
            None
        );
        assert_eq!(rewrite(b"\x00\x01"), None);
    }
}
