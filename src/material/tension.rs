//! Uniaxial tension of the flat sheet to failure: strain along zigzag (x) or armchair (y),
//! the lateral direction relaxed to zero stress, the shift relaxed at every state.
//! The peak of the Cauchy stress marks the homogeneous instability (ideal strength).

use super::energy_density::{Evaluation, MaterialError};
use super::sheet::{deformation_gradient, metric, Sheet};
use crate::math::{Sym2, Vec2};
use crate::units::N_PER_M_PER_EV_PER_A2;

#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Direction {
    /// Pull along x, the zigzag direction.
    Zigzag,
    /// Pull along y, the armchair direction.
    Armchair,
}

#[derive(Debug, Clone, serde::Serialize)]
pub struct TensionPoint {
    pub strain: f64,
    pub lateral_strain: f64,
    pub energy_per_atom_ev: f64,
    /// Cauchy stress along the pull (N/m).
    pub stress_n_per_m: f64,
}

/// The uniaxial state at engineering strain `e`; `lateral` is the warm start and the result.
pub fn uniaxial(
    sheet: &Sheet,
    dir: Direction,
    e: f64,
    lateral: &mut f64,
    eta: &mut Vec2,
) -> Result<(TensionPoint, Evaluation), MaterialError> {
    let strains = |t: f64| match dir {
        Direction::Zigzag => [e, t, 0.0],
        Direction::Armchair => [t, e, 0.0],
    };
    // Index of the lateral component in (xx, yy).
    let lat = match dir {
        Direction::Zigzag => 1,
        Direction::Armchair => 0,
    };
    let k = Sym2::zero();
    let mut t = *lateral;
    for it in 0..60 {
        let s = strains(t);
        let c = metric(&deformation_gradient(s[0], s[1], s[2]));
        let ev = sheet.ed.evaluate(c, k, eta)?;
        let s_lat = if lat == 0 { ev.s.xx } else { ev.s.yy };
        if s_lat.abs() < 1e-12 || it == 59 {
            if s_lat.abs() > 1e-8 {
                return Err(MaterialError::InnerRelaxation {
                    iterations: it,
                    residual: s_lat,
                    c,
                    k,
                });
            }
            *lateral = t;
            let s_pull = if lat == 0 { ev.s.yy } else { ev.s.xx };
            let stress = (1.0 + e) * s_pull / (1.0 + t) * N_PER_M_PER_EV_PER_A2;
            return Ok((
                TensionPoint {
                    strain: e,
                    lateral_strain: t,
                    energy_per_atom_ev: ev.w * sheet.ed.lattice.area_per_atom(),
                    stress_n_per_m: stress,
                },
                ev,
            ));
        }
        // dS_lat/dt = 2 d^2W/dC_lat^2 * dC_lat/dt = 4 (1 + t) T_lat,lat.
        let tan = sheet.ed.tangent(c, k, *eta)?;
        let d = 4.0 * (1.0 + t) * tan[(lat, lat)];
        let step = if d > 0.0 {
            -s_lat / d
        } else {
            -s_lat.signum() * 1e-3
        };
        t += step.clamp(-0.02, 0.02);
    }
    unreachable!("the loop returns on its last iteration")
}

#[derive(Debug, Clone, serde::Serialize)]
pub struct TensionCurve {
    pub direction: Direction,
    pub points: Vec<TensionPoint>,
    pub peak_strain: f64,
    pub peak_stress_n_per_m: f64,
    /// Why the curve ends: the topology error met beyond the peak, if any.
    pub end: String,
}

/// Tension curve with steps `step` until the stress has fallen past its peak (or the lattice
/// topology breaks), then the peak located by golden-section search to 1e-7 in strain.
pub fn tension_curve(
    sheet: &Sheet,
    dir: Direction,
    step: f64,
) -> Result<TensionCurve, MaterialError> {
    let mut points: Vec<TensionPoint> = Vec::new();
    let mut lateral = 0.0;
    let mut eta = Vec2::zeros();
    let mut end = String::from("stress fell below 90 % of its peak");
    let mut i = 0;
    loop {
        let e = step * i as f64;
        match uniaxial(sheet, dir, e, &mut lateral, &mut eta) {
            Ok((p, _)) => points.push(p),
            // Past the peak the homogeneous state may lose its topology or its inner
            // equilibrium: the curve ends there (the reason is recorded).
            Err(err @ (MaterialError::Topology(_) | MaterialError::InnerRelaxation { .. }))
                if !points.is_empty() =>
            {
                end = err.to_string();
                break;
            }
            Err(err) => return Err(err),
        }
        let peak = points
            .iter()
            .map(|p| p.stress_n_per_m)
            .fold(f64::MIN, f64::max);
        if (peak > 1.0 && points.last().unwrap().stress_n_per_m < 0.9 * peak) || e > 0.6 {
            break;
        }
        i += 1;
    }
    let imax = points
        .iter()
        .enumerate()
        .max_by(|a, b| a.1.stress_n_per_m.total_cmp(&b.1.stress_n_per_m))
        .map(|(i, _)| i)
        .expect("at least the unstrained point");
    let lo_i = imax.saturating_sub(1);
    let hi_i = (imax + 1).min(points.len() - 1);
    let (mut a, mut b) = (points[lo_i].strain, points[hi_i].strain);
    let mut lat_a = points[lo_i].lateral_strain;
    let mut stress = |e: f64| -> Result<f64, MaterialError> {
        let mut eta = Vec2::zeros();
        let (p, _) = uniaxial(sheet, dir, e, &mut lat_a, &mut eta)?;
        Ok(p.stress_n_per_m)
    };
    let gr = (5f64.sqrt() - 1.0) / 2.0;
    let mut x1 = b - gr * (b - a);
    let mut x2 = a + gr * (b - a);
    let mut f1 = stress(x1)?;
    let mut f2 = stress(x2)?;
    while b - a > 1e-7 {
        if f1 > f2 {
            b = x2;
            x2 = x1;
            f2 = f1;
            x1 = b - gr * (b - a);
            f1 = stress(x1)?;
        } else {
            a = x1;
            x1 = x2;
            f1 = f2;
            x2 = a + gr * (b - a);
            f2 = stress(x2)?;
        }
    }
    let peak_strain = 0.5 * (a + b);
    let peak_stress = stress(peak_strain)?;
    Ok(TensionCurve {
        direction: dir,
        points,
        peak_strain,
        peak_stress_n_per_m: peak_stress,
        end,
    })
}
