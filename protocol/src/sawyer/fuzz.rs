//! Fuzz entry point (called by `protocol/fuzz/fuzz_targets/sawyer.rs` and the robustness
//! tests). A failed round-trip check panics on purpose: that is the fuzzer's finding.
#![allow(clippy::panic)]

/// Decodes a datagram; on success re-encodes and decodes again, which must give the same
/// message (bytes may differ: unknown fields are dropped, field order is canonicalised).
pub fn datagram(data: &[u8]) {
    if let Ok(first) = super::decode_datagram(data) {
        let bytes = super::encode_datagram_to_vec(&first);
        assert!(bytes.is_ok(), "valid datagram failed to encode: {bytes:?}");
        if let Ok(bytes) = bytes {
            assert_eq!(
                super::decode_datagram(&bytes),
                Ok(first),
                "Sawyer datagram round trip"
            );
        }
    }
}
