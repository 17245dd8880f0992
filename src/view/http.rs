//! The little HTTP/1.1 the view needs: one request at a time per connection, `Content-Length`
//! bodies only, bounded sizes, keep-alive. Every read and write has the socket's timeout.

use std::io::{self, BufRead, Read, Write};

/// Longest request line plus headers \[bytes\].
const MAX_HEAD: usize = 8 * 1024;
/// Longest request body \[bytes\] (a settings change is a few dozen).
const MAX_BODY: usize = 16 * 1024;

#[derive(Debug, PartialEq)]
pub struct Request {
    pub method: String,
    pub path: String,
    pub query: String,
    /// Header names lower-cased.
    pub headers: Vec<(String, String)>,
    pub body: Vec<u8>,
}

impl Request {
    pub fn header(&self, name: &str) -> Option<&str> {
        self.headers
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, v)| v.as_str())
    }

    /// The value of `key` in the query string.
    pub fn query_value(&self, key: &str) -> Option<&str> {
        self.query
            .split('&')
            .filter_map(|kv| kv.split_once('='))
            .find(|(k, _)| *k == key)
            .map(|(_, v)| v)
    }

    /// The client asked to close after this request (or spoke HTTP/1.0).
    pub fn wants_close(&self) -> bool {
        self.header("connection")
            .is_some_and(|v| v.eq_ignore_ascii_case("close"))
    }
}

#[derive(Debug, thiserror::Error)]
pub enum HttpError {
    #[error("{0}")]
    Io(#[from] io::Error),
    #[error("bad request: {0}")]
    Bad(&'static str),
}

/// Read one request; `Ok(None)` when the client closed the connection between requests.
pub fn read_request(input: &mut impl BufRead) -> Result<Option<Request>, HttpError> {
    let mut head = Vec::new();
    loop {
        let before = head.len();
        let n = input
            .by_ref()
            .take((MAX_HEAD - head.len()) as u64 + 1)
            .read_until(b'\n', &mut head)?;
        if n == 0 {
            return if head.is_empty() {
                Ok(None)
            } else {
                Err(HttpError::Bad("connection closed inside the request head"))
            };
        }
        if head.len() > MAX_HEAD {
            return Err(HttpError::Bad("request head too long"));
        }
        let line = &head[before..];
        if line == b"\r\n" || line == b"\n" {
            if before == 0 {
                // Blank lines before a request are allowed (RFC 9112 2.2).
                head.clear();
                continue;
            }
            break;
        }
    }
    let text = std::str::from_utf8(&head).map_err(|_| HttpError::Bad("request head not UTF-8"))?;
    let mut lines = text.lines();
    let mut first = lines.next().unwrap_or_default().split(' ');
    let (Some(method), Some(target), Some(version)) = (first.next(), first.next(), first.next())
    else {
        return Err(HttpError::Bad("malformed request line"));
    };
    if !version.starts_with("HTTP/1.") {
        return Err(HttpError::Bad("not HTTP/1.x"));
    }
    let mut headers = Vec::new();
    for line in lines.filter(|l| !l.is_empty()) {
        let (name, value) = line
            .split_once(':')
            .ok_or(HttpError::Bad("malformed header"))?;
        headers.push((name.trim().to_ascii_lowercase(), value.trim().to_string()));
    }
    if version == "HTTP/1.0" {
        headers.push(("connection".into(), "close".into()));
    }
    let (path, query) = target.split_once('?').unwrap_or((target, ""));
    let mut request = Request {
        method: method.into(),
        path: path.into(),
        query: query.into(),
        headers,
        body: Vec::new(),
    };
    if request.header("transfer-encoding").is_some() {
        return Err(HttpError::Bad("chunked bodies are not accepted"));
    }
    let length: usize = match request.header("content-length") {
        None => 0,
        Some(v) => v
            .parse()
            .map_err(|_| HttpError::Bad("bad Content-Length"))?,
    };
    if length > MAX_BODY {
        return Err(HttpError::Bad("request body too long"));
    }
    request.body.resize(length, 0);
    input.read_exact(&mut request.body)?;
    Ok(Some(request))
}

/// A response to write.
pub struct Response {
    pub status: u16,
    pub content_type: &'static str,
    pub body: Vec<u8>,
    /// Extra header lines, each without its CRLF.
    pub headers: Vec<String>,
}

impl Response {
    pub fn new(status: u16, content_type: &'static str, body: impl Into<Vec<u8>>) -> Response {
        Response {
            status,
            content_type,
            body: body.into(),
            headers: Vec::new(),
        }
    }

    pub fn json(status: u16, value: &serde_json::Value) -> Response {
        Response::new(status, "application/json", value.to_string())
    }

    /// `{"error": message}` with `status`.
    pub fn error(status: u16, message: impl std::fmt::Display) -> Response {
        Response::json(status, &serde_json::json!({ "error": message.to_string() }))
    }

    pub fn write_to(&self, out: &mut impl Write, keep_alive: bool) -> io::Result<()> {
        let mut head = format!(
            "HTTP/1.1 {} {}\r\nContent-Type: {}\r\nContent-Length: {}\r\nCache-Control: no-store\r\n\
             X-Content-Type-Options: nosniff\r\nConnection: {}\r\n",
            self.status,
            reason(self.status),
            self.content_type,
            self.body.len(),
            if keep_alive { "keep-alive" } else { "close" },
        );
        for h in &self.headers {
            head.push_str(h);
            head.push_str("\r\n");
        }
        head.push_str("\r\n");
        out.write_all(head.as_bytes())?;
        out.write_all(&self.body)?;
        out.flush()
    }
}

fn reason(status: u16) -> &'static str {
    match status {
        200 => "OK",
        400 => "Bad Request",
        403 => "Forbidden",
        404 => "Not Found",
        405 => "Method Not Allowed",
        409 => "Conflict",
        503 => "Service Unavailable",
        _ => "Error",
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<Option<Request>, HttpError> {
        read_request(&mut io::Cursor::new(text.as_bytes().to_vec()))
    }

    #[test]
    fn a_request_with_a_body_is_read_whole() {
        let r = parse(
            "POST /api/settings?x=1 HTTP/1.1\r\nX-Ducklane-Token: ab\r\nContent-Length: 5\r\n\r\nhello",
        )
        .unwrap()
        .unwrap();
        assert_eq!(
            (r.method.as_str(), r.path.as_str()),
            ("POST", "/api/settings")
        );
        assert_eq!(r.query_value("x"), Some("1"));
        assert_eq!(r.header("x-ducklane-token"), Some("ab"));
        assert_eq!(r.body, b"hello");
        assert!(!r.wants_close());
    }

    #[test]
    fn oversized_or_malformed_requests_are_refused() {
        assert!(parse("GET / HTTP/1.1\r\nContent-Length: 999999\r\n\r\n").is_err());
        assert!(parse(&format!("GET /{} HTTP/1.1\r\n\r\n", "a".repeat(9000))).is_err());
        assert!(parse("GET /\r\n\r\n").is_err());
        assert!(parse("GET / HTTP/1.1\r\nTransfer-Encoding: chunked\r\n\r\n").is_err());
        assert!(parse("GET / HTTP/1.1\r\nContent-Length: 10\r\n\r\nshort").is_err());
        assert!(parse("").unwrap().is_none());
    }

    #[test]
    fn http_1_0_closes_after_the_response() {
        assert!(
            parse("GET / HTTP/1.0\r\n\r\n")
                .unwrap()
                .unwrap()
                .wants_close()
        );
    }
}
