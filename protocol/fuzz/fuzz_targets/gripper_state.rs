#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| protocol::fci::fuzz::gripper_state(data));
