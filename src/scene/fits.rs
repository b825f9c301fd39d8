//! Rigidities and critical loads from a load path's (load, reaction) points: the initial
//! slope (quadratic fit through the origin), the first drop of the reaction, and the
//! continuous two-segment fit whose slopes are the pre- and post-buckling rigidities and
//! whose break is the critical load. Converged states only.

use crate::shell::loading::StepRecord;

/// dF/dlambda at 0 by least squares F = k e + b e^2 over the converged states with
/// 0 < load <= e_max, the abscissa e taken from `measure` (the load, or the middle-half
/// load).
pub fn initial_rigidity(
    records: &[StepRecord],
    e_max: f64,
    measure: fn(&StepRecord) -> f64,
) -> Option<f64> {
    let pts: Vec<(f64, f64)> = records
        .iter()
        .filter(|r| {
            r.load > 0.0 && r.load <= e_max * (1.0 + 1e-12) && r.converged && measure(r).is_finite()
        })
        .map(|r| (measure(r), r.reaction))
        .collect();
    match pts.len() {
        0 => None,
        1 => Some(pts[0].1 / pts[0].0),
        _ => {
            let (mut s22, mut s23, mut s33, mut s2f, mut s3f) = (0.0, 0.0, 0.0, 0.0, 0.0);
            for (e, f) in pts {
                s22 += e * e;
                s23 += e * e * e;
                s33 += e * e * e * e;
                s2f += e * f;
                s3f += e * e * f;
            }
            let det = s22 * s33 - s23 * s23;
            Some((s2f * s33 - s3f * s23) / det)
        }
    }
}

/// Load of the last converged state before the reaction first drops by more than 5 % (a
/// snap: compression's shell buckling).
pub fn first_drop(records: &[StepRecord]) -> Option<f64> {
    let converged: Vec<&StepRecord> = records.iter().filter(|r| r.converged).collect();
    converged
        .windows(2)
        .find(|w| w[0].reaction > 0.0 && w[1].reaction < 0.95 * w[0].reaction)
        .map(|w| w[0].load)
}

/// The continuous two-segment fit F = k_pre min(e, e_c) + k_post max(e - e_c, 0) through
/// the origin.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct TwoSegments {
    pub rigidity_pre: f64,
    pub rigidity_post: f64,
    /// The break e_c (a recorded load) and the fitted reaction there.
    pub critical_load: f64,
    pub critical_reaction: f64,
    /// RMS residual of the fit, relative to the largest |reaction|.
    pub rms_residual_rel: f64,
}

/// Least-squares [`TwoSegments`] over the converged states (the relaxed state included as
/// the origin), the break searched over the recorded loads with at least two states on
/// either side of it. `None` with fewer than five converged states, or when the best fit
/// has no softening of at least `min_softening` (k_post <= (1 - min_softening) k_pre), so
/// that a path that stays on its pre-buckling branch reports no critical load.
pub fn two_segments(records: &[StepRecord], min_softening: f64) -> Option<TwoSegments> {
    let pts: Vec<(f64, f64)> = records
        .iter()
        .filter(|r| r.converged && r.load.is_finite() && r.reaction.is_finite())
        .map(|r| (r.load, r.reaction))
        .collect();
    if pts.len() < 5 {
        return None;
    }
    let scale = pts
        .iter()
        .map(|p| p.1.abs())
        .fold(0.0, f64::max)
        .max(1e-300);
    let mut best: Option<(f64, TwoSegments)> = None;
    for c in 2..pts.len() - 2 {
        let ec = pts[c].0;
        // Normal equations of F = k1 u + k2 v, u = min(e, ec), v = max(e - ec, 0).
        let (mut uu, mut uv, mut vv, mut uf, mut vf) = (0.0, 0.0, 0.0, 0.0, 0.0);
        for &(e, f) in &pts {
            let (u, v) = (e.min(ec), (e - ec).max(0.0));
            uu += u * u;
            uv += u * v;
            vv += v * v;
            uf += u * f;
            vf += v * f;
        }
        let det = uu * vv - uv * uv;
        if det.abs() <= 1e-300 {
            continue;
        }
        let k1 = (uf * vv - vf * uv) / det;
        let k2 = (vf * uu - uf * uv) / det;
        let sse: f64 = pts
            .iter()
            .map(|&(e, f)| (f - k1 * e.min(ec) - k2 * (e - ec).max(0.0)).powi(2))
            .sum();
        if best.as_ref().is_none_or(|b| sse < b.0) {
            best = Some((
                sse,
                TwoSegments {
                    rigidity_pre: k1,
                    rigidity_post: k2,
                    critical_load: ec,
                    critical_reaction: k1 * ec,
                    rms_residual_rel: (sse / pts.len() as f64).sqrt() / scale,
                },
            ));
        }
    }
    best.map(|b| b.1).filter(|t| {
        t.rigidity_pre > 0.0 && t.rigidity_post <= (1.0 - min_softening) * t.rigidity_pre
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::shell::{EnergyParts, Termination};

    fn record(load: f64, reaction: f64, converged: bool) -> StepRecord {
        StepRecord {
            step: 0,
            target_step: 0,
            load,
            energy: EnergyParts::default(),
            reaction,
            reaction_bottom: reaction,
            mid_load: load,
            iterations: 0,
            evaluations: 0,
            restarts: 0,
            converged,
            termination: if converged {
                Termination::Converged
            } else {
                Termination::MaxIterations
            },
            gradient_rms_ev_per_a: 0.0,
            halvings: 0,
            wall_time_s: 0.0,
            preconditioner_s: 0.0,
            bridges_alive: 0.0,
            resolves: 0,
            escapes: 0,
            lowest_curvature: f64::NAN,
        }
    }

    #[test]
    fn first_drop_ignores_unconverged_states() {
        // A failed run's unconverged last record with a low reaction is no buckling.
        let failed = [
            record(0.0, 0.0, true),
            record(0.01, 10.0, true),
            record(0.02, 20.0, true),
            record(0.03, 5.0, false),
        ];
        assert_eq!(first_drop(&failed), None);
        // An unconverged state between two converged ones is skipped, not compared.
        let skipped = [
            record(0.01, 10.0, true),
            record(0.02, 1.0, false),
            record(0.03, 30.0, true),
            record(0.04, 12.0, true),
        ];
        assert_eq!(first_drop(&skipped), Some(0.03));
    }

    #[test]
    fn two_segments_recovers_a_kinked_path() {
        // Slopes 1000 and 300 with the kink at 0.0012, sampled every 0.0002, plus a wrong
        // unconverged point that must be ignored.
        let kink = |e: f64| 1000.0 * e.min(0.0012) + 300.0 * (e - 0.0012).max(0.0);
        let mut recs: Vec<StepRecord> = (0..=15)
            .map(|i| {
                let e = 2e-4 * i as f64;
                record(e, kink(e), true)
            })
            .collect();
        recs.push(record(0.0031, -50.0, false));
        let t = two_segments(&recs, 0.1).unwrap();
        assert!((t.rigidity_pre - 1000.0).abs() < 1e-9, "{t:?}");
        assert!((t.rigidity_post - 300.0).abs() < 1e-9, "{t:?}");
        assert!((t.critical_load - 0.0012).abs() < 1e-15, "{t:?}");
        assert!((t.critical_reaction - 1.2).abs() < 1e-9, "{t:?}");
        assert!(t.rms_residual_rel < 1e-12);
    }

    #[test]
    fn two_segments_reports_nothing_on_a_straight_or_short_path() {
        let line: Vec<StepRecord> = (0..10)
            .map(|i| record(0.001 * i as f64, 7.0 * i as f64, true))
            .collect();
        assert_eq!(two_segments(&line, 0.1), None);
        assert_eq!(two_segments(&line[..4], 0.1), None);
    }

    #[test]
    fn initial_rigidity_fits_a_quadratic_through_the_origin() {
        let recs: Vec<StepRecord> = (0..=6)
            .map(|i| {
                let e = 0.002 * i as f64;
                record(e, 500.0 * e - 2000.0 * e * e, true)
            })
            .collect();
        let k = initial_rigidity(&recs, 0.01, |r| r.load).unwrap();
        assert!((k - 500.0).abs() < 1e-9, "{k}");
    }
}
