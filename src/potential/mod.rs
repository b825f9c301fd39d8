//! REBO-II (Brenner 2002) as LAMMPS's `pair_style rebo` evaluates it: the strict file reader,
//! spline building blocks, and the energy of a three-coordinated carbon lattice site.

pub mod rebo;
pub mod rebo_file;
pub mod splines;

pub use rebo::{Cutoff, Rebo, TopologyError};
pub use rebo_file::{default_rebo_path, ReboFile, ReboFileError};
