//! Bridge-law calibration (stage two): records from LAMMPS, argmin fits, parameter file.
