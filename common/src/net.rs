//! How a client reaches a learner: the shared token, optional TLS, and the channel every
//! binary (actor, monitor, health probe) connects with. The learner's side of the token check
//! lives in the learner crate; both sides agree here on the header and the format.

use std::fmt;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Duration;
use tonic::metadata::{Ascii, MetadataValue};
use tonic::service::Interceptor;
use tonic::transport::{Certificate, Channel, ClientTlsConfig, Endpoint};
use tonic::{Request, Status};

/// Environment variable holding the token itself (a file is preferred: `--token-file`).
pub const TOKEN_ENV: &str = "PUSHBACK_TOKEN";
/// Request metadata key carrying `Bearer <token>`.
pub const TOKEN_HEADER: &str = "authorization";
/// Shortest token accepted: a guessable token is worse than none, because it looks safe.
pub const MIN_TOKEN_LEN: usize = 16;

/// A shared secret. Its `Debug` never shows the value, so it cannot leak into logs.
#[derive(Clone, PartialEq, Eq)]
pub struct Token(Arc<str>);

impl fmt::Debug for Token {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("Token(<redacted>)")
    }
}

impl Token {
    /// Validates a token: surrounding whitespace is trimmed; it must be at least
    /// [`MIN_TOKEN_LEN`] visible ASCII characters (it travels in an HTTP/2 header).
    pub fn new(raw: &str) -> Result<Token, String> {
        let t = raw.trim();
        if t.len() < MIN_TOKEN_LEN {
            return Err(format!("the token has {} characters, at least {MIN_TOKEN_LEN} are required", t.len()));
        }
        if !t.bytes().all(|b| b.is_ascii_graphic()) {
            return Err("the token must be visible ASCII characters only (no spaces inside)".into());
        }
        Ok(Token(t.into()))
    }

    pub fn from_file(path: &Path) -> Result<Token, String> {
        let text = std::fs::read_to_string(path).map_err(|e| format!("reading token file {}: {e}", path.display()))?;
        Token::new(&text).map_err(|e| format!("token file {}: {e}", path.display()))
    }

    /// The token from `file` if given, else from [`TOKEN_ENV`] if set, else none.
    pub fn resolve(file: Option<&Path>) -> Result<Option<Token>, String> {
        if let Some(f) = file {
            return Token::from_file(f).map(Some);
        }
        match std::env::var(TOKEN_ENV) {
            Ok(v) => Token::new(&v).map(Some).map_err(|e| format!("{TOKEN_ENV}: {e}")),
            Err(_) => Ok(None),
        }
    }

    /// Compares in time independent of where the strings differ (the length is not secret).
    pub fn matches(&self, presented: &str) -> bool {
        let (a, b) = (self.0.as_bytes(), presented.as_bytes());
        a.len() == b.len() && a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
    }

    fn header_value(&self) -> MetadataValue<Ascii> {
        format!("Bearer {}", self.0).parse().expect("a validated token is a valid header value")
    }
}

/// The token a request presents, if it has a well-formed `authorization: Bearer …` header.
pub fn presented_token<T>(req: &Request<T>) -> Option<&str> {
    req.metadata().get(TOKEN_HEADER)?.to_str().ok()?.strip_prefix("Bearer ")
}

/// Client interceptor: adds the token (when there is one) to every request.
#[derive(Clone, Default)]
pub struct WithToken(Option<MetadataValue<Ascii>>);

impl WithToken {
    pub fn new(token: Option<&Token>) -> Self {
        WithToken(token.map(Token::header_value))
    }
}

impl Interceptor for WithToken {
    fn call(&mut self, mut req: Request<()>) -> Result<Request<()>, Status> {
        if let Some(v) = &self.0 {
            req.metadata_mut().insert(TOKEN_HEADER, v.clone());
        }
        Ok(req)
    }
}

/// Where and how to connect: URL (`http://` plain, `https://` TLS), token, trusted CA.
#[derive(Clone, Debug)]
pub struct Connect {
    pub url: String,
    pub token: Option<Token>,
    /// PEM CA certificate(s) the learner's certificate must chain to; required for `https://`.
    pub tls_ca: Option<PathBuf>,
    /// Name to verify the learner's certificate against (default: the URL's host).
    pub tls_domain: Option<String>,
    pub connect_timeout: Duration,
}

impl Connect {
    pub fn plain(url: impl Into<String>) -> Self {
        Connect {
            url: url.into(),
            token: None,
            tls_ca: None,
            tls_domain: None,
            connect_timeout: Duration::from_secs(3),
        }
    }

    /// The endpoint, or a sentence saying why the settings cannot work (retrying will not help).
    pub fn endpoint(&self) -> Result<Endpoint, String> {
        let tls = self.url.starts_with("https://");
        if !tls && !self.url.starts_with("http://") {
            return Err(format!("learner URL {} must start with http:// or https://", self.url));
        }
        let mut ep = Endpoint::from_shared(self.url.clone())
            .map_err(|e| format!("bad learner URL {}: {e}", self.url))?
            .connect_timeout(self.connect_timeout)
            .http2_keep_alive_interval(Duration::from_secs(10))
            .keep_alive_timeout(Duration::from_secs(20));
        match (tls, &self.tls_ca) {
            (true, Some(ca)) => {
                let pem = std::fs::read(ca).map_err(|e| format!("reading TLS CA {}: {e}", ca.display()))?;
                let mut cfg = ClientTlsConfig::new().ca_certificate(Certificate::from_pem(pem));
                if let Some(d) = &self.tls_domain {
                    cfg = cfg.domain_name(d.clone());
                }
                ep = ep.tls_config(cfg).map_err(|e| format!("TLS settings for {}: {e}", self.url))?;
            }
            (true, None) => {
                return Err(format!(
                    "{} is https: pass --tls-ca with the CA that signed the learner's certificate",
                    self.url
                ));
            }
            (false, Some(_)) => {
                return Err(format!("--tls-ca given but {} is plain http; use https://", self.url));
            }
            (false, None) => {}
        }
        Ok(ep)
    }

    pub async fn channel(&self) -> anyhow::Result<Channel> {
        let ep = self.endpoint().map_err(anyhow::Error::msg)?;
        ep.connect().await.map_err(|e| anyhow::anyhow!("connecting to {}: {e}", self.url))
    }

    pub fn interceptor(&self) -> WithToken {
        WithToken::new(self.token.as_ref())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tokens_are_validated_compared_and_never_printed() {
        assert!(Token::new("short").is_err());
        assert!(Token::new("has a space inside it").is_err());
        let t = Token::new("  0123456789abcdef\n").unwrap();
        assert!(t.matches("0123456789abcdef"));
        assert!(!t.matches("0123456789abcdeX"));
        assert!(!t.matches("0123456789abcdef0"));
        assert!(!format!("{t:?}").contains("0123"));
        let mut i = WithToken::new(Some(&t));
        let req = i.call(Request::new(())).unwrap();
        assert_eq!(presented_token(&req), Some("0123456789abcdef"));
        assert_eq!(presented_token(&WithToken::new(None).call(Request::new(())).unwrap()), None);
    }

    #[test]
    fn https_needs_a_ca_and_http_refuses_one() {
        assert!(Connect::plain("http://127.0.0.1:1").endpoint().is_ok());
        assert!(Connect::plain("https://x:1").endpoint().unwrap_err().contains("--tls-ca"));
        assert!(Connect::plain("tcp://x:1").endpoint().unwrap_err().contains("http://"));
        let c = Connect { tls_ca: Some("/nonexistent.pem".into()), ..Connect::plain("http://x:1") };
        assert!(c.endpoint().unwrap_err().contains("https://"));
    }
}
