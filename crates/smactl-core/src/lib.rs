//! smactl-core: the deterministic, allocation-free hot path of smactl.
//!
//! One module per concept, pure computation only (no clock, no I/O, no Python):
//! - [`thermal`]: wire temperature from current, (2.18), (2.19), (2.38);
//! - [`mlp`]: the 1-2-1 FOR-curve network, (2.15)-(2.17);
//! - [`preisach`]: the neural Preisach model (NPM), (2.20)-(2.22), with its memory of extrema;
//! - [`classical`]: the classical numerical Preisach model, (2.6)-(2.14), the baseline;
//! - [`ekf`]: the adaptive NPM, an iterated EKF on the active curves, (2.23)-(2.33);
//! - [`mpc`]: Levenberg-Marquardt MPC over thermal model + NPM, (2.37)-(2.40);
//! - [`pid`]: the PID baseline with anti-windup;
//! - [`controller`]: one actuator's whole control step, and the batch step over many;
//! - [`correction`]: the output correction (how the measured strain feeds the prediction) and
//!   the lost-model test;
//! - [`predict`]: the predictions of a recorded run (`smactl predict`);
//! - [`record`]: the per-period record (every logged field once: type, unit, meaning);
//! - [`train`]: LM training of one FOR-curve network (identification);
//! - [`model`]: the versioned JSON model file;
//! - [`plant`]: the simulated SMA wire that is *not* the controller's model;
//! - [`rng`]: the seeded generators (SplitMix64, xoshiro256**) behind every random number;
//! - [`sensing`]: Nitinol strain-gauge signal chain and force (Chapter 3);
//! - [`example`]: a wire made of the model's own equations, for tests and benchmarks.
//!
//! Errors are values ([`Error`]); no function panics on finite or non-finite input.

pub mod classical;
pub mod controller;
pub mod correction;
pub mod ekf;
pub mod error;
pub mod example;
pub mod mlp;
pub mod model;
pub mod mpc;
pub mod pid;
pub mod plant;
pub mod predict;
pub mod preisach;
pub mod record;
pub mod rng;
pub mod sensing;
pub mod thermal;
pub mod train;

pub use error::Error;

/// The case count of a property whose default is `default`: `PROPTEST_CASES` when set (the long
/// runs by hand, fuzz/README.md), so every property of the crate follows it.
#[cfg(test)]
pub(crate) fn proptest_cases(default: u32) -> proptest::test_runner::Config {
    let cases = std::env::var("PROPTEST_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default);
    proptest::test_runner::Config::with_cases(cases)
}
