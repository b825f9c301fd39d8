//! cntqc: multiscale mechanics of covalently bridged multi-walled carbon nanotubes.
//!
//! Units everywhere inside the library: eV, Angstrom, radians. Conversions to the paper's
//! aJ and nm happen only in [`output`] at export.
//!
//! Data flows one way, and the modules are ordered the same way:
//! [`potential`] (REBO-II) -> [`lattice`] (graphene lattice, exponential Cauchy-Born map)
//! -> [`material`] (energy density W(C, K)) -> [`shell`] (B-spline walls, energy and
//! gradient assembly, L-BFGS relaxation, loads and load stepping) -> [`morphology`]
//! (ripple amplitude, wave numbers, phase of a deformed tube) -> [`scene`] (runs a scene
//! file) -> [`output`] (tables and plots); [`calibration`] fits the bridge laws from
//! LAMMPS records.

pub mod calibration;
pub mod lattice;
pub mod material;
pub mod math;
pub mod morphology;
#[cfg(feature = "tables")]
pub mod output;
pub mod potential;
pub mod scene;
pub mod shell;
pub mod stress;
pub mod sweep;
pub mod units;
