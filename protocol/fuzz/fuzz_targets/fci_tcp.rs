#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| protocol::fci::fuzz::tcp(data));
