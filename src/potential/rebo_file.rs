//! Strict reader of the REBO-II parameter file `CH.rebo` shipped with LAMMPS.
//!
//! Layout (as LAMMPS's `pair_style rebo` reads it): comment lines starting with `#` (one of the
//! header lines must contain `REBO2`), then 65 lines `value name` in a fixed order, then a flat
//! stream of numbers (comment lines interleaved): the carbon g splines (knot count, knots, the
//! gC1 and gC2 quintic coefficients per interval), the hydrogen g spline, and the P (bicubic),
//! pi^rc and T (tricubic) tables, each preceded by its domain. Every name is checked and the
//! stream must be consumed exactly.
//!
//! Only the scalars and the g splines are used: LAMMPS rebuilds P, pi^rc and T from constants
//! in its source (see [`super::rebo`]), so the tables are read (to validate the file) and
//! dropped.

use std::path::{Path, PathBuf};

/// Scalar parameter names, in file order.
pub const SCALAR_NAMES: [&str; 65] = [
    "rcmin_CC",
    "rcmin_CH",
    "rcmin_HH",
    "rcmax_CC",
    "rcmax_CH",
    "rcmax_HH",
    "rcmaxp_CC",
    "rcmaxp_CH",
    "rcmaxp_HH",
    "smin",
    "Nmin",
    "Nmax",
    "NCmin",
    "NCmax",
    "Q_CC",
    "Q_CH",
    "Q_HH",
    "alpha_CC",
    "alpha_CH",
    "alpha_HH",
    "A_CC",
    "A_CH",
    "A_HH",
    "BIJc_CC1",
    "BIJc_CC2",
    "BIJc_CC3",
    "BIJc_CH1",
    "BIJc_CH2",
    "BIJc_CH3",
    "BIJc_HH1",
    "BIJc_HH2",
    "BIJc_HH3",
    "Beta_CC1",
    "Beta_CC2",
    "Beta_CC3",
    "Beta_CH1",
    "Beta_CH2",
    "Beta_CH3",
    "Beta_HH1",
    "Beta_HH2",
    "Beta_HH3",
    "rho_CC",
    "rho_CH",
    "rho_HH",
    "rcLJmin_CC",
    "rcLJmin_CH",
    "rcLJmin_HH",
    "rcLJmax_CC",
    "rcLJmax_CH",
    "rcLJmax_HH",
    "bLJmin_CC",
    "bLJmin_CH",
    "bLJmin_HH",
    "bLJmax_CC",
    "bLJmax_CH",
    "bLJmax_HH",
    "epsilon_CC",
    "epsilon_CH",
    "epsilon_HH",
    "sigma_CC",
    "sigma_CH",
    "sigma_HH",
    "epsilonT_CCCC",
    "epsilonT_CCCH",
    "epsilonT_HCCH",
];

#[derive(Debug, thiserror::Error)]
pub enum ReboFileError {
    #[error("cannot read REBO potential file {path}: {source}. Fix: run `make venv` (installs LAMMPS and its potentials) or pass the path of an existing CH.rebo")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: no `# REBO2` header line: this is not a REBO-II (CH.rebo) file")]
    NotRebo2 { path: PathBuf },
    #[error("{path}:{line}: expected `<value> {expected}`, found `{found}`")]
    BadScalar {
        path: PathBuf,
        line: usize,
        expected: &'static str,
        found: String,
    },
    #[error("{path}: file ends inside the scalar block (read {read} of 65 parameters)")]
    TruncatedScalars { path: PathBuf, read: usize },
    #[error("{path}:{line}: `{token}` is not a number (in {section})")]
    BadNumber {
        path: PathBuf,
        line: usize,
        token: String,
        section: &'static str,
    },
    #[error("{path}: file ends inside {section} (the number stream is truncated)")]
    TruncatedStream {
        path: PathBuf,
        section: &'static str,
    },
    #[error("{path}:{line}: {section}: {message}")]
    BadStructure {
        path: PathBuf,
        line: usize,
        section: &'static str,
        message: String,
    },
    #[error("{path}:{line}: {count} unexpected numbers after the last table (Tij)")]
    TrailingData {
        path: PathBuf,
        line: usize,
        count: usize,
    },
}

/// A piecewise quintic polynomial in x = cos(theta): on [knots[i], knots[i+1]] the value is
/// sum_k coeffs[i][k] x^k (absolute powers of x, as in LAMMPS's `Sp5th`).
#[derive(Debug, Clone, PartialEq)]
pub struct QuinticSpline {
    pub knots: Vec<f64>,
    pub coeffs: Vec<[f64; 6]>,
}

/// Everything read from CH.rebo.
#[derive(Debug, Clone)]
pub struct ReboFile {
    pub path: PathBuf,
    /// The 65 scalars in [`SCALAR_NAMES`] order.
    pub scalars: [f64; 65],
    pub g_c1: QuinticSpline,
    pub g_c2: QuinticSpline,
    pub g_h: QuinticSpline,
}

impl ReboFile {
    pub fn scalar(&self, name: &str) -> f64 {
        let i = SCALAR_NAMES
            .iter()
            .position(|n| *n == name)
            .unwrap_or_else(|| panic!("unknown REBO scalar {name}"));
        self.scalars[i]
    }

    pub fn read(path: &Path) -> Result<Self, ReboFileError> {
        let text = std::fs::read_to_string(path).map_err(|source| ReboFileError::Io {
            path: path.to_owned(),
            source,
        })?;
        Self::parse(&text, path)
    }

    pub fn parse(text: &str, path: &Path) -> Result<Self, ReboFileError> {
        let p = || path.to_owned();
        let mut lines = text.lines().enumerate().peekable();
        let mut saw_rebo2 = false;
        // Header: comments and blank lines before the first parameter.
        while let Some((_, l)) = lines.peek() {
            let t = l.trim();
            if t.starts_with('#') {
                saw_rebo2 |= t.contains("REBO2");
                lines.next();
            } else if t.is_empty() {
                lines.next();
            } else {
                break;
            }
        }
        if !saw_rebo2 {
            return Err(ReboFileError::NotRebo2 { path: p() });
        }
        let mut scalars = [0.0; 65];
        for (k, name) in SCALAR_NAMES.iter().enumerate() {
            let (ln, l) = lines
                .next()
                .ok_or(ReboFileError::TruncatedScalars { path: p(), read: k })?;
            let mut tok = l.split_whitespace();
            let value = tok.next().and_then(|v| v.parse::<f64>().ok());
            let found_name = tok.next();
            match (value, found_name, tok.next()) {
                (Some(v), Some(n), None) if n == *name && v.is_finite() => scalars[k] = v,
                _ => {
                    return Err(ReboFileError::BadScalar {
                        path: p(),
                        line: ln + 1,
                        expected: name,
                        found: l.trim().to_owned(),
                    })
                }
            }
        }
        // The rest is a flat stream of numbers; comments are skipped.
        let mut stream = NumberStream {
            tokens: lines
                .filter(|(_, l)| !l.trim_start().starts_with('#'))
                .flat_map(|(ln, l)| l.split_whitespace().map(move |t| (ln + 1, t)))
                .collect(),
            pos: 0,
            path: p(),
        };
        let (g_c1, g_c2) = {
            let sec = "the carbon g spline (gC1, gC2)";
            let knots = stream.knots(sec)?;
            let c1 = stream.quintic_coeffs(knots.len() - 1, sec)?;
            let c2 = stream.quintic_coeffs(knots.len() - 1, sec)?;
            (
                QuinticSpline {
                    knots: knots.clone(),
                    coeffs: c1,
                },
                QuinticSpline { knots, coeffs: c2 },
            )
        };
        let g_h = {
            let sec = "the hydrogen g spline (gH)";
            let knots = stream.knots(sec)?;
            let coeffs = stream.quintic_coeffs(knots.len() - 1, sec)?;
            QuinticSpline { knots, coeffs }
        };
        for sec in ["pCC", "pCH"] {
            stream.table(sec, 2, 16)?;
        }
        for sec in ["piCC", "piCH", "piHH", "Tij"] {
            stream.table(sec, 3, 64)?;
        }
        if stream.pos != stream.tokens.len() {
            return Err(ReboFileError::TrailingData {
                path: p(),
                line: stream.tokens[stream.pos].0,
                count: stream.tokens.len() - stream.pos,
            });
        }
        Ok(Self {
            path: p(),
            scalars,
            g_c1,
            g_c2,
            g_h,
        })
    }
}

struct NumberStream<'a> {
    tokens: Vec<(usize, &'a str)>,
    pos: usize,
    path: PathBuf,
}

impl NumberStream<'_> {
    fn line(&self) -> usize {
        self.tokens
            .get(self.pos.min(self.tokens.len().saturating_sub(1)))
            .map_or(0, |t| t.0)
    }

    fn next(&mut self, section: &'static str) -> Result<f64, ReboFileError> {
        let (ln, tok) =
            *self
                .tokens
                .get(self.pos)
                .ok_or_else(|| ReboFileError::TruncatedStream {
                    path: self.path.clone(),
                    section,
                })?;
        self.pos += 1;
        match tok.parse::<f64>() {
            Ok(v) if v.is_finite() => Ok(v),
            _ => Err(ReboFileError::BadNumber {
                path: self.path.clone(),
                line: ln,
                token: tok.to_owned(),
                section,
            }),
        }
    }

    fn count(&mut self, section: &'static str) -> Result<usize, ReboFileError> {
        let line = self.line();
        let v = self.next(section)?;
        if v.fract() != 0.0 || !(1.0..=64.0).contains(&v) {
            return Err(self.structure(
                line,
                section,
                format!("expected a small count, found {v}"),
            ));
        }
        Ok(v as usize)
    }

    fn structure(&self, line: usize, section: &'static str, message: String) -> ReboFileError {
        ReboFileError::BadStructure {
            path: self.path.clone(),
            line,
            section,
            message,
        }
    }

    fn knots(&mut self, section: &'static str) -> Result<Vec<f64>, ReboFileError> {
        let line = self.line();
        let n = self.count(section)?;
        if n < 2 {
            return Err(self.structure(line, section, format!("{n} knots; need at least 2")));
        }
        let knots = (0..n)
            .map(|_| self.next(section))
            .collect::<Result<Vec<_>, _>>()?;
        if knots.windows(2).any(|w| w[1] <= w[0]) {
            return Err(self.structure(line, section, format!("knots not increasing: {knots:?}")));
        }
        Ok(knots)
    }

    fn quintic_coeffs(
        &mut self,
        intervals: usize,
        section: &'static str,
    ) -> Result<Vec<[f64; 6]>, ReboFileError> {
        (0..intervals)
            .map(|_| {
                let mut c = [0.0; 6];
                for ck in &mut c {
                    *ck = self.next(section)?;
                }
                Ok(c)
            })
            .collect()
    }

    /// A table: its domain (2 numbers per dimension, preceded by their count), then one patch
    /// of `per_patch` coefficients per unit cell of the domain.
    fn table(
        &mut self,
        section: &'static str,
        dims: usize,
        per_patch: usize,
    ) -> Result<(), ReboFileError> {
        let line = self.line();
        let n = self.count(section)?;
        if n != 2 * dims {
            return Err(self.structure(
                line,
                section,
                format!("domain has {n} bounds; expected {}", 2 * dims),
            ));
        }
        let mut cells = 1usize;
        for _ in 0..dims {
            let lo = self.next(section)?;
            let hi = self.next(section)?;
            let width = hi - lo;
            if width <= 0.0 || width.fract() != 0.0 || width > 16.0 {
                return Err(self.structure(
                    line,
                    section,
                    format!("domain [{lo}, {hi}] is not a positive whole number of unit cells"),
                ));
            }
            cells *= width as usize;
        }
        for _ in 0..cells * per_patch {
            self.next(section)?;
        }
        Ok(())
    }
}

/// The CH.rebo of the installed LAMMPS: `$CNTQC_REBO_FILE` if set, else the file inside the
/// project's Python environment (`make venv`): `$CNTQC_VENV`, default
/// `$CNTQC_CACHE/venv`, default `~/.cache/cntqc/venv`.
pub fn default_rebo_path() -> Result<PathBuf, String> {
    if let Ok(p) = std::env::var("CNTQC_REBO_FILE") {
        return Ok(PathBuf::from(p));
    }
    let venv = std::env::var("CNTQC_VENV").map(PathBuf::from).or_else(|_| {
        std::env::var("CNTQC_CACHE")
            .map(PathBuf::from)
            .or_else(|_| std::env::var("HOME").map(|h| PathBuf::from(h).join(".cache/cntqc")))
            .map(|c| c.join("venv"))
    });
    if let Ok(venv) = &venv {
        if let Ok(entries) = std::fs::read_dir(venv.join("lib")) {
            for e in entries.flatten() {
                let p = e
                    .path()
                    .join("site-packages/lammps/share/lammps/potentials/CH.rebo");
                if p.is_file() {
                    return Ok(p);
                }
            }
        }
    }
    Err(format!(
        "CH.rebo of the installed LAMMPS not found (looked in {}). Fix: run `make venv` \
         (installs the pinned PyPI lammps package), or set CNTQC_REBO_FILE=/path/to/CH.rebo",
        venv.map(|v| v.display().to_string())
            .unwrap_or_else(|_| "no environment: HOME unset".into())
    ))
}
