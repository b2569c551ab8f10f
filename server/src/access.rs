//! Who may use `/v1` and how fast: bearer tokens (`--token`, or several from `--token-file`) and a
//! per-client limit on submissions (`--submit-rate`, `--submit-burst`).
//!
//! Tokens are compared by their SHA-256 digests, all of them, without stopping at a match, so the
//! time an answer takes says nothing of a token's bytes, its length or which token matched. The
//! submission limit is a token bucket per client address (the `governor` crate's keyed GCRA
//! limiter): `--submit-burst` submissions at once, then `--submit-rate` a minute. Behind a reverse
//! proxy every client has the proxy's address, so there the proxy is the place to limit per user.

use crate::config::Config;
use crate::error::AppError;
use governor::clock::{Clock, DefaultClock};
use governor::{DefaultKeyedRateLimiter, Quota, RateLimiter};
use std::net::IpAddr;
use std::num::NonZeroU32;

/// The tokens that open `/v1`; none means `/v1` is open (local use).
#[derive(Debug, Clone, Default)]
pub struct Tokens(Vec<String>);

impl Tokens {
    /// The tokens the configuration names: `--token`, or the lines of `--token-file` (blank
    /// lines and `#` comments skipped; an unreadable or empty file is an error).
    pub fn from_config(cfg: &Config) -> Result<Self, String> {
        if let Some(t) = &cfg.token {
            return Ok(Self(vec![t.clone()]));
        }
        let Some(path) = &cfg.token_file else {
            return Ok(Self::default());
        };
        let text = std::fs::read_to_string(path)
            .map_err(|e| format!("--token-file {}: {e}", path.display()))?;
        let tokens: Vec<String> = text
            .lines()
            .map(str::trim)
            .filter(|l| !l.is_empty() && !l.starts_with('#'))
            .map(str::to_string)
            .collect();
        if tokens.is_empty() {
            return Err(format!(
                "--token-file {}: no tokens in it (one per line)",
                path.display()
            ));
        }
        Ok(Self(tokens))
    }

    /// Whether `/v1` needs a token.
    pub fn required(&self) -> bool {
        !self.0.is_empty()
    }

    /// Whether `given` is one of the tokens (constant time in the tokens' contents).
    pub fn admit(&self, given: &str) -> bool {
        self.0.iter().fold(false, |any, t| {
            same_token(given.as_bytes(), t.as_bytes()) | any
        })
    }
}

/// Whether two tokens are equal, in time independent of both: their SHA-256 digests (fixed
/// length, whatever the tokens' lengths) are compared byte by byte without stopping early, so
/// timings reveal neither the token's bytes nor its length.
pub fn same_token(given: &[u8], token: &[u8]) -> bool {
    use sha2::{Digest, Sha256};
    let (a, b) = (Sha256::digest(given), Sha256::digest(token));
    a.iter()
        .zip(b.iter())
        .fold(0u8, |acc, (x, y)| acc | (x ^ y))
        == 0
}

/// The per-client submission limit.
#[derive(Debug)]
pub struct SubmitLimit {
    per_minute: u32,
    limiter: DefaultKeyedRateLimiter<IpAddr>,
}

impl SubmitLimit {
    /// The limit `--submit-rate` asks for, if any.
    pub fn from_config(cfg: &Config) -> Option<Self> {
        let per_minute = NonZeroU32::new(cfg.submit_rate?)?;
        let burst = NonZeroU32::new(cfg.submit_burst).unwrap_or(NonZeroU32::MIN);
        Some(Self {
            per_minute: per_minute.get(),
            limiter: RateLimiter::keyed(Quota::per_minute(per_minute).allow_burst(burst)),
        })
    }

    /// Take one submission from `client`'s allowance, or say when the next is allowed.
    pub fn check(&self, client: IpAddr) -> Result<(), AppError> {
        self.limiter.check_key(&client).map_err(|not_until| {
            let wait = not_until.wait_time_from(DefaultClock::default().now());
            AppError::RateLimited {
                client: client.to_string(),
                per_minute: self.per_minute,
                retry_after_s: wait.as_secs_f64().ceil().max(1.0) as u64,
            }
        })
    }

    /// Forget clients whose allowance is full again, so the table holds recent clients only.
    pub fn forget_idle(&self) {
        self.limiter.retain_recent();
        self.limiter.shrink_to_fit();
    }
}

/// Whether a request's `Origin` may open a WebSocket: no `Origin` (not a browser), the server's own
/// origin (the `Host` it was reached at), or one allowed by `--cors-origins`. Browsers do not apply
/// CORS to WebSocket upgrades, so without this check any page a user visits could read a job's
/// stream.
pub fn origin_allowed(origin: Option<&str>, host: Option<&str>, allowed: &[String]) -> bool {
    let Some(origin) = origin else {
        return true;
    };
    if allowed
        .iter()
        .any(|o| o.trim() == "*" || o.trim() == origin)
    {
        return true;
    }
    let origin_host = origin
        .strip_prefix("http://")
        .or_else(|| origin.strip_prefix("https://"));
    matches!((origin_host, host), (Some(o), Some(h)) if o.eq_ignore_ascii_case(h))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::PathBuf;

    #[test]
    fn tokens_compare_by_digest() {
        assert!(same_token(b"s3cret", b"s3cret"));
        for wrong in [&b"s3cre"[..], b"s3cret!", b"", b"S3cret"] {
            assert!(!same_token(wrong, b"s3cret"), "{wrong:?}");
        }
    }

    #[test]
    fn a_token_file_holds_one_token_a_line() {
        let dir = tempfile::tempdir().expect("dir");
        let path = dir.path().join("tokens");
        std::fs::write(&path, "# the team\nalice-token\n\n  bob-token  \n").expect("write");
        let mut cfg = Config::local(PathBuf::from("d"));
        cfg.token_file = Some(path.clone());
        let tokens = Tokens::from_config(&cfg).expect("tokens");
        assert!(tokens.required());
        assert!(tokens.admit("alice-token") && tokens.admit("bob-token"));
        assert!(!tokens.admit("# the team") && !tokens.admit(""));
        std::fs::write(&path, "# nobody\n").expect("write");
        let err = Tokens::from_config(&cfg).expect_err("empty");
        assert!(err.contains("no tokens"), "{err}");
        cfg.token_file = Some(dir.path().join("missing"));
        let err = Tokens::from_config(&cfg).expect_err("missing");
        assert!(err.starts_with("--token-file"), "{err}");
        assert!(
            !Tokens::from_config(&Config::local(PathBuf::from("d")))
                .expect("none")
                .required()
        );
    }

    #[test]
    fn a_client_past_its_burst_waits_and_others_do_not() {
        let mut cfg = Config::local(PathBuf::from("d"));
        cfg.submit_rate = Some(60);
        cfg.submit_burst = 3;
        let limit = SubmitLimit::from_config(&cfg).expect("limit");
        let a: IpAddr = "10.0.0.1".parse().expect("ip");
        let b: IpAddr = "10.0.0.2".parse().expect("ip");
        for _ in 0..3 {
            assert!(limit.check(a).is_ok());
        }
        match limit.check(a) {
            Err(AppError::RateLimited { retry_after_s, .. }) => assert_eq!(retry_after_s, 1),
            other => panic!("the fourth at once must wait: {other:?}"),
        }
        assert!(
            limit.check(b).is_ok(),
            "another client has its own allowance"
        );
    }

    #[test]
    fn origins() {
        let allowed = vec!["https://ok.example".to_string()];
        assert!(origin_allowed(None, Some("h:1"), &allowed));
        assert!(origin_allowed(
            Some("https://ok.example"),
            Some("h:1"),
            &allowed
        ));
        assert!(origin_allowed(Some("http://h:1"), Some("h:1"), &allowed));
        assert!(!origin_allowed(Some("http://h:2"), Some("h:1"), &allowed));
        assert!(!origin_allowed(
            Some("https://evil.example"),
            Some("h:1"),
            &allowed
        ));
        assert!(origin_allowed(
            Some("https://any"),
            None,
            &["*".to_string()]
        ));
    }
}
