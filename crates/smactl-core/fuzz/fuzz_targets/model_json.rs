//! A model file: `ModelFile::from_json` refuses it or gives a model whose controller (if the
//! core builds one) steps safely.
#![no_main]
use libfuzzer_sys::fuzz_target;
use smactl_core::controller::{Controller, ControllerSettings};
use smactl_core::model::ModelFile;

#[path = "common.rs"]
mod common;

fuzz_target!(|data: &[u8]| {
    let text = String::from_utf8_lossy(data);
    if let Ok(m) = ModelFile::from_json(&text) {
        assert!(m.to_npm().is_ok());
        if let Ok(mut c) = Controller::new(&m, ControllerSettings::default()) {
            common::drive(&mut c);
        }
    }
});
