//! Morphology of a deformed tube (PHYSICS.md section 6): per wall the ripple amplitude, the
//! circumferential wave number, the axial wavelength and the handedness of the pattern, and
//! the phase of the tube, I (uniform), II (rippling) or III (Yoshimura, diamond).
//!
//! Each wall is sampled on a regular parameter grid (`samples_per_span` per knot span, as
//! the VTU snapshots), without the clamped end zones (the first and last `clamped_rows`
//! spans). Ring j (one axial parameter value) has its own centre c_j, the mean of its
//! samples, so that a bent or Euler-buckled axis is not counted as ripple; the ring-local
//! radial deviation is d_ij = |p_ij - c_j| - mean_i |p_ij - c_j|. With n samples around,
//! d is analysed by a 2-D discrete Fourier transform over (around, along), the axial
//! direction Hann-windowed (the wall is not periodic along its axis).
//!
//! The field splits into its axially smooth part s_ij (per angle i, the least-squares
//! quadratic in the axial position: the ovalisation of a bent tube, the Brazier flattening,
//! with its growth from the grips, and the mean of one-signed dimples) and the periodic
//! rest r_ij = d_ij - s_ij, which carries ripples and the Yoshimura pattern:
//!
//! - `amplitude_a`: the largest half peak-to-peak of d over the rings (A);
//! - `smooth_amplitude_a`: the same of s (A);
//! - `periodic_amplitude_a`: the same of r (A), what the phase reads;
//! - `wave_number`: the circumferential mode m >= 2 of r with the most power at the axial
//!   modes 2 <= |q| < nb/2 (m = 0 and 1 are removed by the ring mean and, half of m = 1, by
//!   the centre; fewer than two waves along the length are no pattern, and q = 1 is where
//!   the smooth part's remainder and the window's leakage land); when r vanishes, the
//!   dominant mode of s (2 for an ovalisation);
//! - `axial_wavelength_a`: the analysed length (first to last ring) / q for the axial mode
//!   q >= 2 with the most power at that m (`None` when r vanishes: a pattern uniform along
//!   the axis); below the phase threshold these describe the imperfection, not a pattern;
//! - `helicity`: (P(m, +q) - P(m, -q)) / (P(m, +q) + P(m, -q)) at the dominant (m, q):
//!   +-1 for a single helical family (torsion ripples), 0 for a standing or diamond pattern
//!   (two families of opposite hand).
//!
//! Why the split: on a bent tube the ovalisation and the axial mean of the inward dimples
//! of a Yoshimura pattern put most of the power of d into (m = 2, q = 0), so the dominant
//! mode of d alone reads a diamond-buckled wall as merely ovalised (it did, for the 2 % sp3
//! tube bent to 0.025 nm^-1); and the ovalisation grows from the clamped ends, so removing
//! only its axial mean would leave a q = 1 "ripple" (`calibration/cntqc_calib/wall_map.py`
//! draws the field). Both cases are unit tests below.
//!
//! Phase, from the wall with the largest periodic amplitude (a uniform deformation of the
//! cross-section, such as ovalisation, is phase I however large): I if that amplitude is
//! below [`Criteria::ripple_amplitude_a`]; III if it has an axial wave whose two hands
//! carry comparable power (|helicity| < [`Criteria::diamond_helicity`]) and the dominant
//! mode m >= 3 (a diamond pattern runs across the circumference); II otherwise. These are
//! heuristics on the 2-D spectrum, not the paper's (visual) classification; the numbers are
//! reported so that other criteria can be applied.

use crate::math::Vec3;
use crate::shell::{ShellError, Tube};

/// Thresholds of the phase classification.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Criteria {
    /// Periodic amplitude above which a wall counts as buckled (A).
    pub ripple_amplitude_a: f64,
    /// |helicity| below which the pattern counts as two families of opposite hand.
    pub diamond_helicity: f64,
}

impl Default for Criteria {
    fn default() -> Self {
        Self {
            ripple_amplitude_a: 0.1,
            diamond_helicity: 0.5,
        }
    }
}

/// The morphology of one wall.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct WallMorphology {
    pub wall: usize,
    pub amplitude_a: f64,
    /// RMS of d over the analysed part of the wall (A).
    pub rms_deviation_a: f64,
    /// Of the axially smooth part s (A; module documentation).
    pub smooth_amplitude_a: f64,
    /// Of the periodic part r (A): what [`classify`] reads.
    pub periodic_amplitude_a: f64,
    pub wave_number: usize,
    pub axial_wavelength_a: Option<f64>,
    pub helicity: f64,
}

/// Phase of a tube's morphology.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub enum Phase {
    /// Phase I: uniform deformation.
    Uniform,
    /// Phase II: rippling.
    Rippling,
    /// Phase III: Yoshimura (diamond) pattern.
    Yoshimura,
}

impl Phase {
    pub fn roman(self) -> &'static str {
        match self {
            Self::Uniform => "I",
            Self::Rippling => "II",
            Self::Yoshimura => "III",
        }
    }
}

#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Morphology {
    pub walls: Vec<WallMorphology>,
    pub phase: Phase,
}

impl Morphology {
    /// The largest ripple amplitude over the walls: of the periodic part, which the phase
    /// reads (A).
    pub fn max_ripple_a(&self) -> f64 {
        self.walls
            .iter()
            .map(|w| w.periodic_amplitude_a)
            .fold(0.0, f64::max)
    }
}

/// The deviation field of a grid of `na` points around by `nb` rings (column-fastest):
/// ring-local radial deviations d_ij.
pub fn ring_deviations(points: &[Vec3], na: usize, nb: usize) -> Vec<f64> {
    let mut d = Vec::with_capacity(na * nb);
    for j in 0..nb {
        let ring = &points[j * na..(j + 1) * na];
        let c = ring.iter().sum::<Vec3>() / na as f64;
        let r: Vec<f64> = ring.iter().map(|p| (p - c).norm()).collect();
        let mean = r.iter().sum::<f64>() / na as f64;
        d.extend(r.iter().map(|x| x - mean));
    }
    d
}

/// Analyse a deviation field d (`na` around, `nb` along, column-fastest) over an axial
/// length `length_a`.
pub fn analyse_field(
    d: &[f64],
    na: usize,
    nb: usize,
    length_a: f64,
    wall: usize,
) -> WallMorphology {
    let half_spread = |ring: &[f64]| {
        let (lo, hi) = ring
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), &x| {
                (l.min(x), h.max(x))
            });
        0.5 * (hi - lo)
    };
    let na = na.max(1);
    let largest_spread = |f: &[f64]| f.chunks(na).map(half_spread).fold(0.0, f64::max);
    let amplitude_a = largest_spread(d);
    let rms_deviation_a = (d.iter().map(|x| x * x).sum::<f64>() / d.len().max(1) as f64).sqrt();
    // The smooth part: per angle, the least-squares quadratic in the axial coordinate
    // (orthonormal basis of 1, x, x^2 over the rings by Gram-Schmidt); the periodic rest.
    let basis = smooth_basis(nb);
    let mut smooth = vec![0.0; na * nb];
    for i in 0..na {
        for e in &basis {
            let c: f64 = (0..nb).map(|j| d[j * na + i] * e[j]).sum();
            for j in 0..nb {
                smooth[j * na + i] += c * e[j];
            }
        }
    }
    let r: Vec<f64> = d.iter().zip(&smooth).map(|(x, s)| x - s).collect();
    let smooth_amplitude_a = largest_spread(&smooth);
    let periodic_amplitude_a = largest_spread(&r);
    // Hann window along the axis.
    let window: Vec<f64> = (0..nb)
        .map(|j| {
            if nb < 3 {
                1.0
            } else {
                0.5 - 0.5 * (2.0 * std::f64::consts::PI * j as f64 / (nb - 1) as f64).cos()
            }
        })
        .collect();
    // Power P(m, q), m = 2..=na/2 around, q = -(nb/2)..=nb/2 along (signed: the hand), by a
    // separable transform: around each ring first, then along the axis per m.
    let qmax = (nb / 2) as i64;
    let mmax = na / 2;
    let tau = 2.0 * std::f64::consts::PI;
    // Twiddle tables: e^{-i 2 pi k / n} for the two directions.
    let twiddles = |n: usize| -> Vec<(f64, f64)> {
        (0..n)
            .map(|k| (tau * k as f64 / n as f64).sin_cos())
            .collect()
    };
    let (wa, wb) = (twiddles(na), twiddles(nb));
    let spectrum = |f: &[f64]| -> Vec<Vec<f64>> {
        let around: Vec<Vec<(f64, f64)>> = (0..nb)
            .map(|j| {
                (0..=mmax)
                    .map(|m| {
                        let (mut re, mut im) = (0.0, 0.0);
                        for i in 0..na {
                            let (sn, cs) = wa[(m * i) % na];
                            let v = f[j * na + i] * window[j];
                            re += v * cs;
                            im -= v * sn;
                        }
                        (re, im)
                    })
                    .collect()
            })
            .collect();
        let mut table = vec![vec![0.0; (2 * qmax + 1) as usize]; mmax + 1];
        for (m, row) in table.iter_mut().enumerate().skip(2) {
            for q in -qmax..=qmax {
                let (mut re, mut im) = (0.0, 0.0);
                for (j, a) in around.iter().enumerate() {
                    let (sn, cs) = wb[(q * j as i64).rem_euclid(nb as i64) as usize];
                    // (a.0 + i a.1) (cs - i sn)
                    re += a[m].0 * cs + a[m].1 * sn;
                    im += a[m].1 * cs - a[m].0 * sn;
                }
                row[(q + qmax) as usize] = re * re + im * im;
            }
        }
        table
    };
    // The axial modes of a pattern: at least two waves over the analysed length (q = 1 is
    // where the smooth part's remainder and the window's leakage land), below the Nyquist
    // bin (whose two hands are one bin).
    let q_hi = ((nb.saturating_sub(1)) / 2) as i64;
    let periodic = periodic_amplitude_a > 1e-12 + 1e-9 * amplitude_a && q_hi >= 2;
    let dominant_m = |table: &[Vec<f64>], qs: &[i64]| -> usize {
        (2..=mmax)
            .max_by(|&a, &b| {
                let p = |m: usize| {
                    qs.iter()
                        .map(|&q| table[m][(q + qmax) as usize])
                        .sum::<f64>()
                };
                p(a).total_cmp(&p(b))
            })
            .unwrap_or(0)
    };
    let (wave_number, axial_wavelength_a, helicity) = if periodic {
        let table = spectrum(&r);
        let qs: Vec<i64> = (2..=q_hi).flat_map(|q| [q, -q]).collect();
        let m = dominant_m(&table, &qs);
        let at = |q: i64| table[m][(q + qmax) as usize];
        let best_q = (2..=q_hi)
            .max_by(|&a, &b| (at(a) + at(-a)).total_cmp(&(at(b) + at(-b))))
            .unwrap_or(2);
        let (plus, minus) = (at(best_q), at(-best_q));
        (
            m,
            Some(length_a / best_q as f64),
            (plus - minus) / (plus + minus).max(1e-300),
        )
    } else {
        // Nothing periodic: the wave number of the smooth part (2 for an ovalisation).
        let table = spectrum(&smooth);
        let qs: Vec<i64> = (-qmax..=qmax).collect();
        (dominant_m(&table, &qs), None, 0.0)
    };
    WallMorphology {
        wall,
        amplitude_a,
        rms_deviation_a,
        smooth_amplitude_a,
        periodic_amplitude_a,
        wave_number,
        axial_wavelength_a,
        helicity,
    }
}

/// Orthonormal vectors over `nb` rings spanning 1, x and x^2 (x from -1 to 1 along the
/// axis), fewer when there are fewer rings.
fn smooth_basis(nb: usize) -> Vec<Vec<f64>> {
    let x: Vec<f64> = (0..nb)
        .map(|j| {
            if nb > 1 {
                2.0 * j as f64 / (nb - 1) as f64 - 1.0
            } else {
                0.0
            }
        })
        .collect();
    let mut basis: Vec<Vec<f64>> = Vec::new();
    for k in 0..3.min(nb) {
        let mut v: Vec<f64> = x.iter().map(|x| x.powi(k as i32)).collect();
        for e in &basis {
            let c: f64 = v.iter().zip(e).map(|(a, b)| a * b).sum();
            v.iter_mut().zip(e).for_each(|(a, b)| *a -= c * b);
        }
        let n = v.iter().map(|a| a * a).sum::<f64>().sqrt();
        if n > 1e-12 {
            basis.push(v.into_iter().map(|a| a / n).collect());
        }
    }
    basis
}

/// The phase of a tube from its walls' morphologies ([`Criteria`]; module documentation).
pub fn classify(walls: &[WallMorphology], criteria: &Criteria) -> Phase {
    let Some(worst) = walls
        .iter()
        .max_by(|a, b| a.periodic_amplitude_a.total_cmp(&b.periodic_amplitude_a))
    else {
        return Phase::Uniform;
    };
    if worst.periodic_amplitude_a < criteria.ripple_amplitude_a {
        Phase::Uniform
    } else if worst.axial_wavelength_a.is_some()
        && worst.helicity.abs() < criteria.diamond_helicity
        && worst.wave_number >= 3
    {
        Phase::Yoshimura
    } else {
        Phase::Rippling
    }
}

/// The part of each wall that [`analyse`] looks at.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum AxialWindow {
    /// All but this many knot spans at each end (the clamped rows of a grip load).
    WithoutEnds(usize),
    /// The middle fraction of the length (four-point bending: the span between the
    /// loading rollers, without the dents of their contacts).
    Middle(f64),
}

/// Analyse every wall of `tube` at `dofs`, sampled `samples_per_span` times per knot span,
/// over the axial `window`.
pub fn analyse(
    tube: &Tube,
    dofs: &[f64],
    samples_per_span: usize,
    window: AxialWindow,
    criteria: &Criteria,
) -> Result<Morphology, ShellError> {
    let per = samples_per_span.max(1);
    let mut walls = Vec::with_capacity(tube.walls().len());
    for (w, wall) in tube.walls().iter().enumerate() {
        let (pts, [na, nb]) = wall.surface_grid(&tube.wall_dofs(w, dofs), per)?;
        let (j0, j1) = match window {
            AxialWindow::WithoutEnds(rows) => {
                let skip = (rows * per).min(nb / 2);
                (skip, nb - skip)
            }
            AxialWindow::Middle(f) => {
                let (last, half) = ((nb - 1) as f64, 0.5 * f.clamp(0.0, 1.0));
                let j0 = ((0.5 - half) * last).round() as usize;
                let j1 = (((0.5 + half) * last).round() as usize + 1).min(nb);
                (j0, j1.max(j0 + 1))
            }
        };
        let free = &pts[j0 * na..j1 * na];
        let rings = j1 - j0;
        let d = ring_deviations(free, na, rings);
        let length =
            wall.mesh().length_a * (rings.saturating_sub(1)) as f64 / (nb - 1).max(1) as f64;
        walls.push(analyse_field(&d, na, rings, length, w));
    }
    let phase = classify(&walls, criteria);
    Ok(Morphology { walls, phase })
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    fn field(na: usize, nb: usize, f: impl Fn(f64, f64) -> f64) -> Vec<f64> {
        let mut d = Vec::new();
        for j in 0..nb {
            for i in 0..na {
                d.push(f(2.0 * PI * i as f64 / na as f64, j as f64 / nb as f64));
            }
        }
        d
    }

    #[test]
    fn a_helical_ripple_is_phase_two_with_its_wave_number_wavelength_and_hand() {
        let (na, nb, length) = (48, 60, 300.0);
        // m = 5 around, 6 waves along, one hand.
        let d = field(na, nb, |t, s| 0.3 * (5.0 * t + 2.0 * PI * 6.0 * s).cos());
        let w = analyse_field(&d, na, nb, length, 0);
        // The sampled peak-to-peak of one ring falls a little short of 2 x 0.3.
        assert!((w.amplitude_a - 0.3).abs() < 0.005, "{w:?}");
        assert_eq!(w.wave_number, 5);
        assert_eq!(w.axial_wavelength_a, Some(50.0));
        assert!(w.helicity.abs() > 0.99, "{w:?}");
        assert_eq!(classify(&[w], &Criteria::default()), Phase::Rippling);
    }

    #[test]
    fn a_diamond_pattern_is_phase_three_and_a_small_one_phase_one() {
        let (na, nb, length) = (48, 60, 300.0);
        // Two families of opposite hand with sharp folds: |cos| ridges, m = 4.
        let diamond = |a: f64| {
            move |t: f64, s: f64| {
                a * ((4.0 * t + 2.0 * PI * 5.0 * s).cos().abs()
                    + (4.0 * t - 2.0 * PI * 5.0 * s).cos().abs()
                    - 4.0 / PI)
            }
        };
        let w = analyse_field(&field(na, nb, diamond(0.2)), na, nb, length, 3);
        println!("{w:?}");
        assert!(w.helicity.abs() < 0.1, "{w:?}");
        assert!(w.axial_wavelength_a.is_some());
        assert_eq!(classify(&[w], &Criteria::default()), Phase::Yoshimura);
        let small = analyse_field(&field(na, nb, diamond(0.01)), na, nb, length, 3);
        assert_eq!(classify(&[small], &Criteria::default()), Phase::Uniform);
    }

    #[test]
    fn ovalisation_is_uniform_deformation_and_an_axial_wave_of_it_a_ripple() {
        let (na, nb, length) = (48, 60, 300.0);
        // The Brazier flattening: m = 2, the same all along.
        let oval = analyse_field(
            &field(na, nb, |t, _| 0.5 * (2.0 * t).cos()),
            na,
            nb,
            length,
            0,
        );
        assert_eq!((oval.wave_number, oval.axial_wavelength_a), (2, None));
        assert!(oval.smooth_amplitude_a > 0.49 && oval.periodic_amplitude_a < 1e-12);
        assert_eq!(
            classify(std::slice::from_ref(&oval), &Criteria::default()),
            Phase::Uniform
        );
        // m = 2 with 5 waves along is a ripple; beside the ovalised wall it decides.
        let wave = analyse_field(
            &field(na, nb, |t, s| {
                0.2 * (2.0 * t).cos() * (2.0 * PI * 5.0 * s).cos()
            }),
            na,
            nb,
            length,
            1,
        );
        assert_eq!((wave.wave_number, wave.axial_wavelength_a), (2, Some(60.0)));
        assert_eq!(
            classify(&[oval, wave], &Criteria::default()),
            Phase::Rippling
        );
    }

    #[test]
    fn an_ovalisation_growing_from_the_grips_stays_uniform_deformation() {
        // The Brazier flattening of a bent tube between clamped ends: zero at the grips,
        // full in the middle, and a slight tilt. Removing only its axial mean would leave
        // a one-wave "ripple" of up to 0.4 A with P(+1) = P(-1): a false phase II.
        let (na, nb, length) = (48, 60, 300.0);
        let f = |t: f64, s: f64| {
            let x = 2.0 * s - 1.0;
            0.6 * (1.0 - x * x) * (1.0 + 0.1 * x) * (2.0 * t).cos()
        };
        let w = analyse_field(&field(na, nb, f), na, nb, length, 9);
        assert!(w.smooth_amplitude_a > 0.55, "{w:?}");
        // What the quadratic leaves is the profile's cubic part: 0.02 A.
        assert!(w.periodic_amplitude_a < 0.03, "{w:?}");
        assert_eq!(classify(&[w], &Criteria::default()), Phase::Uniform);
        // A growing ovalisation plus an m = 2 wave of 6 along: the wave is found.
        let g = |t: f64, s: f64| f(t, s) + 0.15 * (2.0 * t).cos() * (2.0 * PI * 6.0 * s).cos();
        let w = analyse_field(&field(na, nb, g), na, nb, length, 9);
        assert_eq!((w.wave_number, w.axial_wavelength_a), (2, Some(50.0)));
        assert!((w.periodic_amplitude_a - 0.15).abs() < 0.02, "{w:?}");
        assert_eq!(classify(&[w], &Criteria::default()), Phase::Rippling);
    }

    #[test]
    fn dimples_on_the_compressed_side_of_an_ovalised_wall_are_a_diamond_pattern() {
        // As on the outer wall of a bent tube (wall_map.py's picture): inward dimples at
        // theta = 0, 5 along; two flanking rows at +-0.8 rad half a wave out of step; and
        // the Brazier ovalisation. The dimples' axial mean and the ovalisation put most of
        // the power of d into (m = 2, q = 0), which alone would read as ovalisation.
        let (na, nb, length) = (48, 60, 300.0);
        let near = |t: f64, c: f64, w: f64| {
            let a = (t - c + PI).rem_euclid(2.0 * PI) - PI;
            (-(a / w).powi(2)).exp()
        };
        let f = |t: f64, s: f64| {
            let wave = (2.0 * PI * 5.0 * s).cos();
            -1.5 * near(t, 0.0, 0.35) * (1.0 + wave)
                - 1.0 * (near(t, 0.8, 0.3) + near(t, -0.8, 0.3)) * (1.0 - wave)
                + 1.2 * (2.0 * t).cos()
        };
        let d = field(na, nb, f);
        let w = analyse_field(&d, na, nb, length, 9);
        assert!(w.smooth_amplitude_a > 1.0, "{w:?}");
        assert!(w.periodic_amplitude_a > 1.0, "{w:?}");
        assert!(w.wave_number >= 3, "{w:?}");
        assert_eq!(w.axial_wavelength_a, Some(60.0));
        assert!(w.helicity.abs() < 0.1, "{w:?}");
        assert_eq!(classify(&[w], &Criteria::default()), Phase::Yoshimura);
        // Without the dimples: the same ovalisation, phase I.
        let oval = analyse_field(
            &field(na, nb, |t, _| 1.2 * (2.0 * t).cos()),
            na,
            nb,
            length,
            9,
        );
        assert_eq!(classify(&[oval], &Criteria::default()), Phase::Uniform);
    }

    #[test]
    fn ring_deviations_ignore_a_bent_axis_and_an_offset() {
        // Circles of radius 5 whose centres follow an arc and whose planes turn with it:
        // no deviation.
        let (na, nb) = (32, 20);
        let mut pts = Vec::new();
        for j in 0..nb {
            let a = 0.02 * j as f64;
            let centre = Vec3::new(100.0 * (1.0 - a.cos()), 3.0, 100.0 * a.sin());
            let (ex, ez) = (Vec3::new(a.cos(), 0.0, -a.sin()), Vec3::y());
            for i in 0..na {
                let t = 2.0 * PI * i as f64 / na as f64;
                pts.push(centre + (ex * t.cos() + ez * t.sin()) * 5.0);
            }
        }
        let d = ring_deviations(&pts, na, nb);
        assert!(d.iter().all(|x| x.abs() < 1e-12));
    }
}
