//! `plumepilot::inputs::onnx_model` under libFuzzer: any input may be refused, none may panic.
//! A panic inside tract's graph analysis is caught by the loader and is a
//! refusal (libfuzzer-sys's panic hook would abort on it even so: the hook
//! is silenced here; a panic that escapes still aborts the run).
#![no_main]

libfuzzer_sys::fuzz_target!(
    init: {
        std::panic::set_hook(Box::new(|_| {}));
    },
    |data: &[u8]| {
        if let Err(e) = plumepilot::inputs::onnx_model(data) {
        assert!(!e.starts_with(plumepilot::inputs::BROKEN), "{e}");
    }
    }
);
