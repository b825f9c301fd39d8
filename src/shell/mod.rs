//! The quasi-continuum shell: each wall a smooth surface over the flat reference sheet,
//! discretised by cubic B-splines (periodic around the circumference, open or periodic along
//! the axis), its energy the integral of W(C, K) from [`crate::material`].
//!
//! Data flow: [`bspline`] (bases) and [`quadrature`] (rules) -> [`wall`] (per-point data,
//! kinematics, energy and gradient kernels) -> [`relax`] (L-BFGS); [`vdw`] couples two walls
//! by the homogenised Lennard-Jones energy; [`tube`] assembles walls and vdW pairs into one
//! energy over one DOF vector; [`loads`] says what a load (compression, torsion, bending)
//! holds and how it moves the end rows, and [`loading`] steps it.

pub mod bridge;
pub mod bspline;
pub mod contact;
pub mod escape;
pub mod loading;
pub mod loads;
pub mod plbfgs;
pub mod precond;
pub mod quadrature;
pub mod relax;
pub mod tube;
pub mod vdw;
pub mod vdw_local;
pub mod wall;

pub use bridge::{BridgeError, BridgeGeometry, BridgeSettings, BridgeTerm};
pub use relax::{
    minimize, relax_wall, Objective, PreconditionerKind, RelaxOptions, RelaxReport, Termination,
};
pub use tube::{
    EnergyParts, PairTerm, Tube, TubeError, TubeObjective, TubeState, VdwModel, VdwSettings,
    VdwTerm, WallPairs,
};
pub use vdw::{LennardJones, VdwError, VdwPair};
pub use vdw_local::{LocalVdwPair, SheetPotential};
pub use wall::{
    compute_element_energy, compute_element_energy_gradient_into, compute_wall_energy,
    compute_wall_energy_gradient_into, AxialEnds, AxialGrading, ShellError, Wall, WallMesh,
};
