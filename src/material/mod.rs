//! Wall energy density W(C, K) from REBO-II by the exponential Cauchy-Born rule, and the
//! homogeneous states built on it (flat sheets, relaxed tubes, uniaxial tension).

pub mod energy_density;
pub mod sheet;
pub mod tension;
pub mod tube;

pub use energy_density::{EnergyDensity, Evaluation, MaterialError, ShiftGuess};
