//! `pushback monitor`: a status snapshot, then one update per PPO iteration, redrawn in place
//! (plain ANSI) or printed as one JSON object per line (`--json`).

use anyhow::Context;
use clap::Args;
use pushback_common::connect_args::ConnectArgs;
use pushback_common::proto::{self, monitor_client::MonitorClient};
use pushback_learner::metrics::UpdateRecord;
use serde_json::json;
use std::io::Write;

#[derive(Args, Debug)]
pub struct MonitorArgs {
    /// Learner URL, e.g. http://127.0.0.1:50051
    #[arg(long, env = "PUSHBACK_LEARNER")]
    pub learner: String,
    /// One JSON object per update on stdout, for scripts.
    #[arg(long)]
    pub json: bool,
    /// Print the status snapshot and exit.
    #[arg(long)]
    pub once: bool,
    #[command(flatten)]
    pub connect: ConnectArgs,
}

/// An update as the monitor prints it: the metrics schema's JSON (`metrics::UpdateRecord`).
pub fn metrics_json(m: &proto::UpdateMetrics) -> serde_json::Value {
    UpdateRecord::from(m).to_json()
}

fn status_json(s: &proto::StatusSnapshot) -> serde_json::Value {
    json!({
        "status": {
            "task": s.task,
            "timesteps": s.timesteps,
            "total_timesteps": s.total_timesteps,
            "policy_version": s.policy_version,
            "connected_actors": s.connected_actors,
            "training_done": s.training_done,
            "unhealthy": s.unhealthy,
            "uptime_seconds": s.uptime_seconds,
            "unauthenticated_requests": s.unauthenticated_requests,
            "dropped_batches": s.dropped_batches.iter().map(|d| (d.reason.clone(), json!(d.count))).collect::<serde_json::Map<_, _>>(),
            "last_update": s.last_update.as_ref().map(metrics_json),
        }
    })
}

/// " · done", " · NOT SERVING: <why>" or nothing.
fn state_suffix(s: &proto::StatusSnapshot) -> String {
    if s.training_done {
        " · done".to_string()
    } else if s.unhealthy.is_empty() {
        String::new()
    } else {
        format!(" · NOT SERVING: {}", s.unhealthy)
    }
}

fn status_line(s: &proto::StatusSnapshot) -> String {
    format!(
        "task {} · {}/{} steps · policy v{} · {} actors{}",
        s.task,
        s.timesteps,
        s.total_timesteps,
        s.policy_version,
        s.connected_actors,
        state_suffix(s)
    )
}

fn update_line(m: &proto::UpdateMetrics) -> String {
    let drops: u64 = m.dropped_batches.iter().map(|d| d.count).sum();
    format!(
        "v{} · {} steps · {:.0} steps/s · ep len {:.1} · reward {:.3} · kl {:.4} · {} actors · {} dropped{}",
        m.policy_version,
        m.timesteps,
        m.steps_per_second,
        m.episode_length_mean,
        m.reward_mean,
        m.approx_kl,
        m.connected_actors,
        drops,
        if m.partial { " · partial" } else { "" }
    )
}

fn draw(s: &proto::StatusSnapshot, m: Option<&proto::UpdateMetrics>) {
    let mut out = String::from("\x1b[2J\x1b[H");
    out += &format!(
        "pushback · task {} · {}/{} steps · policy v{} · {} actors{}\n\n",
        s.task,
        m.map_or(s.timesteps, |m| m.timesteps),
        s.total_timesteps,
        m.map_or(s.policy_version, |m| m.policy_version),
        m.map_or(s.connected_actors, |m| m.connected_actors),
        state_suffix(s)
    );
    if let Some(m) = m {
        let rows = [
            ("steps/s", format!("{:.0}", m.steps_per_second)),
            (
                "episode length",
                format!(
                    "mean {:.1} · p50 {:.0} · p95 {:.0}",
                    m.episode_length_mean, m.episode_length_p50, m.episode_length_p95
                ),
            ),
            ("reward mean", format!("{:.3}", m.reward_mean)),
            ("policy loss", format!("{:.5}", m.policy_loss)),
            ("value loss", format!("{:.5}", m.value_loss)),
            ("entropy", format!("{:.4}", m.entropy)),
            ("approx KL", format!("{:.5}", m.approx_kl)),
            ("clip fraction", format!("{:.3}", m.clip_fraction)),
            ("explained var", format!("{:.3}", m.explained_variance)),
            (
                "policy lag",
                format!("min {:.0} · mean {:.2} · max {:.0}", m.policy_lag_min, m.policy_lag_mean, m.policy_lag_max),
            ),
            (
                "dropped",
                if m.dropped_batches.is_empty() {
                    "none".into()
                } else {
                    m.dropped_batches
                        .iter()
                        .map(|d| format!("{} {}", d.reason, d.count))
                        .collect::<Vec<_>>()
                        .join(" · ")
                },
            ),
        ];
        for (k, v) in rows {
            out += &format!("  {k:<16} {v}\n");
        }
    } else {
        out += "  waiting for the first update…\n";
    }
    print!("{out}");
    std::io::stdout().flush().ok();
}

pub async fn run(a: MonitorArgs) -> anyhow::Result<()> {
    let connect = a.connect.connect(&a.learner)?;
    let channel = connect.channel().await.with_context(|| format!("cannot reach the learner at {}", a.learner))?;
    let mut client = MonitorClient::with_interceptor(channel, connect.interceptor());
    let status = client.status(proto::StatusRequest {}).await.context("status")?.into_inner();
    // Without a terminal (a container's log, a pipe) redrawing makes no sense: one line each.
    let plain = !a.json && !std::io::IsTerminal::is_terminal(&std::io::stdout());
    if a.json {
        println!("{}", status_json(&status));
    } else if plain {
        println!("{}", status_line(&status));
    } else {
        draw(&status, status.last_update.as_ref());
    }
    if a.once {
        return Ok(());
    }
    let mut stream = client.watch(proto::WatchRequest {}).await.context("watch")?.into_inner();
    // As a container's PID 1 nothing ends it by default: Ctrl-C and SIGTERM end it cleanly.
    let mut term = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())?;
    loop {
        let next = tokio::select! {
            m = stream.message() => m.context("the update stream broke (the learner went away)")?,
            _ = tokio::signal::ctrl_c() => return Ok(()),
            _ = term.recv() => return Ok(()),
        };
        let Some(m) = next else {
            if !a.json {
                println!("the learner ended the update stream (training done or shutting down)");
            }
            return Ok(());
        };
        if a.json {
            println!("{}", metrics_json(&m));
            std::io::stdout().flush().ok();
        } else if plain {
            println!("{}", update_line(&m));
            std::io::stdout().flush().ok();
        } else {
            draw(&status, Some(&m));
        }
    }
}
