//! The HTTP/1.x framing of XML-RPC (one request, one response, `Content-Length` bodies; no
//! chunked encoding: neither Python's `xmlrpc` nor rosmaster sends it). [`HttpDecoder`] takes
//! bytes as they arrive and yields the message once whole, within [`MAX_HEAD_LEN`] and
//! [`MAX_BODY_LEN`].

use super::Ros1Error;

/// Largest request/status line plus headers accepted.
pub const MAX_HEAD_LEN: usize = 16 * 1024;
/// Largest body accepted (a ROS master's `getSystemState` on a big system is ~100 KiB).
pub const MAX_BODY_LEN: usize = 1 << 20;

/// One HTTP request or response.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct HttpMessage {
    /// The first line (`POST /RPC2 HTTP/1.1` or `HTTP/1.1 200 OK`).
    pub start_line: String,
    /// Header names (lower case) and values.
    pub headers: Vec<(String, String)>,
    /// The body.
    pub body: Vec<u8>,
}

impl HttpMessage {
    /// A header's value.
    pub fn header(&self, name: &str) -> Option<&str> {
        self.headers
            .iter()
            .find(|(k, _)| k == name)
            .map(|(_, v)| v.as_str())
    }

    /// The status code of a response.
    pub fn status(&self) -> Result<u16, Ros1Error> {
        let mut parts = self.start_line.split(' ');
        match (parts.next(), parts.next()) {
            (Some(v), Some(code)) if v.starts_with("HTTP/1.") => code
                .parse()
                .map_err(|_| Ros1Error::Http(format!("bad status line {:?}", self.start_line))),
            _ => Err(Ros1Error::Http(format!(
                "bad status line {:?}",
                self.start_line
            ))),
        }
    }

    /// The body as UTF-8 text.
    pub fn body_text(&self) -> Result<&str, Ros1Error> {
        std::str::from_utf8(&self.body).map_err(|_| Ros1Error::NotUtf8("HTTP body"))
    }
}

/// An XML-RPC POST request.
pub fn encode_request(host: &str, path: &str, body: &str) -> Vec<u8> {
    format!(
        "POST {path} HTTP/1.1\r\nHost: {host}\r\nUser-Agent: hrc-bridge\r\nContent-Type: text/xml\r\nContent-Length: {}\r\nConnection: close\r\n\r\n{body}",
        body.len()
    )
    .into_bytes()
}

/// A response with an XML body (`status` 200 for XML-RPC, faults included).
pub fn encode_response(status: u16, reason: &str, body: &str) -> Vec<u8> {
    format!(
        "HTTP/1.1 {status} {reason}\r\nServer: hrc-bridge\r\nContent-Type: text/xml\r\nContent-Length: {}\r\nConnection: close\r\n\r\n{body}",
        body.len()
    )
    .into_bytes()
}

/// Incremental decoder of one HTTP message.
#[derive(Debug, Clone, Default)]
pub struct HttpDecoder {
    buf: Vec<u8>,
}

fn find_head_end(b: &[u8]) -> Option<usize> {
    b.windows(4).position(|w| w == b"\r\n\r\n")
}

impl HttpDecoder {
    /// An empty decoder.
    pub fn new() -> Self {
        Self::default()
    }

    /// Appends received bytes.
    pub fn extend(&mut self, bytes: &[u8]) {
        self.buf.extend_from_slice(bytes);
    }

    /// The message, once whole; `Ok(None)` while more bytes are needed. With `eof`, a
    /// message without `Content-Length` ends at the end of the stream.
    pub fn decode(&mut self, eof: bool) -> Result<Option<HttpMessage>, Ros1Error> {
        let Some(end) = find_head_end(&self.buf) else {
            if self.buf.len() > MAX_HEAD_LEN {
                return Err(Ros1Error::TooLong {
                    what: "HTTP head",
                    len: self.buf.len(),
                    max: MAX_HEAD_LEN,
                });
            }
            if eof {
                return Err(Ros1Error::Http("stream ended inside the HTTP head".into()));
            }
            return Ok(None);
        };
        if end > MAX_HEAD_LEN {
            return Err(Ros1Error::TooLong {
                what: "HTTP head",
                len: end,
                max: MAX_HEAD_LEN,
            });
        }
        let head = std::str::from_utf8(self.buf.get(..end).unwrap_or_default())
            .map_err(|_| Ros1Error::NotUtf8("HTTP head"))?;
        let mut lines = head.split("\r\n");
        let start_line = lines.next().unwrap_or_default().to_owned();
        if start_line.is_empty() {
            return Err(Ros1Error::Http("empty start line".into()));
        }
        let mut headers = Vec::new();
        for l in lines {
            let Some((k, v)) = l.split_once(':') else {
                return Err(Ros1Error::Http(format!(
                    "header line without ':': {:?}",
                    l.chars().take(64).collect::<String>()
                )));
            };
            headers.push((k.trim().to_ascii_lowercase(), v.trim().to_owned()));
        }
        if headers
            .iter()
            .any(|(k, v)| k == "transfer-encoding" && !v.eq_ignore_ascii_case("identity"))
        {
            return Err(Ros1Error::Http("transfer-encoding is not supported".into()));
        }
        let body_start = end + 4;
        let available = self.buf.len() - body_start;
        let len = match headers.iter().find(|(k, _)| k == "content-length") {
            Some((_, v)) => {
                let n: usize = v
                    .parse()
                    .map_err(|_| Ros1Error::Http(format!("bad content-length {v:?}")))?;
                if n > MAX_BODY_LEN {
                    return Err(Ros1Error::TooLong {
                        what: "HTTP body",
                        len: n,
                        max: MAX_BODY_LEN,
                    });
                }
                if available < n {
                    if eof {
                        return Err(Ros1Error::Truncated {
                            what: "HTTP body",
                            need: n - available,
                        });
                    }
                    return Ok(None);
                }
                n
            }
            None => {
                if available > MAX_BODY_LEN {
                    return Err(Ros1Error::TooLong {
                        what: "HTTP body",
                        len: available,
                        max: MAX_BODY_LEN,
                    });
                }
                if !eof {
                    return Ok(None);
                }
                available
            }
        };
        let body = self
            .buf
            .get(body_start..body_start + len)
            .map(<[u8]>::to_vec)
            .unwrap_or_default();
        self.buf.drain(..body_start + len);
        Ok(Some(HttpMessage {
            start_line,
            headers,
            body,
        }))
    }
}
