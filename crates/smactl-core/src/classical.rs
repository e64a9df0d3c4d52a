//! The classical numerical Preisach model of the thesis, section 2.2, equations (2.6)-(2.14)
//! (after Mayergoyz): the baseline the neural Preisach model is compared with.
//!
//! Input `u` is the wire temperature (C), output the strain. The model is a table of measured
//! first-order-descending (FOD) samples `f(alpha_i, beta_j)` on `N` levels
//! `L_0 < L_1 < ... < L_{N-1}` (`beta_0 = L_0`, `alpha_0 = L_{N-1}` in the thesis's notation):
//! row `i` holds the FOD that starts at `alpha_i = L_i` on the major ascending branch, sampled at
//! `beta_j = L_j` for `j = 0..=i`, so `f(L_i, L_i)` lies on the major ascending branch and
//! `f(L_{N-1}, L_j)` is the major descending branch.
//!
//! **Lookup.** `f(alpha, beta)` for `beta <= alpha` between the samples is linear interpolation of
//! the neighbouring samples: bilinear on a square cell `[L_i, L_{i+1}] x [L_j, L_{j+1}]` with
//! `j < i` (all four corners exist), and on a diagonal cell (`j == i`), which is the triangle
//! `(L_i, L_i), (L_{i+1}, L_i), (L_{i+1}, L_{i+1})` because the fourth corner would have
//! `beta > alpha`, plain linear (barycentric) interpolation on that triangle. The two agree on
//! every shared edge, so the lookup is continuous; on the diagonal `f(u, u)` is linear between
//! neighbouring diagonal samples. A sample point returns the stored value exactly.
//!
//! **Memory.** The staircase of Figure 2.2 is the alternating sequence of dominant extrema
//! `alpha_1 > alpha_2 > ... ` (maxima) and `beta_1 < beta_2 < ...` (minima), stored as
//! `[alpha_1, beta_1, alpha_2, beta_2, ...]` in a fixed array ([`CAPACITY`]) with its length, so
//! [`ClassicalState`] is `Copy` and stepping never allocates. An odd length means the input is
//! decreasing from the last maximum, an even one that it is increasing from the last minimum
//! (or from `beta_0 = L_0`). The wiping-out rule (Mayergoyz): an increasing input removes every
//! pair whose maximum it reaches, a decreasing one every pair whose minimum it reaches; reaching
//! `L_0` wipes everything (all relays down).
//!
//! **Output.** With the 0/1 relays of (2.3) the all-down output is zero, while the measured one
//! is `f(L_0, L_0)`; that value is added to (2.12) and (2.14) as an offset:
//! - decreasing, (2.12): `y = f(L_0,L_0) + sum_{k<n} (f(a_k,b_k) - f(a_k,b_{k-1})) + f(a_n,u) - f(a_n,b_{n-1})`,
//! - increasing, (2.14): `y = f(L_0,L_0) + sum_{k<n} (f(a_k,b_k) - f(a_k,b_{k-1})) + f(u,u) - f(u,b_{n-1})`,
//!
//! with `b_0 = L_0`. On a Preisach-consistent table (every FOD ends at `f(L_0, L_0)`) the model
//! then reproduces the major ascending branch and every stored FOD at its samples.
//!
//! **Range and non-finite input.** The Preisach function is zero outside the triangle, so an input
//! outside `[L_0, L_{N-1}]` (including +-inf) is clamped to it: the output saturates. A NaN input
//! returns NaN and leaves the memory untouched.
//!
//! **Overflow.** Only a reversal adds an extremum. When the array is full, the innermost stored
//! loop (the most recent maximum/minimum pair, the smallest loop of the staircase) is dropped
//! before the new extremum is stored and [`ClassicalState::overflows`] counts it. The staircase
//! stays valid; the output may move by at most that small loop's contribution.

mod model;
mod resample;
mod state;
#[cfg(test)]
mod tests;

pub use model::{ClassicalPreisach, MAX_MAGNITUDE};
pub use resample::resample_fods;
pub use state::ClassicalState;

use crate::Error;
use serde::de::Error as _;
use serde::ser::SerializeStruct;
use serde::{Deserialize, Deserializer, Serialize, Serializer};

/// Number of extrema the memory holds (an even number: pairs of maximum and minimum).
pub const CAPACITY: usize = 64;
