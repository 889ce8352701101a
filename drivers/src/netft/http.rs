//! A tiny HTTP/1.0 GET responder and client on tokio: all the Net F/T web pages need.
//!
//! Hand-written rather than a crate because the sensor only serves a few static pages and two
//! CGI setters: one request per connection, no keep-alive, no bodies in requests. Requests are
//! bounded (8 KiB of head, 2 s to arrive) and responses read by the client are bounded (1 MiB).

use std::net::SocketAddr;
use std::sync::Arc;
use std::time::Duration;

use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpListener, TcpStream};

/// Largest request head the responder reads.
const MAX_REQUEST_HEAD: usize = 8 * 1024;
/// Largest response the client reads.
const MAX_RESPONSE: usize = 1024 * 1024;

/// A response: status code, content type, body.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct HttpResponse {
    /// Status code (200, 404, ...).
    pub status: u16,
    /// `Content-Type` header value.
    pub content_type: &'static str,
    /// Body bytes.
    pub body: Vec<u8>,
}

impl HttpResponse {
    /// 200 with an XML body.
    pub fn xml(body: String) -> Self {
        Self {
            status: 200,
            content_type: "text/xml",
            body: body.into_bytes(),
        }
    }

    /// A plain-text response with `status`.
    pub fn text(status: u16, body: &str) -> Self {
        Self {
            status,
            content_type: "text/plain",
            body: body.as_bytes().to_vec(),
        }
    }
}

/// Errors of the HTTP client.
#[derive(Debug, thiserror::Error)]
pub enum HttpError {
    /// Socket error.
    #[error("HTTP I/O: {0}")]
    Io(#[from] std::io::Error),
    /// No complete answer in time.
    #[error("HTTP request timed out")]
    Timeout,
    /// The answer is not HTTP or is too large.
    #[error("malformed HTTP response: {0}")]
    Malformed(&'static str),
    /// A status other than 200.
    #[error("HTTP status {0}")]
    Status(u16),
}

/// Splits `/path?a=1&b=2` into the path and its `name=value` pairs.
pub fn split_target(target: &str) -> (&str, Vec<(&str, &str)>) {
    match target.split_once('?') {
        None => (target, Vec::new()),
        Some((path, query)) => {
            let pairs = query
                .split('&')
                .filter(|p| !p.is_empty())
                .map(|p| p.split_once('=').unwrap_or((p, "")))
                .collect();
            (path, pairs)
        }
    }
}

/// Serves GET requests on `listener` until the task is aborted; `handler` maps a request target
/// (path with query) to a response. Malformed or oversized requests get 400 and are closed.
pub async fn serve<H>(listener: TcpListener, handler: Arc<H>)
where
    H: Fn(&str) -> HttpResponse + Send + Sync + 'static,
{
    loop {
        let Ok((stream, _)) = listener.accept().await else {
            // E.g. out of file descriptors: back off instead of spinning.
            tokio::time::sleep(std::time::Duration::from_millis(10)).await;
            continue;
        };
        let handler = Arc::clone(&handler);
        tokio::spawn(async move {
            let _ = answer_one(stream, handler.as_ref()).await;
        });
    }
}

async fn answer_one<H>(mut stream: TcpStream, handler: &H) -> std::io::Result<()>
where
    H: Fn(&str) -> HttpResponse,
{
    let head = tokio::time::timeout(Duration::from_secs(2), read_head(&mut stream)).await;
    let response = match head {
        Ok(Ok(Some(head))) => match parse_request_line(&head) {
            Some(("GET", target)) => handler(target),
            Some(_) => HttpResponse::text(405, "only GET\n"),
            None => HttpResponse::text(400, "bad request\n"),
        },
        _ => HttpResponse::text(400, "bad request\n"),
    };
    let reason = match response.status {
        200 => "OK",
        400 => "Bad Request",
        404 => "Not Found",
        405 => "Method Not Allowed",
        _ => "Status",
    };
    let header = format!(
        "HTTP/1.0 {} {}\r\nContent-Type: {}\r\nContent-Length: {}\r\nConnection: close\r\n\r\n",
        response.status,
        reason,
        response.content_type,
        response.body.len()
    );
    stream.write_all(header.as_bytes()).await?;
    stream.write_all(&response.body).await?;
    stream.shutdown().await
}

/// Reads up to the blank line ending the head; `None` if it does not come within the bound.
async fn read_head(stream: &mut TcpStream) -> std::io::Result<Option<String>> {
    let mut buf = Vec::with_capacity(512);
    let mut chunk = [0u8; 512];
    loop {
        let n = stream.read(&mut chunk).await?;
        if n == 0 {
            return Ok(None);
        }
        buf.extend_from_slice(chunk.get(..n).unwrap_or_default());
        if let Some(end) = find(&buf, b"\r\n\r\n").or_else(|| find(&buf, b"\n\n")) {
            buf.truncate(end);
            return Ok(String::from_utf8(buf).ok());
        }
        if buf.len() > MAX_REQUEST_HEAD {
            return Ok(None);
        }
    }
}

fn parse_request_line(head: &str) -> Option<(&str, &str)> {
    let line = head.lines().next()?;
    let mut parts = line.split_whitespace();
    let method = parts.next()?;
    let target = parts.next()?;
    let version = parts.next()?;
    version.starts_with("HTTP/1.").then_some((method, target))
}

fn find(hay: &[u8], needle: &[u8]) -> Option<usize> {
    hay.windows(needle.len()).position(|w| w == needle)
}

/// GETs `target` from `addr` and returns the body of a 200 answer.
pub async fn get(addr: SocketAddr, target: &str, timeout: Duration) -> Result<Vec<u8>, HttpError> {
    tokio::time::timeout(timeout, get_inner(addr, target))
        .await
        .map_err(|_| HttpError::Timeout)?
}

async fn get_inner(addr: SocketAddr, target: &str) -> Result<Vec<u8>, HttpError> {
    let mut stream = TcpStream::connect(addr).await?;
    let request = format!(
        "GET {target} HTTP/1.0\r\nHost: {}\r\nConnection: close\r\n\r\n",
        addr.ip()
    );
    stream.write_all(request.as_bytes()).await?;
    let mut buf = Vec::new();
    let mut chunk = [0u8; 4096];
    loop {
        let n = stream.read(&mut chunk).await?;
        if n == 0 {
            break;
        }
        buf.extend_from_slice(chunk.get(..n).unwrap_or_default());
        if buf.len() > MAX_RESPONSE {
            return Err(HttpError::Malformed("response larger than 1 MiB"));
        }
    }
    let (head_end, sep) = match find(&buf, b"\r\n\r\n") {
        Some(i) => (i, 4),
        None => (
            find(&buf, b"\n\n").ok_or(HttpError::Malformed("no end of head"))?,
            2,
        ),
    };
    let head = std::str::from_utf8(buf.get(..head_end).unwrap_or_default())
        .map_err(|_| HttpError::Malformed("head not UTF-8"))?;
    let status: u16 = head
        .lines()
        .next()
        .and_then(|l| {
            let mut p = l.split_whitespace();
            p.next().filter(|v| v.starts_with("HTTP/"))?;
            p.next()?.parse().ok()
        })
        .ok_or(HttpError::Malformed("bad status line"))?;
    if status != 200 {
        return Err(HttpError::Status(status));
    }
    Ok(buf.get(head_end + sep..).unwrap_or_default().to_vec())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn target_splits_into_path_and_pairs() {
        let (p, q) = split_target("/comm.cgi?comrdtrate=500&x");
        assert_eq!(p, "/comm.cgi");
        assert_eq!(q, vec![("comrdtrate", "500"), ("x", "")]);
        assert_eq!(split_target("/netftapi2.xml").1, vec![]);
    }

    #[tokio::test]
    async fn get_round_trip_and_404() {
        let listener = TcpListener::bind("127.0.0.1:0").await.unwrap();
        let addr = listener.local_addr().unwrap();
        let h = tokio::spawn(serve(
            listener,
            Arc::new(|t: &str| {
                if t == "/a" {
                    HttpResponse::xml("<a/>".into())
                } else {
                    HttpResponse::text(404, "no")
                }
            }),
        ));
        let body = get(addr, "/a", Duration::from_secs(2)).await.unwrap();
        assert_eq!(body, b"<a/>");
        let err = get(addr, "/b", Duration::from_secs(2)).await.unwrap_err();
        assert!(matches!(err, HttpError::Status(404)));
        h.abort();
    }
}
