#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| e2e::fuzz::run("nuscenes_list", data));
