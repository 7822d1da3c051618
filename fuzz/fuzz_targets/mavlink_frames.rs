#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| trackdrop_fuzzing::mavlink_frames(data));
