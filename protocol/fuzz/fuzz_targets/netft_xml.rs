#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| protocol::netft::fuzz::xml(data));
