//! Lattice kinematics: the graphene reference lattice and the exponential Cauchy-Born map.

pub mod ecb;
pub mod graphene;

pub use ecb::{LocalFrame, MetricError};
pub use graphene::{Chirality, ReferenceLattice};
