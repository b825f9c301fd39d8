//! Shared helpers of the integration tests.
#![allow(dead_code)]

use cntqc::potential::{default_rebo_path, Cutoff, Rebo};

/// The installed LAMMPS's CH.rebo (the tests need it: `make test` installs it first).
pub fn rebo(cutoff: Cutoff) -> Rebo {
    let path = default_rebo_path().unwrap_or_else(|e| panic!("{e}"));
    Rebo::load(&path, cutoff).unwrap_or_else(|e| panic!("{e}"))
}

/// A small deterministic generator (xorshift64*), so tests need no `rand`.
pub struct Rng(u64);

impl Rng {
    pub fn new(seed: u64) -> Self {
        Self(seed.max(1))
    }
    /// Uniform in [-1, 1).
    pub fn sym(&mut self) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        let v = self.0.wrapping_mul(0x2545_f491_4f6c_dd1d);
        (v >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
    }
}

pub fn rel_close(a: f64, b: f64, rel: f64, scale: f64) -> bool {
    (a - b).abs() <= rel * a.abs().max(b.abs()).max(scale)
}
