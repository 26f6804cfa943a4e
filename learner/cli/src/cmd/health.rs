//! `pushback health URL`: the gRPC health check (grpc.health.v1) as a command, for container
//! healthchecks in an image that has no shell. Exit 0 when SERVING, 1 with a sentence otherwise
//! (Docker's convention; 2 is reserved there).

use anyhow::{Context, bail};
use clap::Args;
use pushback_common::connect_args::ConnectArgs;
use pushback_common::proto::{self, monitor_client::MonitorClient};
use std::time::Duration;
use tonic_health::pb::{HealthCheckRequest, health_check_response::ServingStatus, health_client::HealthClient};

#[derive(Args, Debug)]
pub struct HealthArgs {
    /// Learner URL, e.g. http://127.0.0.1:50051
    pub url: String,
    /// Service to ask about ("" is the whole server).
    #[arg(long, default_value = "")]
    pub service: String,
    /// Give up after this many seconds.
    #[arg(long, default_value_t = 3.0)]
    pub timeout: f64,
    #[command(flatten)]
    pub connect: ConnectArgs,
}

pub async fn run(a: HealthArgs) -> anyhow::Result<()> {
    let limit = Duration::try_from_secs_f64(a.timeout).context("--timeout must be a non-negative number of seconds")?;
    let connect = a.connect.connect(&a.url)?;
    let check = async {
        let channel = connect.channel().await?;
        let mut client = HealthClient::with_interceptor(channel, connect.interceptor());
        let r = client
            .check(HealthCheckRequest { service: a.service.clone() })
            .await
            .map_err(|s| anyhow::anyhow!("health check of {} failed: {:?}: {}", a.url, s.code(), s.message()))?;
        let status = r.into_inner().status();
        // The reason travels in the Monitor's status (grpc.health.v1 has no field for it); a
        // monitor that does not answer leaves the verdict without one.
        let mut reason = String::new();
        if status != ServingStatus::Serving {
            let mut monitor = MonitorClient::with_interceptor(connect.channel().await?, connect.interceptor());
            if let Ok(s) = monitor.status(proto::StatusRequest {}).await {
                reason = s.into_inner().unhealthy;
            }
        }
        anyhow::Ok((status, reason))
    };
    let (status, reason) = tokio::time::timeout(limit, check)
        .await
        .map_err(|_| anyhow::anyhow!("no health answer from {} within {:.1} s", a.url, a.timeout))??;
    if status != ServingStatus::Serving {
        if reason.is_empty() {
            bail!("{} reports {}", a.url, status.as_str_name());
        }
        bail!("{} reports {}: {reason}", a.url, status.as_str_name());
    }
    println!("SERVING");
    Ok(())
}
