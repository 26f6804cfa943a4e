//! `pushback eval capability --policy [NAME=]baseline|RUN_DIR … --directions 16 --out DIR`:
//! the push-recovery capability map of each policy (`pushback_lab::eval::capability`), one
//! JSON per policy in DIR (kept and reused when it holds the same settings, so a long map over
//! five policies resumes), then DIR/capability.{md,svg,png} over all of them.

use super::eval::choose_policy;
use anyhow::{Context, bail};
use clap::Args;
use pushback_common::robot::Profile;
use pushback_lab::eval::capability::{CapabilityMap, CapabilityOptions, capability};
use pushback_lab::eval::policy_profile;
use pushback_lab::report::capability::{polar, table_md};
use std::path::{Path, PathBuf};

#[derive(Args, Debug)]
pub struct CapabilityArgs {
    /// A policy: `baseline`, a run directory, or NAME=either (repeat for each policy; the map
    /// draws them in this order). The name defaults to the directory's name.
    #[arg(long, required = true)]
    pub policy: Vec<String>,
    /// Push directions, evenly spaced over the circle from behind (α = 0).
    #[arg(long, default_value_t = 16)]
    pub directions: usize,
    /// Ball speeds, m/s: FROM:TO:STEP (inclusive) or a comma-separated ascending list.
    #[arg(long, default_value = "20:160:10")]
    pub speeds: String,
    /// Trials per (direction, speed) cell.
    #[arg(long, default_value_t = 24)]
    pub trials: u32,
    /// Seconds walked after a reset before the push (past the start ramp).
    #[arg(long, default_value_t = 3.0)]
    pub settle: f32,
    /// Seconds the robot must stay up after the push for a recovery.
    #[arg(long, default_value_t = 3.0)]
    pub hold: f32,
    /// Seed of the trials (the same trials for every policy).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Worker threads (default: one per core). Results do not depend on it.
    #[arg(long)]
    pub workers: Option<usize>,
    /// TOML layered over the walk preset for `baseline`.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Output directory.
    #[arg(long)]
    pub out: PathBuf,
}

fn parse_speeds(s: &str) -> anyhow::Result<Vec<f32>> {
    let num = |x: &str| x.trim().parse::<f32>().with_context(|| format!("--speeds {s}: `{x}` is not a number"));
    let parts: Vec<&str> = s.split(':').collect();
    if let [from, to, step] = parts[..] {
        let (from, to, step) = (num(from)?, num(to)?, num(step)?);
        if !(step.is_finite() && step > 0.0 && from.is_finite() && to.is_finite() && from <= to) {
            bail!("--speeds {s}: FROM:TO:STEP needs FROM ≤ TO and a positive STEP");
        }
        let n = ((to - from) / step + 1e-4).floor() as usize;
        if n > 1000 {
            bail!("--speeds {s}: {} speeds, at most 1,000", n + 1);
        }
        return Ok((0..=n).map(|i| from + step * i as f32).collect());
    }
    if parts.len() != 1 {
        bail!("--speeds {s}: expected FROM:TO:STEP or a comma-separated list");
    }
    s.split(',').map(num).collect()
}

fn name_of(spec: &str) -> (String, String) {
    if let Some((name, path)) = spec.split_once('=')
        && !name.is_empty()
    {
        return (name.into(), path.into());
    }
    let name = Path::new(spec).file_name().map_or(spec.to_string(), |n| n.to_string_lossy().into_owned());
    (name, spec.into())
}

/// The settings a kept JSON must share to be reused (the robot too: a map of the simulator's NAO
/// is not one of the real NAO's).
fn same_settings(m: &CapabilityMap, o: &CapabilityOptions, profile: Profile) -> bool {
    m.profile == profile
        && m.seed == o.seed
        && m.trials == o.trials
        && m.settle_s == f64::from(o.settle_s)
        && m.hold_s == f64::from(o.hold_s)
        && m.speeds == o.speeds.iter().map(|&v| f64::from(v)).collect::<Vec<_>>()
        && m.directions.len() == o.directions
}

pub fn run(a: CapabilityArgs) -> anyhow::Result<()> {
    let speeds = parse_speeds(&a.speeds)?;
    let mut named = Vec::new();
    for spec in &a.policy {
        let (name, path) = name_of(spec);
        if named.iter().any(|(n, _)| *n == name) {
            bail!("--policy {spec}: the name {name} is given twice");
        }
        if name.contains(['/', '\\']) || name.starts_with('.') {
            bail!("--policy {spec}: the name {name} cannot be a file name (use NAME=PATH)");
        }
        let config = if path == "baseline" { a.config.as_deref() } else { None };
        named.push((name, choose_policy(&path, config)?));
    }
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    let mut maps = Vec::new();
    for (name, policy) in named {
        let o = CapabilityOptions {
            policy,
            directions: a.directions,
            speeds: speeds.clone(),
            trials: a.trials,
            seed: a.seed,
            settle_s: a.settle,
            hold_s: a.hold,
            workers: a.workers,
            progress: true,
        };
        o.check()?;
        let file = a.out.join(format!("{name}.json"));
        let kept = std::fs::read_to_string(&file).ok().and_then(|t| serde_json::from_str::<CapabilityMap>(&t).ok());
        let map = match kept {
            Some(m) if same_settings(&m, &o, policy_profile(&o.policy)?) => {
                println!("{name}: kept {}", file.display());
                m
            }
            Some(_) => bail!(
                "{} holds a map with other settings (seed, trials, settle, hold, speeds, directions or robot profile): remove it or choose another --out",
                file.display()
            ),
            None => {
                let t0 = std::time::Instant::now();
                let m = capability(&o)?;
                let tmp = file.with_extension("json.tmp");
                std::fs::write(&tmp, serde_json::to_string_pretty(&m)? + "\n")
                    .with_context(|| format!("writing {}", tmp.display()))?;
                std::fs::rename(&tmp, &file)?;
                println!("{name}: {} in {:.0} s", file.display(), t0.elapsed().as_secs_f64());
                m
            }
        };
        maps.push((name, map));
    }
    let md = table_md(&maps);
    print!("{md}");
    std::fs::write(a.out.join("capability.md"), &md)?;
    let svg = polar(&maps, &a.out.join("capability.png"))?;
    std::fs::write(a.out.join("capability.svg"), svg)?;
    println!("wrote {}/capability.{{md,svg,png}}", a.out.display());
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn speed_grids_parse_or_say_why_not() {
        assert_eq!(parse_speeds("20:50:10").unwrap(), vec![20.0, 30.0, 40.0, 50.0]);
        assert_eq!(parse_speeds("20, 35,50").unwrap(), vec![20.0, 35.0, 50.0]);
        assert!(parse_speeds("20:10:5").unwrap_err().to_string().contains("FROM ≤ TO"));
        assert!(parse_speeds("1:2:0").is_err());
        assert!(parse_speeds("a,b").unwrap_err().to_string().contains("not a number"));
        assert!(parse_speeds("1:2").is_err());
    }

    #[test]
    fn names_come_from_the_flag_or_the_directory() {
        assert_eq!(name_of("models/pi_il"), ("pi_il".into(), "models/pi_il".into()));
        assert_eq!(name_of("IL=models/pi_il"), ("IL".into(), "models/pi_il".into()));
        assert_eq!(name_of("baseline"), ("baseline".into(), "baseline".into()));
    }
}
