//! Bearer-token authentication (`--auth-tokens FILE`), as one tower layer
//! in front of every service ([`AuthLayer`]).
//!
//! - The token file has one token a line, with an optional name after it:
//!   `TOKEN [NAME]`. A token may also be given as `sha256:HEX` (its
//!   SHA-256 digest), so that the file need not hold the secret itself.
//!   Blank lines and `#` comments are skipped.
//! - Only the SHA-256 digests are kept in memory. A presented token is
//!   hashed and compared with every digest in constant time, with no early
//!   exit, so the time taken does not tell how much of a token was right.
//! - A request to `grpc.health.v1.Health` is always let through, and
//!   reflection when `--open-reflection` is given. Every other request
//!   needs `authorization: Bearer TOKEN`; without it, or with a token not
//!   in the file, it gets UNAUTHENTICATED before any handler runs.
//! - The request then carries the token's name ([`Authenticated`]): the
//!   client identity for admission's fairness and the `created_by` of
//!   whatever the request writes.
//! - SIGHUP reloads the file ([`watch_reloads`]); a file that no longer
//!   parses leaves the previous tokens in force.

use sha2::{Digest, Sha256};
use std::future::Future;
use std::path::{Path, PathBuf};
use std::pin::Pin;
use std::sync::{Arc, RwLock};
use std::task::{Context, Poll};
use subtle::ConstantTimeEq;

/// The fewest characters a token may have (e.g. `openssl rand -hex 32`
/// gives 64).
pub const MIN_TOKEN_CHARS: usize = 16;

/// The name of the client a token belongs to, put on each authenticated
/// request's extensions.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Authenticated(pub Arc<str>);

#[derive(Debug, Clone)]
struct Entry {
    name: Arc<str>,
    digest: [u8; 32],
}

/// The tokens of one token file.
#[derive(Debug, Clone, Default)]
pub struct TokenSet {
    entries: Vec<Entry>,
}

fn digest(token: &[u8]) -> [u8; 32] {
    Sha256::digest(token).into()
}

fn hex_digest(s: &str) -> Option<[u8; 32]> {
    if s.len() != 64 || !s.is_ascii() {
        return None;
    }
    let mut out = [0u8; 32];
    for (i, b) in out.iter_mut().enumerate() {
        *b = u8::from_str_radix(&s[2 * i..2 * i + 2], 16).ok()?;
    }
    Some(out)
}

fn valid_name(name: &str) -> bool {
    (1..=64).contains(&name.len()) && name.chars().all(|c| c.is_ascii_alphanumeric() || "._@-".contains(c))
}

impl TokenSet {
    /// Parses a token file's text; an error names the line and the
    /// problem (never the token).
    pub fn parse(text: &str) -> Result<Self, String> {
        let mut entries: Vec<Entry> = Vec::new();
        for (i, raw) in text.lines().enumerate() {
            let n = i + 1;
            let line = raw.trim();
            if line.is_empty() || line.starts_with('#') {
                continue;
            }
            let mut words = line.split_whitespace();
            let token = words.next().unwrap_or_default();
            let name = words.next();
            if words.next().is_some() {
                return Err(format!("line {n}: expected `TOKEN [NAME]`, found more than two words"));
            }
            let digest = match token.strip_prefix("sha256:") {
                Some(hex) => hex_digest(hex).ok_or_else(|| format!("line {n}: `sha256:` must be followed by 64 hexadecimal digits"))?,
                None if token.chars().count() < MIN_TOKEN_CHARS => {
                    return Err(format!(
                        "line {n}: the token has {} characters; use at least {MIN_TOKEN_CHARS} (e.g. `openssl rand -hex 32`)",
                        token.chars().count()
                    ));
                }
                None if !token.bytes().all(|b| b.is_ascii_graphic()) => {
                    return Err(format!("line {n}: a token must be printable ASCII (it travels in an HTTP header)"));
                }
                None => digest(token.as_bytes()),
            };
            let name: Arc<str> = match name {
                Some(name) if !valid_name(name) => {
                    return Err(format!("line {n}: the name must be 1 to 64 of A-Z a-z 0-9 . _ @ -"));
                }
                Some(name) => name.into(),
                None => format!("token-{:02x}{:02x}{:02x}{:02x}", digest[0], digest[1], digest[2], digest[3]).into(),
            };
            if let Some(e) = entries.iter().find(|e| e.digest == digest) {
                return Err(format!("line {n}: the same token as `{}` above", e.name));
            }
            if entries.iter().any(|e| e.name == name) {
                return Err(format!("line {n}: the name `{name}` is used twice"));
            }
            entries.push(Entry { name, digest });
        }
        if entries.is_empty() {
            return Err("no tokens: every request but health checks would be refused".into());
        }
        Ok(Self { entries })
    }

    /// Reads and parses a token file.
    pub fn load(path: &Path) -> anyhow::Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| anyhow::anyhow!("--auth-tokens {}: {e}", path.display()))?;
        #[cfg(unix)]
        {
            use std::os::unix::fs::PermissionsExt;
            if let Ok(m) = std::fs::metadata(path)
                && m.permissions().mode() & 0o077 != 0
            {
                tracing::warn!(path = %path.display(), mode = format!("{:o}", m.permissions().mode() & 0o777), "the token file can be read by other users; chmod 600 it");
            }
        }
        Self::parse(&text).map_err(|e| anyhow::anyhow!("--auth-tokens {}: {e}", path.display()))
    }

    /// How many tokens.
    pub fn len(&self) -> usize {
        self.entries.len()
    }

    /// Always false: a parsed set has at least one token.
    pub fn is_empty(&self) -> bool {
        self.entries.is_empty()
    }

    /// The name of `token`'s entry. Every entry is compared, in constant
    /// time, whatever matches.
    pub fn check(&self, token: &[u8]) -> Option<Arc<str>> {
        let d = digest(token);
        let mut found: Option<&Entry> = None;
        for e in &self.entries {
            // Non-short-circuiting: each digest is compared in full.
            if bool::from(e.digest.ct_eq(&d)) {
                found = Some(e);
            }
        }
        found.map(|e| e.name.clone())
    }
}

/// The tokens in force, swapped whole on reload.
pub type SharedTokens = Arc<RwLock<Arc<TokenSet>>>;

/// Reloads `path` into `tokens` on every SIGHUP, for as long as the server
/// runs. A file that fails to load is logged and the old tokens stay.
pub fn watch_reloads(path: PathBuf, tokens: SharedTokens) {
    #[cfg(unix)]
    tokio::spawn(async move {
        let mut hup = match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::hangup()) {
            Ok(s) => s,
            Err(e) => return tracing::warn!(error = %e, "no SIGHUP handler: the token file will not be reloaded"),
        };
        while hup.recv().await.is_some() {
            match TokenSet::load(&path) {
                Ok(set) => {
                    let n = set.len();
                    *tokens.write().unwrap_or_else(|p| p.into_inner()) = Arc::new(set);
                    metrics::counter!(crate::metrics::AUTH_RELOADS, "result" => "ok").increment(1);
                    tracing::info!(tokens = n, path = %path.display(), "auth tokens reloaded");
                }
                Err(e) => {
                    metrics::counter!(crate::metrics::AUTH_RELOADS, "result" => "error").increment(1);
                    tracing::error!(error = %e, "auth tokens not reloaded; the previous tokens stay in force");
                }
            }
        }
    });
    #[cfg(not(unix))]
    let _ = (path, tokens);
}

/// Why a request was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Refusal {
    Missing,
    Malformed,
    Unknown,
}

impl Refusal {
    fn message(self) -> &'static str {
        match self {
            Self::Missing => "this server needs a token: send `authorization: Bearer TOKEN` metadata (the cairn CLI: --token or CAIRN_TOKEN)",
            Self::Malformed => "`authorization` metadata must be `Bearer TOKEN`",
            Self::Unknown => "the bearer token is not one this server accepts (unknown or revoked)",
        }
    }

    fn label(self) -> &'static str {
        match self {
            Self::Missing => "missing",
            Self::Malformed => "malformed",
            Self::Unknown => "unknown",
        }
    }
}

fn authenticate(tokens: &TokenSet, headers: &http::HeaderMap) -> Result<Arc<str>, Refusal> {
    let value = headers.get(http::header::AUTHORIZATION).ok_or(Refusal::Missing)?;
    let value = value.to_str().map_err(|_| Refusal::Malformed)?.trim();
    let (scheme, token) = value.split_once(' ').ok_or(Refusal::Malformed)?;
    if !scheme.eq_ignore_ascii_case("bearer") {
        return Err(Refusal::Malformed);
    }
    tokens.check(token.trim().as_bytes()).ok_or(Refusal::Unknown)
}

/// Whether `path` (`/package.Service/Method`) is served without a token.
fn is_open(path: &str, open_reflection: bool) -> bool {
    path.starts_with("/grpc.health.v1.Health/") || (open_reflection && path.starts_with("/grpc.reflection."))
}

/// The tower layer that checks bearer tokens; with no tokens it lets
/// everything through unchanged.
#[derive(Debug, Clone, Default)]
pub struct AuthLayer {
    tokens: Option<SharedTokens>,
    open_reflection: bool,
}

impl AuthLayer {
    /// Checks every request against `tokens` (`None`: authentication off),
    /// except health and, with `open_reflection`, reflection.
    pub fn new(tokens: Option<SharedTokens>, open_reflection: bool) -> Self {
        Self { tokens, open_reflection }
    }
}

impl<S> tower::Layer<S> for AuthLayer {
    type Service = Auth<S>;
    fn layer(&self, inner: S) -> Self::Service {
        Auth { inner, layer: self.clone() }
    }
}

/// See [`AuthLayer`].
#[derive(Debug, Clone)]
pub struct Auth<S> {
    inner: S,
    layer: AuthLayer,
}

impl<S, B> tower::Service<http::Request<B>> for Auth<S>
where
    S: tower::Service<http::Request<B>, Response = http::Response<tonic::body::Body>>,
    S::Future: Send + 'static,
{
    type Response = S::Response;
    type Error = S::Error;
    type Future = Pin<Box<dyn Future<Output = Result<S::Response, S::Error>> + Send>>;

    fn poll_ready(&mut self, cx: &mut Context<'_>) -> Poll<Result<(), Self::Error>> {
        self.inner.poll_ready(cx)
    }

    fn call(&mut self, mut req: http::Request<B>) -> Self::Future {
        let Some(tokens) = &self.layer.tokens else {
            return Box::pin(self.inner.call(req));
        };
        if is_open(req.uri().path(), self.layer.open_reflection) {
            return Box::pin(self.inner.call(req));
        }
        let set = tokens.read().unwrap_or_else(|p| p.into_inner()).clone();
        match authenticate(&set, req.headers()) {
            Ok(name) => {
                req.extensions_mut().insert(Authenticated(name));
                Box::pin(self.inner.call(req))
            }
            Err(why) => {
                metrics::counter!(crate::metrics::AUTH_REFUSED, "reason" => why.label()).increment(1);
                let peer = req.extensions().get::<tonic::transport::server::TcpConnectInfo>().and_then(|i| i.remote_addr());
                tracing::warn!(reason = why.label(), path = req.uri().path(), peer = ?peer, "request refused: UNAUTHENTICATED");
                let resp = tonic::Status::unauthenticated(why.message()).into_http();
                Box::pin(async move { Ok(resp) })
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const A: &str = "0123456789abcdef0123456789abcdef";
    const B: &str = "fedcba9876543210fedcba9876543210";

    fn headers(v: &str) -> http::HeaderMap {
        let mut h = http::HeaderMap::new();
        h.insert(http::header::AUTHORIZATION, v.parse().unwrap());
        h
    }

    #[test]
    fn tokens_are_found_by_value_with_their_names() {
        let hashed: String = Sha256::digest(B.as_bytes()).iter().map(|b| format!("{b:02x}")).collect();
        let set = TokenSet::parse(&format!("# robots\n{A} robot-1\r\n\n  sha256:{hashed}   notebook\n")).unwrap();
        assert_eq!(set.len(), 2);
        assert_eq!(set.check(A.as_bytes()).as_deref(), Some("robot-1"));
        assert_eq!(set.check(B.as_bytes()).as_deref(), Some("notebook"));
        assert_eq!(set.check(b"0123456789abcdef0123456789abcdeX"), None);
        assert_eq!(set.check(b""), None);
        assert_eq!(authenticate(&set, &headers(&format!("Bearer {A}"))).as_deref(), Ok("robot-1"));
        assert_eq!(authenticate(&set, &headers(&format!("bearer  {B}"))).as_deref(), Ok("notebook"));
        assert_eq!(authenticate(&set, &headers(&format!("Basic {A}"))), Err(Refusal::Malformed));
        assert_eq!(authenticate(&set, &headers(A)), Err(Refusal::Malformed));
        assert_eq!(authenticate(&set, &headers("Bearer 0123456789abcdef")), Err(Refusal::Unknown));
        assert_eq!(authenticate(&set, &http::HeaderMap::new()), Err(Refusal::Missing));
    }

    #[test]
    fn an_unnamed_token_is_named_by_its_digest_not_its_text() {
        let set = TokenSet::parse(A).unwrap();
        let name = set.check(A.as_bytes()).unwrap();
        assert!(name.starts_with("token-") && name.len() == 14, "{name}");
        assert!(!A.contains(&name[6..]));
    }

    #[test]
    fn bad_files_are_refused_naming_the_line() {
        let cases = [
            ("", "no tokens"),
            ("# only a comment\n", "no tokens"),
            ("short name\n", "line 1: the token has 5 characters"),
            (&format!("{A} a\n{A} b\n"), "line 2: the same token as `a`"),
            (&format!("{A} a\n{B} a\n"), "line 2: the name `a` is used twice"),
            (&format!("{A} a b\n"), "line 1: expected `TOKEN [NAME]`"),
            (&format!("{A} bad/name\n"), "line 1: the name must be"),
            ("sha256:abc\n", "line 1: `sha256:` must be followed by 64"),
            (&format!("\n\n{A}é\n"), "line 3: a token must be printable ASCII"),
        ];
        for (text, want) in cases {
            let e = TokenSet::parse(text).unwrap_err();
            assert!(e.starts_with(want), "{text:?}: {e}");
            assert!(!e.contains(A) && !e.contains(B), "an error must not echo a token: {e}");
        }
    }

    #[test]
    fn health_is_always_open_and_reflection_only_when_asked() {
        assert!(is_open("/grpc.health.v1.Health/Check", false));
        assert!(is_open("/grpc.health.v1.Health/Watch", false));
        assert!(!is_open("/grpc.reflection.v1.ServerReflection/ServerReflectionInfo", false));
        assert!(is_open("/grpc.reflection.v1.ServerReflection/ServerReflectionInfo", true));
        assert!(!is_open("/cairn.v1.Planner/DeleteSite", true));
        assert!(!is_open("/grpc.health.v1.HealthX/Check", true));
    }
}
