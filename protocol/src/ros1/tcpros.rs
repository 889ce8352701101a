//! TCPROS: after connecting, each side sends a connection header — a `u32` length, then
//! fields of `u32` length + `key=value` — and the publisher then sends messages, each a `u32`
//! length + the serialised message (all little-endian). An `error=...` field in a reply header
//! is the peer's refusal (e.g. an md5sum mismatch).

use std::collections::BTreeMap;

use super::msg::RosMessage;
use super::{MAX_FRAME_LEN, Ros1Error};

/// Largest connection header accepted (bytes after its length): a `message_definition` of the
/// messages used here is < 1 KiB; rospy's largest are a few KiB.
pub const MAX_HEADER_LEN: usize = 64 * 1024;

/// A decoded connection header (later duplicates of a key win, as in rospy).
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct ConnectionHeader {
    /// The fields.
    pub fields: BTreeMap<String, String>,
}

impl ConnectionHeader {
    /// From key/value pairs.
    pub fn from_pairs<K: Into<String>, V: Into<String>>(
        pairs: impl IntoIterator<Item = (K, V)>,
    ) -> Self {
        Self {
            fields: pairs
                .into_iter()
                .map(|(k, v)| (k.into(), v.into()))
                .collect(),
        }
    }

    /// A field.
    pub fn get(&self, key: &str) -> Option<&str> {
        self.fields.get(key).map(String::as_str)
    }

    /// A field that must be there.
    pub fn require(&self, key: &'static str) -> Result<&str, Ros1Error> {
        self.get(key).ok_or(Ros1Error::MissingField(key))
    }

    /// `Err(PeerError)` if this is an error header.
    pub fn check_error(&self) -> Result<(), Ros1Error> {
        match self.get("error") {
            Some(e) => Err(Ros1Error::PeerError(e.to_owned())),
            None => Ok(()),
        }
    }

    /// Checks the peer's `md5sum` (`*` matches anything) and `type` (`*` too) against `M`.
    pub fn check_type<M: RosMessage>(&self) -> Result<(), Ros1Error> {
        self.check_md5_type(M::MD5SUM, M::TYPE)
    }

    /// Checks the peer's `md5sum` and `type` against ours (`*` on their side matches).
    pub fn check_md5_type(&self, md5sum: &str, ty: &str) -> Result<(), Ros1Error> {
        let md5 = self.require("md5sum")?;
        if md5 != "*" && md5 != md5sum {
            return Err(Ros1Error::Mismatch {
                what: "md5sum",
                ours: md5sum.into(),
                theirs: md5.into(),
            });
        }
        if let Some(t) = self.get("type")
            && t != "*"
            && t != ty
        {
            return Err(Ros1Error::Mismatch {
                what: "type",
                ours: ty.into(),
                theirs: t.into(),
            });
        }
        Ok(())
    }

    /// The header on the wire, with its length prefix.
    pub fn encode(&self) -> Vec<u8> {
        let mut body = Vec::new();
        for (k, v) in &self.fields {
            let n = k.len() + 1 + v.len();
            body.extend_from_slice(&u32::try_from(n).unwrap_or(u32::MAX).to_le_bytes());
            body.extend_from_slice(k.as_bytes());
            body.push(b'=');
            body.extend_from_slice(v.as_bytes());
        }
        let mut out = Vec::with_capacity(4 + body.len());
        out.extend_from_slice(&u32::try_from(body.len()).unwrap_or(u32::MAX).to_le_bytes());
        out.extend_from_slice(&body);
        out
    }

    /// Decodes a header's body (the bytes after its length prefix).
    pub fn decode(body: &[u8]) -> Result<Self, Ros1Error> {
        if body.len() > MAX_HEADER_LEN {
            return Err(Ros1Error::TooLong {
                what: "connection header",
                len: body.len(),
                max: MAX_HEADER_LEN,
            });
        }
        let mut fields = BTreeMap::new();
        let mut rest = body;
        while !rest.is_empty() {
            let Some((len, tail)) = rest.split_first_chunk::<4>() else {
                return Err(Ros1Error::Truncated {
                    what: "header field length",
                    need: 4 - rest.len(),
                });
            };
            let n = u32::from_le_bytes(*len) as usize;
            if n > tail.len() {
                return Err(Ros1Error::Truncated {
                    what: "header field",
                    need: n - tail.len(),
                });
            }
            let (field, tail) = tail.split_at(n);
            rest = tail;
            let field =
                std::str::from_utf8(field).map_err(|_| Ros1Error::NotUtf8("header field"))?;
            let Some((k, v)) = field.split_once('=') else {
                return Err(Ros1Error::HeaderField(field.chars().take(64).collect()));
            };
            fields.insert(k.to_owned(), v.to_owned());
        }
        Ok(Self { fields })
    }
}

/// An error header (`error=reason`), what a publisher sends to refuse a subscriber.
pub fn error_header(reason: &str) -> Vec<u8> {
    ConnectionHeader::from_pairs([("error", reason)]).encode()
}

/// Appends one message frame (length prefix + serialised `msg`) to `buf`.
pub fn encode_frame<M: RosMessage>(msg: &M, buf: &mut Vec<u8>) {
    let start = buf.len();
    buf.extend_from_slice(&[0; 4]);
    msg.encode(buf);
    let n = u32::try_from(buf.len() - start - 4).unwrap_or(u32::MAX);
    if let Some(p) = buf.get_mut(start..start + 4) {
        p.copy_from_slice(&n.to_le_bytes());
    }
}

/// Incremental decoder of length-prefixed TCPROS frames (headers and messages alike) from a
/// byte stream: feed what the socket gave, take whole frames out. A frame longer than its
/// limit is an error at once (before its body arrives), so memory stays bounded.
#[derive(Debug, Clone)]
pub struct FrameDecoder {
    buf: Vec<u8>,
    max: usize,
}

impl FrameDecoder {
    /// A decoder of frames of at most `max` bytes.
    pub fn new(max: usize) -> Self {
        Self {
            buf: Vec::new(),
            max,
        }
    }

    /// A decoder for message frames ([`MAX_FRAME_LEN`]).
    pub fn messages() -> Self {
        Self::new(MAX_FRAME_LEN)
    }

    /// Changes the limit (e.g. from the header's to the messages' after the handshake).
    pub fn set_max(&mut self, max: usize) {
        self.max = max;
    }

    /// Appends received bytes.
    pub fn extend(&mut self, bytes: &[u8]) {
        self.buf.extend_from_slice(bytes);
    }

    /// Whether part of a frame is buffered (a peer that stops here hangs mid-message).
    pub fn is_partial(&self) -> bool {
        !self.buf.is_empty()
    }

    /// Bytes buffered.
    pub fn buffered(&self) -> usize {
        self.buf.len()
    }

    /// The next whole frame's body, if one is buffered.
    pub fn next_frame(&mut self) -> Result<Option<Vec<u8>>, Ros1Error> {
        let Some(len) = self.buf.first_chunk::<4>() else {
            return Ok(None);
        };
        let n = u32::from_le_bytes(*len) as usize;
        if n > self.max {
            return Err(Ros1Error::TooLong {
                what: "TCPROS frame",
                len: n,
                max: self.max,
            });
        }
        if self.buf.len() < 4 + n {
            return Ok(None);
        }
        let body = self
            .buf
            .get(4..4 + n)
            .map(<[u8]>::to_vec)
            .unwrap_or_default();
        self.buf.drain(..4 + n);
        Ok(Some(body))
    }
}
