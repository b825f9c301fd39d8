"""cntqc stage one: ASE structure builders, LAMMPS input generation and the LAMMPS runner.

Units: eV, Angstrom, radians (LAMMPS `units metal` lengths and energies).
"""

__version__ = "0.1.0"
