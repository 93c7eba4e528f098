//! `plumepilot::inputs::mavlink_datagram` under libFuzzer: any input may be refused, none may panic.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    if let Err(e) = plumepilot::inputs::mavlink_datagram(data) {
        assert!(!e.starts_with(plumepilot::inputs::BROKEN), "{e}");
    }
});
