//! `pushback diagnose walk probe|trace|slip`: the walking engine's diagnostics on the simulated
//! robot (zero residuals), printed as tables (the work is in `common::env::walk_probe`).

use super::PresetArgs;
use anyhow::{Context, bail};
use clap::{Args, Subcommand, ValueEnum};
use pushback_common::config::WalkCommand;
use pushback_common::task::Task;
use pushback_lab::walk_probe;

#[derive(Args, Debug)]
pub struct DiagnoseArgs {
    #[command(subcommand)]
    pub what: Diagnose,
}

#[derive(Subcommand, Debug)]
pub enum Diagnose {
    /// The walking engine under commands: distance, drift, turn, tilt; a trace; foot slip.
    Walk(WalkDiagArgs),
}

#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum WalkReport {
    /// One line per command: steps survived, forward and lateral travel, turn, max tilt.
    Probe,
    /// Every other control step of the first command: torso, attitude, planned CoM, foot forces.
    Trace,
    /// Per command: foot travel while loaded, forward travel touching and airborne, landing error.
    Slip,
}

#[derive(Args, Debug)]
pub struct WalkDiagArgs {
    pub report: WalkReport,
    /// Walking commands `vx,vy,omega` (m/s, m/s, rad/s); repeat the flag for several.
    #[arg(long = "cmd", value_parser = parse_command, allow_hyphen_values = true)]
    pub commands: Vec<WalkCommand>,
    /// Control steps per command.
    #[arg(long, default_value_t = 1500)]
    pub steps: usize,
    /// Episode seed.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// TOML layered over the walk preset (e.g. `[env.walk.engine]` gains).
    #[arg(long)]
    pub config: Option<std::path::PathBuf>,
}

fn parse_command(s: &str) -> Result<WalkCommand, String> {
    let v: Vec<f32> =
        s.split(',').map(|x| x.trim().parse::<f32>().map_err(|e| format!("`{s}`: {e}"))).collect::<Result<_, _>>()?;
    match v[..] {
        [vx, vy, omega] if v.iter().all(|x| x.is_finite()) => Ok(WalkCommand { vx, vy, omega }),
        _ => Err(format!("`{s}`: expected vx,vy,omega (three finite numbers)")),
    }
}

pub fn run(a: DiagnoseArgs) -> anyhow::Result<()> {
    let Diagnose::Walk(w) = a.what;
    let mut cfg = PresetArgs { task: Some(Task::Walk), config: w.config.clone() }.resolve(None)?;
    cfg.env.walk.time_limit_steps = u32::MAX;
    let default = match w.report {
        WalkReport::Probe => "0.1,0,0 0.2,0,0 0.25,0,0 0.3,0,0 -0.15,0,0 0,0.08,0 0,0,0.5",
        WalkReport::Trace => "0.1,0,0",
        WalkReport::Slip => "0.25,0,0 -0.15,0,0 0,0.08,0",
    };
    let commands = if w.commands.is_empty() {
        default.split(' ').map(parse_command).collect::<Result<Vec<_>, _>>().map_err(anyhow::Error::msg)?
    } else {
        w.commands.clone()
    };
    if w.steps == 0 {
        bail!("--steps must be at least 1");
    }
    match w.report {
        WalkReport::Probe => {
            for cmd in commands {
                let (_, r) = walk_probe::walk(&cfg.env, cmd, w.steps, w.seed);
                println!(
                    "vx {:5.2} vy {:5.2} ω {:4.1}: steps {:5} fell {:5} forward {:6.2} m lateral {:6.2} m turned {:6.2} rad max tilt {:4.1}°",
                    cmd.vx, cmd.vy, cmd.omega, r.steps, r.fell, r.forward, r.lateral, r.turned, r.max_tilt
                );
            }
        }
        WalkReport::Trace => {
            let cmd = *commands.first().context("one command")?;
            for r in walk_probe::trace(&cfg.env, cmd, w.steps, w.seed) {
                if r.step % 2 == 0 || r.ended {
                    println!(
                        "{:4} x {:.3} y {:.3} z {:.3} yaw {:6.3} roll {:6.3} pitch {:6.3} | engine CoM {:.3} {:.3} | Fz l {:5.1} r {:5.1}{}",
                        r.step,
                        r.torso[0],
                        r.torso[1],
                        r.torso[2],
                        r.yaw,
                        r.roll,
                        r.pitch,
                        r.engine_com[0],
                        r.engine_com[1],
                        r.force_z.left,
                        r.force_z.right,
                        if r.ended { " · ended" } else { "" }
                    );
                }
            }
        }
        WalkReport::Slip => {
            for cmd in commands {
                let s = walk_probe::slip(&cfg.env, cmd, w.steps, w.seed);
                println!(
                    "vx {:5.2} vy {:5.2} ω {:4.1}: travel while loaded l {:.3} r {:.3} m; forward touching {:.3}/{:.3} m, airborne {:.3}/{:.3} m; landing error {:.3} m over {} landings",
                    cmd.vx,
                    cmd.vy,
                    cmd.omega,
                    s.loaded_travel.left,
                    s.loaded_travel.right,
                    s.touching_x.left,
                    s.touching_x.right,
                    s.airborne_x.left,
                    s.airborne_x.right,
                    s.landing_error,
                    s.landings
                );
            }
        }
    }
    Ok(())
}
