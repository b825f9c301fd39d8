//! The stress suite's cases: a seeded generator of small scenes and of what to do with them.
//!
//! Case `index` of suite `seed` is a pure function of the two (its own splitmix stream), so
//! any case can be replayed alone (`cntqc stress --seed S --only I`).

use serde_json::{json, Value};

use crate::shell::loading::SplitMix;

/// What a case exercises.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Family {
    /// Free relaxation from a start whose control net carries 3-D noise (0.001-0.5 A).
    PerturbedRelax,
    /// Compression through the scene's steps: strains 1e-4 to 0.3, 1 to 40 steps (huge and
    /// tiny increments), random imperfections, both preconditioners and vdW models.
    Compression,
    /// Ends held, the top end rotated about the axis by up to 2 rad.
    Twist,
    /// Ends held, stretched axially by 5-50 %: C-C bonds approach the 2 A cutoff of the
    /// three-neighbour lattice energy.
    Tension,
    /// A bridged DWCNT (sp3 or sp2, the paper's laws, 0.5-4 %) whose inner wall, grips
    /// included, is slid rigidly along the axis by 0.5-6 A: bridges break mid-step.
    BridgeBreak,
    /// Near-degenerate elements: 3-4 columns around, axial spans of 0.3-1 A, or one
    /// control point moved almost onto its neighbour.
    Degenerate,
    /// A valid scene with one defect (a missing or unknown field, a wrong type, a
    /// non-physical value, truncated text): must be rejected with a message.
    Malformed,
}

impl Family {
    pub const ALL: [Family; 7] = [
        Self::PerturbedRelax,
        Self::Compression,
        Self::Twist,
        Self::Tension,
        Self::BridgeBreak,
        Self::Degenerate,
        Self::Malformed,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Self::PerturbedRelax => "perturbed_relax",
            Self::Compression => "compression",
            Self::Twist => "twist",
            Self::Tension => "tension",
            Self::BridgeBreak => "bridge_break",
            Self::Degenerate => "degenerate",
            Self::Malformed => "malformed",
        }
    }

    /// Whether the case runs the solver (all but [`Self::Malformed`]).
    pub fn solves(self) -> bool {
        self != Self::Malformed
    }
}

/// What is done with the scene after it is built.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Action {
    /// Free relaxation from the coaxial start plus uniform 3-D noise of `noise_a` on every
    /// DOF, and, if `collapse` is given, control point (wall, i, j) moved to within the
    /// fraction `f` of the distance to its neighbour (i + 1, j).
    Relax {
        noise_a: f64,
        collapse: Option<(usize, usize, usize, f64)>,
    },
    /// Free relaxation, then the scene's compression steps.
    Compress,
    /// Free relaxation, then the end rows held at the relaxed state mapped by: a rotation
    /// by `twist_rad` times the axial fraction, an axial stretch, and a rigid axial slide of
    /// the innermost wall by `slide_a`; one minimisation (re-solved while bridges break).
    Hold {
        twist_rad: f64,
        stretch: f64,
        slide_a: f64,
    },
    /// Parse and check only; the scene text carries the defect `mutation`.
    Parse { mutation: String },
}

/// One generated case.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Case {
    pub index: usize,
    pub family: Family,
    /// The scene as the solver reads it (JSON text; malformed for [`Family::Malformed`]).
    pub scene_text: String,
    pub action: Action,
}

/// Uniform numbers from the suite's splitmix stream.
struct Draw(SplitMix);

impl Draw {
    fn unit(&mut self) -> f64 {
        0.5 * (self.0.next_symmetric() + 1.0)
    }
    fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.unit()
    }
    fn log_range(&mut self, lo: f64, hi: f64) -> f64 {
        (lo.ln() + (hi.ln() - lo.ln()) * self.unit()).exp()
    }
    fn below(&mut self, n: usize) -> usize {
        ((self.unit() * n as f64) as usize).min(n - 1)
    }
    fn pick<T: Clone>(&mut self, items: &[T]) -> T {
        items[self.below(items.len())].clone()
    }
    fn chance(&mut self, p: f64) -> bool {
        self.unit() < p
    }
}

/// The family of case `index`: malformed scenes are cheap, so one case in five is one; the
/// rest cycle through the solving families.
pub fn family_of(index: usize) -> Family {
    if index % 5 == 4 {
        Family::Malformed
    } else {
        let solving = &Family::ALL[..6];
        solving[(index - index / 5) % solving.len()]
    }
}

/// Case `index` of the suite seeded `seed`.
pub fn case(seed: u64, index: usize) -> Case {
    let stream = seed
        .wrapping_mul(0x9E37_79B9_7F4A_7C15)
        .wrapping_add(index as u64);
    let mut d = Draw(SplitMix::new(stream));
    let family = family_of(index);
    let (scene, action) = match family {
        Family::PerturbedRelax => {
            let scene = random_scene(&mut d, index, false);
            let noise_a = d.log_range(1e-3, 0.5);
            (
                scene,
                Action::Relax {
                    noise_a,
                    collapse: None,
                },
            )
        }
        Family::Compression => {
            let mut scene = random_scene(&mut d, index, false);
            let max_strain = d.log_range(1e-4, 0.3);
            let steps = if d.chance(0.3) { 1 } else { 1 + d.below(40) };
            scene["loading"] =
                json!({"kind": "compression", "max_strain": max_strain, "steps": steps});
            (scene, Action::Compress)
        }
        Family::Twist => {
            let scene = random_scene(&mut d, index, false);
            let twist_rad = d.range(-2.0, 2.0);
            (
                scene,
                Action::Hold {
                    twist_rad,
                    stretch: 0.0,
                    slide_a: 0.0,
                },
            )
        }
        Family::Tension => {
            let scene = random_scene(&mut d, index, false);
            let stretch = d.range(0.05, 0.5);
            let twist_rad = if d.chance(0.3) {
                d.range(-0.3, 0.3)
            } else {
                0.0
            };
            (
                scene,
                Action::Hold {
                    twist_rad,
                    stretch,
                    slide_a: 0.0,
                },
            )
        }
        Family::BridgeBreak => {
            let mut scene = random_scene(&mut d, index, true);
            let kind = d.pick(&["sp3", "sp2_parallel", "sp2_perpendicular"]);
            let density = d.range(0.005, 0.04);
            scene["bridges"] = json!({"type": kind, "density": density, "params": "paper"});
            let slide_a = d.range(0.5, 6.0);
            let twist_rad = if d.chance(0.3) {
                d.range(-0.5, 0.5)
            } else {
                0.0
            };
            (
                scene,
                Action::Hold {
                    twist_rad,
                    stretch: 0.0,
                    slide_a,
                },
            )
        }
        Family::Degenerate => {
            let mut scene = random_scene(&mut d, index, false);
            let walls = scene["walls"].as_array().map_or(1, Vec::len);
            let collapse = match d.below(3) {
                0 => {
                    let c: Vec<usize> = (0..walls).map(|_| 3 + d.below(2)).collect();
                    scene["mesh"]["columns"] = json!(c);
                    None
                }
                1 => {
                    let length = scene["length_a"].as_f64().unwrap_or(20.0);
                    let spans = (length / d.range(0.3, 1.0)).round() as usize;
                    scene["mesh"]["axial_spans"] = json!(spans.max(6));
                    None
                }
                _ => Some((
                    d.below(walls),
                    d.below(8),
                    2 + d.below(3),
                    d.log_range(1e-3, 0.1),
                )),
            };
            let noise_a = if d.chance(0.5) {
                d.log_range(1e-3, 0.05)
            } else {
                0.0
            };
            (scene, Action::Relax { noise_a, collapse })
        }
        Family::Malformed => {
            let two_walls = d.chance(0.3);
            let base = random_scene(&mut d, index, two_walls);
            let (text, mutation) = super::mutate::malformed(&mut |n| d.below(n), base);
            return Case {
                index,
                family,
                scene_text: text,
                action: Action::Parse { mutation },
            };
        }
    };
    Case {
        index,
        family,
        scene_text: serde_json::to_string_pretty(&scene).expect("a JSON value serialises"),
        action,
    }
}

/// The tubes of the generated scenes: the first seven for any case, the last three (DWCNTs)
/// for bridges.
pub const WALL_SETS: [&[[u32; 2]]; 10] = [
    &[[5, 5]],
    &[[8, 0]],
    &[[6, 4]],
    &[[10, 10]],
    &[[5, 5], [10, 10]],
    &[[8, 0], [17, 0]],
    &[[5, 5], [10, 10], [15, 15]],
    &[[5, 5], [10, 10]],
    &[[8, 0], [17, 0]],
    &[[6, 6], [11, 11]],
];

/// A small valid scene: one to three walls, 12-40 A long, spans of 1.5-5 A, random
/// quadrature, vdW model, pairs, preconditioner, predictor, imperfection, escape (a search
/// for unstable modes) and vdW audit. `two_walls` forces a
/// DWCNT (for bridges).
fn random_scene(d: &mut Draw, index: usize, two_walls: bool) -> Value {
    let wall_sets: &[&[[u32; 2]]] = if two_walls {
        &WALL_SETS[7..]
    } else {
        &WALL_SETS[..7]
    };
    let walls = d.pick(wall_sets);
    let length_a = d.range(12.0, 40.0);
    // Finer meshes only on thin tubes, so that every case stays small.
    let span_a = if walls.len() > 1 {
        d.range(2.5, 5.0)
    } else {
        d.range(1.5, 5.0)
    };
    let quadrature = [1 + d.below(3), 1 + d.below(3)];
    let vdw = match d.below(3) {
        0 => Value::Null,
        1 => {
            json!({"model": "exact", "pairs": d.pick(&["adjacent", "all"]), "quadrature": [2 + d.below(2), 2 + d.below(2)]})
        }
        _ => json!({"model": "local", "pairs": d.pick(&["adjacent", "all"])}),
    };
    let imperfection = if d.chance(0.5) {
        json!({"amplitude_a": d.log_range(1e-4, 0.1), "shape": d.pick(&["random", "euler"]), "seed": d.below(1000)})
    } else {
        Value::Null
    };
    let steps = 1 + d.below(4);
    let preconditioner = d.pick(&["none", "shell"]);
    // The escape (a Lanczos search for unstable modes) needs the shell preconditioner.
    let escape = if preconditioner == "shell" && d.chance(0.3) {
        json!({"lanczos_steps": 4 + d.below(12), "at_convergence": d.chance(0.5)})
    } else {
        Value::Null
    };
    // A vdW audit in the other model, sometimes relaxed (src/scene/audit.rs).
    let vdw = match (vdw, d.chance(0.2)) {
        (Value::Object(mut v), true) => {
            let other = if v["model"] == "exact" {
                "local"
            } else {
                "exact"
            };
            v.insert(
                "audit".into(),
                json!({"model": other, "relax": d.chance(0.5)}),
            );
            Value::Object(v)
        }
        (v, _) => v,
    };
    json!({
        "name": format!("stress_{index}"),
        "walls": walls,
        "length_a": length_a,
        "potential": {"cutoff": if d.chance(0.85) { "mtb-g2" } else { "stock" }},
        "mesh": {"span_a": span_a, "quadrature": quadrature},
        "vdw": vdw,
        "boundary": {"clamped_rows": 1 + d.below(2)},
        "loading": {"kind": "compression", "max_strain": d.range(0.005, 0.05), "steps": steps},
        "imperfection": imperfection,
        "solver": {
            "gradient_rms_tolerance_ev_per_a": d.log_range(1e-5, 1e-3),
            "relax_tolerance_ev_per_a": d.log_range(1e-6, 1e-4),
            "max_iterations": 200 + d.below(800),
            "memory": 3 + d.below(15),
            "max_halvings": d.below(5),
            "preconditioner": preconditioner,
            "predictor": d.pick(&["affine", "secant"]),
            "refresh_preconditioner_after": 10 + d.below(50),
            "escape": escape,
        },
        "output": {"vtu_every": 0},
    })
}
