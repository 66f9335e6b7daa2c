#![allow(clippy::needless_range_loop, clippy::neg_cmp_op_on_partial_ord)] // numeric kernels index parallel arrays; `!(x > 0)` is the NaN-safe test
//! fastcharge: degradation-aware fast charging of lithium-ion cells.
//!
//! The pieces (see `docs/architecture.md`):
//! - [`params`]: cell parameter sets as data (built-in `vtc5a`, TOML files), validated.
//! - [`model`]: SPMe + two-node thermal model: right-hand side, exact Jacobian, outputs.
//! - [`linalg`]: the O(n) banded-plus-low-rank solver for the model's Jacobian.
//! - [`integrate`]: the adaptive plant integrator and the discrete map with sensitivities.
//! - [`sim`]: protocols, the closed-loop simulator, stopping events and results.
//! - [`reference`]: readers for measured and published reference data, and validation.

pub mod bdf;
pub mod clock;
pub mod columns;
pub mod error;
pub mod fuzzing;
pub mod integrate;
pub mod linalg;
pub mod mismatch;
pub mod model;
pub mod montecarlo;
pub mod params;

pub use error::{Error, Invalid};
pub use integrate::{CellState, Stepper};
pub use model::{grid::GridSpec, Inputs, Model, ModelError, Outputs, ThermalMode};
pub use params::CellParameters;
pub mod closed_loop;
pub mod control;
pub mod cycling;
pub mod estimate;
pub mod experiment;
pub mod fit;
pub mod paper;
pub mod profile;
pub mod reference;
pub mod run;
pub mod sensors;
pub mod sim;
