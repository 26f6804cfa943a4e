//! The flags every client of a learner shares (actor, monitor, health probe): token and TLS.

use crate::net::{Connect, Token};
use clap::Args;
use std::path::PathBuf;
use std::time::Duration;

#[derive(Args, Debug, Clone, Default)]
pub struct ConnectArgs {
    /// File holding the learner's shared token (else the PUSHBACK_TOKEN variable, else none).
    #[arg(long, env = "PUSHBACK_TOKEN_FILE")]
    pub token_file: Option<PathBuf>,
    /// PEM CA certificate that signed the learner's TLS certificate (for https:// URLs).
    #[arg(long, env = "PUSHBACK_TLS_CA")]
    pub tls_ca: Option<PathBuf>,
    /// Name to check the learner's certificate against (default: the URL's host).
    #[arg(long, env = "PUSHBACK_TLS_DOMAIN")]
    pub tls_domain: Option<String>,
}

impl ConnectArgs {
    /// Connection settings for `url`; a bad token file is an error (retrying cannot fix it).
    pub fn connect(&self, url: &str) -> anyhow::Result<Connect> {
        let token = Token::resolve(self.token_file.as_deref()).map_err(anyhow::Error::msg)?;
        let c = Connect {
            url: url.to_string(),
            token,
            tls_ca: self.tls_ca.clone(),
            tls_domain: self.tls_domain.clone(),
            connect_timeout: Duration::from_secs(3),
        };
        c.endpoint().map_err(anyhow::Error::msg)?;
        Ok(c)
    }
}
