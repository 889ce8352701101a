#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| protocol::xbus::fuzz::awinda(data));
