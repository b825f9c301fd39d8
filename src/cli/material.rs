//! `cntqc material`: REBO-II / exponential Cauchy-Born material queries. Each prints one
//! JSON object on stdout (units in the field names: eV, A, N/m).

use std::path::PathBuf;

use anyhow::Context;
use cntqc::lattice::Chirality;
use cntqc::material::sheet::Sheet;
use cntqc::material::tension::{tension_curve, Direction};
use cntqc::material::tube::relax_tube;
use cntqc::potential::{default_rebo_path, Cutoff, Rebo};
use serde_json::{json, Value};

#[derive(clap::Args)]
pub struct Args {
    /// C-C cutoff: `mtb-g2` (switching function removed) or `stock` REBO-II.
    #[arg(long, global = true, default_value = "mtb-g2")]
    cutoff: Cutoff,
    /// CH.rebo to read (default: the installed LAMMPS's, see `make venv`).
    #[arg(long, global = true, value_name = "PATH")]
    rebo_file: Option<PathBuf>,
    #[command(subcommand)]
    query: Query,
}

#[derive(clap::Subcommand)]
enum Query {
    /// Homogeneously strained flat sheet: F = [[1+exx, gxy], [0, 1+eyy]], x along zigzag.
    Sheet {
        /// Strain components EXX,EYY[,GXY].
        #[arg(long, value_name = "EXX,EYY[,GXY]", value_parser = parse_strain, allow_hyphen_values = true)]
        strain: [f64; 3],
        /// Keep the sublattice shift at zero (affine map) instead of relaxing it.
        #[arg(long)]
        frozen_shift: bool,
    },
    /// Small-strain 2D moduli of the relaxed sheet.
    Moduli {
        #[arg(long)]
        frozen_shift: bool,
    },
    /// Bending rigidity of the flat sheet.
    Bending,
    /// Relaxed periodic (n, m) single-wall tube.
    Tube {
        #[arg(long, value_name = "N,M")]
        chirality: Chirality,
    },
    /// Uniaxial tension to failure (lateral stress relaxed).
    Tension {
        #[arg(long, value_enum, default_value = "zigzag")]
        direction: DirectionArg,
        /// Strain increment of the recorded curve.
        #[arg(long, default_value_t = 0.005)]
        step: f64,
    },
}

#[derive(Clone, Copy, clap::ValueEnum)]
enum DirectionArg {
    Zigzag,
    Armchair,
}

fn parse_strain(s: &str) -> Result<[f64; 3], String> {
    let parts: Vec<&str> = s.split(',').collect();
    if !(2..=3).contains(&parts.len()) {
        return Err(format!("`{s}`: expected EXX,EYY or EXX,EYY,GXY"));
    }
    let mut out = [0.0; 3];
    for (o, p) in out.iter_mut().zip(&parts) {
        *o = p
            .trim()
            .parse::<f64>()
            .ok()
            .filter(|v| v.is_finite() && *v > -0.5 && *v < 1.0)
            .ok_or_else(|| format!("`{p}` is not a strain component in (-0.5, 1)"))?;
    }
    Ok(out)
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let path = match args.rebo_file {
        Some(p) => p,
        None => default_rebo_path().map_err(anyhow::Error::msg)?,
    };
    let rebo = Rebo::load(&path, args.cutoff)?;
    let sheet = Sheet::new(rebo.clone()).context("relaxing the flat reference sheet")?;
    let mut out = json!({
        "cutoff": args.cutoff.name(),
        "potential_file": path.display().to_string(),
        "bond_length_a": sheet.a0(),
    });
    let fields: Value = match args.query {
        Query::Sheet {
            strain,
            frozen_shift,
        } => {
            let st = sheet.state(strain, !frozen_shift)?;
            json!({
                "strain": strain,
                "relaxed_shift": !frozen_shift,
                "energy_per_atom_ev": st.energy_per_atom_ev,
                "inner_shift_a": st.inner_shift_a,
                "stress_n_per_m": st.stress_n_per_m,
                "pk2_stress_n_per_m": st.pk2_stress_n_per_m,
            })
        }
        Query::Moduli { frozen_shift } => serde_json::to_value(sheet.moduli(!frozen_shift)?)?,
        Query::Bending => json!({ "bending_rigidity_ev": sheet.bending_rigidity()? }),
        Query::Tube { chirality } => serde_json::to_value(
            relax_tube(&rebo, sheet.a0(), chirality)
                .with_context(|| format!("relaxing the {chirality} tube"))?,
        )?,
        Query::Tension { direction, step } => {
            anyhow::ensure!(
                step > 0.0 && step <= 0.05,
                "--step {step}: use a strain increment in (0, 0.05]"
            );
            let dir = match direction {
                DirectionArg::Zigzag => Direction::Zigzag,
                DirectionArg::Armchair => Direction::Armchair,
            };
            serde_json::to_value(tension_curve(&sheet, dir, step)?)?
        }
    };
    if let (Value::Object(o), Value::Object(f)) = (&mut out, fields) {
        o.extend(f);
    }
    println!("{}", serde_json::to_string_pretty(&out)?);
    Ok(())
}
