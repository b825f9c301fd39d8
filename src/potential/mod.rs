//! REBO-II (Brenner 2002) as LAMMPS's pair_style rebo evaluates it.
