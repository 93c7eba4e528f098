//! `plumepilot::inputs::mavlink_datagram` under libFuzzer: any input may be refused, none may panic.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let _ = plumepilot::inputs::mavlink_datagram(data);
});
