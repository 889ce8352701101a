//! A cancel-safe async reader that cuts a TCP stream into messages with `protocol`'s framer.

use protocol::fci::{FciError, FrameHeader, Framer};
use tokio::io::{AsyncRead, AsyncReadExt};

/// Reads whole messages (header included) from an async byte stream.
#[derive(Debug)]
pub struct MessageReader<H> {
    framer: Framer<H>,
    pending: Vec<u8>,
    buf: Box<[u8]>,
}

/// Why reading a message failed.
#[derive(Debug, thiserror::Error)]
pub enum ReadError {
    /// Socket error.
    #[error("i/o: {0}")]
    Io(#[from] std::io::Error),
    /// The bytes do not frame (size field out of range).
    #[error("framing: {0}")]
    Framing(#[from] FciError),
}

impl<H: FrameHeader> MessageReader<H> {
    /// A reader accepting messages up to `max_message` bytes.
    pub fn new(max_message: usize) -> Self {
        Self {
            framer: Framer::new(max_message),
            pending: Vec::new(),
            buf: vec![0u8; 16 * 1024].into_boxed_slice(),
        }
    }

    /// The next message, or `None` on a clean end of stream. Cancel-safe.
    pub async fn next<S: AsyncRead + Unpin>(
        &mut self,
        stream: &mut S,
    ) -> Result<Option<(H, Vec<u8>)>, ReadError> {
        loop {
            if !self.pending.is_empty() {
                let took = self.framer.push(&self.pending);
                self.pending.drain(..took);
            }
            if let Some(m) = self.framer.next_message()? {
                return Ok(Some((m.header, m.bytes.to_vec())));
            }
            if !self.pending.is_empty() {
                return Err(ReadError::Framing(FciError::MessageTooLarge {
                    size: self.framer.buffered() + self.pending.len(),
                    max: self.framer.max_message(),
                }));
            }
            let n = stream.read(&mut self.buf).await?;
            if n == 0 {
                return Ok(None);
            }
            self.pending
                .extend_from_slice(self.buf.get(..n).unwrap_or(&[]));
        }
    }
}
