//! A controller snapshot: refused, or a controller that steps safely within its own limits.
#![no_main]
use libfuzzer_sys::fuzz_target;
use smactl_core::controller::Controller;

#[path = "common.rs"]
mod common;

fuzz_target!(|data: &[u8]| {
    let text = String::from_utf8_lossy(data);
    if let Ok(mut c) = serde_json::from_str::<Controller>(&text) {
        common::drive(&mut c);
    }
});
