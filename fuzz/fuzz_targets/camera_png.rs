#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| bevrt_fuzz::run("camera_png", data));
