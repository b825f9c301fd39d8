//! Unit conversions, used only at export. Internal units are eV, Angstrom, radians.

/// 1 eV in aJ (attojoule).
pub const AJ_PER_EV: f64 = 0.160_217_663_4;
/// 1 eV/A^2 in aJ/nm^2.
pub const AJ_PER_NM2_PER_EV_PER_A2: f64 = AJ_PER_EV * 100.0;
/// 1 A in nm.
pub const NM_PER_A: f64 = 0.1;
/// 1 eV/A in nN.
pub const NN_PER_EV_PER_A: f64 = 1.602_176_634;
/// 1 eV/A^2 in N/m (J/m^2).
pub const N_PER_M_PER_EV_PER_A2: f64 = 16.021_766_34;
/// 1 eV/rad^2 in aJ/rad^2.
pub const AJ_PER_RAD2_PER_EV_PER_RAD2: f64 = AJ_PER_EV;
/// nN nm per eV (torque, bending moment: 1 eV/rad = 0.1602 nN nm).
pub const NN_NM_PER_EV: f64 = 0.160_217_663_4;
/// nN nm^2 per eV A (torsional and bending rigidity).
pub const NN_NM2_PER_EV_A: f64 = 0.016_021_766_34;
