//! `aip robot`: kinematics of any URDF.

use std::path::{Path, PathBuf};

use aip_core::kinematics::{RobotModel, pose_arrays};
use anyhow::{Result, bail};
use clap::{Args, Subcommand};

#[derive(Subcommand)]
pub enum RobotCmd {
    /// Forward kinematics of a link: position and quaternion [x,y,z,w] in the URDF's base frame.
    Fk(FkArgs),
    /// The movable joints on the path to a link (the order `fk --q` takes), with their limits.
    Joints(JointsArgs),
}

#[derive(Args)]
pub struct FkArgs {
    /// URDF file.
    #[arg(long)]
    urdf: PathBuf,
    /// Link whose pose to compute.
    #[arg(long)]
    link: String,
    /// Positions of the movable joints on the path to the link, root first, white-space separated.
    #[arg(long, default_value = "", allow_hyphen_values = true)]
    q: String,
    /// Print JSON {"position":[x,y,z],"quaternion":[x,y,z,w]}.
    #[arg(long)]
    json: bool,
}

#[derive(Args)]
pub struct JointsArgs {
    /// URDF file.
    #[arg(long)]
    urdf: PathBuf,
    /// Link at the end of the chain.
    #[arg(long)]
    link: String,
}

fn load(urdf: &Path) -> Result<RobotModel> {
    let m = RobotModel::from_urdf_file(urdf)?;
    for w in &m.warnings {
        eprintln!("warning: {}: {w}", urdf.display());
    }
    Ok(m)
}

pub fn run(cmd: RobotCmd) -> Result<()> {
    match cmd {
        RobotCmd::Fk(a) => {
            let m = load(&a.urdf)?;
            let chain = m.chain(&a.link).map_err(|e| anyhow::anyhow!("--link: {e}"))?;
            let q: Vec<f64> =
                a.q.split_whitespace()
                    .enumerate()
                    .map(|(i, s)| match s.parse::<f64>() {
                        Ok(v) if v.is_finite() => Ok(v),
                        _ => bail!("--q: value {} ({s:?}) is not a finite number", i + 1),
                    })
                    .collect::<Result<_>>()?;
            if q.len() != chain.dof() {
                bail!(
                    "--q: {} values given, the path to {:?} has {} movable joints: {}",
                    q.len(),
                    a.link,
                    chain.dof(),
                    chain.joint_names().join(" ")
                );
            }
            for (i, (v, l)) in q.iter().zip(chain.limits()).enumerate() {
                if *v < l.lower || *v > l.upper {
                    eprintln!("warning: --q: {} = {v} is outside its limits [{}, {}]", chain.joint_names()[i], l.lower, l.upper);
                }
            }
            let (p, quat) = pose_arrays(&chain.forward(&q));
            if a.json {
                println!("{}", serde_json::json!({"position": p, "quaternion": quat}));
            } else {
                println!("position:   {:.6} {:.6} {:.6}", p[0], p[1], p[2]);
                println!("quaternion: {:.6} {:.6} {:.6} {:.6} (x y z w)", quat[0], quat[1], quat[2], quat[3]);
            }
        }
        RobotCmd::Joints(a) => {
            let m = load(&a.urdf)?;
            let chain = m.chain(&a.link).map_err(|e| anyhow::anyhow!("--link: {e}"))?;
            println!("{:<20} {:>10} {:>10} {:>10} {:>10}", "joint", "lower", "upper", "velocity", "effort");
            for (n, l) in chain.joint_names().iter().zip(chain.limits()) {
                println!("{n:<20} {:>10.4} {:>10.4} {:>10.4} {:>10.4}", l.lower, l.upper, l.velocity, l.effort);
            }
        }
    }
    Ok(())
}
