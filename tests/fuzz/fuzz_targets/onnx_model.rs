//! `plumepilot::inputs::onnx_model` under libFuzzer: any input may be refused, none may panic.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let _ = plumepilot::inputs::onnx_model(data);
});
