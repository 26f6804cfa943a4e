//! Who may change a learner's state. With a token configured, every Trainer RPC (register,
//! upload, weights, run config) and, unless `--open-monitor`, every Monitor RPC must present
//! it; health and reflection stay open so probes and generic tools work. A refusal is logged
//! with the peer and the reason, never with what was presented.

use pushback_common::net::{Token, presented_token};
use tonic::service::Interceptor;
use tonic::{Request, Status};

/// What the learner's listener requires: token and TLS identity.
#[derive(Clone, Debug, Default)]
pub struct Security {
    pub token: Option<Token>,
    /// Monitor RPCs need no token even when one is configured.
    pub open_monitor: bool,
    /// PEM certificate chain and private key; `None` serves plain HTTP/2.
    pub tls: Option<TlsIdentity>,
}

#[derive(Clone)]
pub struct TlsIdentity {
    pub cert_pem: Vec<u8>,
    pub key_pem: Vec<u8>,
}

impl std::fmt::Debug for TlsIdentity {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "TlsIdentity({} bytes of certificate, key redacted)", self.cert_pem.len())
    }
}

/// Server interceptor: checks the token of one service's requests.
#[derive(Clone)]
pub struct RequireToken {
    pub token: Option<Token>,
    pub service: &'static str,
    /// Requests refused so far (shared by all services of a learner).
    pub refused: prometheus_client::metrics::counter::Counter,
}

impl Interceptor for RequireToken {
    fn call(&mut self, req: Request<()>) -> Result<Request<()>, Status> {
        let Some(token) = &self.token else {
            return Ok(req);
        };
        let reason = match presented_token(&req) {
            Some(p) if token.matches(p) => return Ok(req),
            Some(_) => "wrong token",
            None if req.metadata().contains_key(pushback_common::net::TOKEN_HEADER) => "malformed authorization header",
            None => "no token",
        };
        self.refused.inc();
        let peer = req.remote_addr().map_or_else(|| "unknown".to_string(), |a| a.to_string());
        tracing::warn!(%peer, service = self.service, reason, "refused an unauthenticated request");
        Err(Status::unauthenticated(format!(
            "{reason}: this learner requires its shared token (pass --token-file or set PUSHBACK_TOKEN)"
        )))
    }
}
