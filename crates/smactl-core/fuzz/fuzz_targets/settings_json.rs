//! A controller settings patch: refused, or valid settings that build a controller which steps
//! safely.
#![no_main]
use libfuzzer_sys::fuzz_target;
use smactl_core::controller::{Controller, ControllerSettings};

#[path = "common.rs"]
mod common;

fuzz_target!(|data: &[u8]| {
    let text = String::from_utf8_lossy(data);
    if let Ok(s) = ControllerSettings::from_json_over(&ControllerSettings::default(), &text) {
        let mut c = Controller::new(&common::model(), s).expect("validated settings build");
        common::drive(&mut c);
    }
});
