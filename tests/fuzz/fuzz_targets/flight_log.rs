//! `plumepilot::inputs::flight_log` under libFuzzer: any input may be refused, none may panic.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    if let Err(e) = plumepilot::inputs::flight_log(data) {
        assert!(!e.starts_with(plumepilot::inputs::BROKEN), "{e}");
    }
});
