//! # seasim-client
//!
//! A client of the seasim service's HTTP API and job streams, over the wire types of
//! [`seasim_api`]. Every call returns the server's answer both typed and as the exact text the
//! server sent ([`Answer`]), so that a command-line `--json` can print what the server said.
//!
//! Failures are sorted by whose they are ([`ClientError`]): the input was refused (a 4xx other
//! than 401, with the server's [`ErrorBody`]), the token was refused (401), the server could not
//! be reached or failed (5xx), or it answered something this client does not understand.

use futures_util::{SinkExt, StreamExt};
use reqwest::StatusCode;
use seasim_api::{
    CancelAnswer, ErrorBody, JobAccepted, JobPage, JobStatus, JobView, LiveMsg, SweepAccepted,
    SweepView,
};
use serde::de::DeserializeOwned;
use std::fmt::Write as _;
use std::time::Duration;
use tokio_tungstenite::tungstenite;
use tokio_tungstenite::tungstenite::client::IntoClientRequest;
use uuid::Uuid;

/// The server a client talks to when none is given.
pub const DEFAULT_URL: &str = "http://127.0.0.1:8080";

/// Why a call did not get the answer it asked for.
#[derive(Debug, thiserror::Error)]
pub enum ClientError {
    /// The server refused the request (a 4xx other than 401): its error body says which field
    /// (if any) and why.
    #[error("{}", refusal(*.status, .body))]
    Refused {
        /// The HTTP status.
        status: u16,
        /// The server's error body.
        body: ErrorBody,
    },
    /// The token is missing or wrong (401).
    #[error("the server refused the token: {}", .0.message)]
    Unauthorized(ErrorBody),
    /// The server could not be reached (connection refused, timed out, DNS).
    #[error("cannot reach {url}: {reason}")]
    Unreachable {
        /// The URL asked.
        url: String,
        /// What the transport said.
        reason: String,
    },
    /// The server failed (5xx).
    #[error("the server failed ({status}): {message}")]
    Server {
        /// The HTTP status.
        status: u16,
        /// Its message.
        message: String,
    },
    /// An answer this client does not understand.
    #[error("unexpected answer from the server: {0}")]
    Protocol(String),
}

fn refusal(status: u16, body: &ErrorBody) -> String {
    match body.field.as_deref() {
        Some(f) if !f.is_empty() => {
            format!("refused ({status} {}): {f}: {}", body.error, body.message)
        }
        _ => format!("refused ({status} {}): {}", body.error, body.message),
    }
}

/// Result of a client call.
pub type ClientResult<T> = Result<T, ClientError>;

/// A typed answer with the exact JSON text it was read from.
#[derive(Debug, Clone)]
pub struct Answer<T> {
    /// The answer, typed.
    pub value: T,
    /// The body as the server sent it.
    pub body: String,
}

/// A client of one seasim server.
#[derive(Debug, Clone)]
pub struct Client {
    http: reqwest::Client,
    base: String,
    token: Option<String>,
}

impl Client {
    /// A client of the server at `base` (`http://host:port`, no trailing path), sending `token`
    /// as a bearer token when given.
    pub fn new(base: &str, token: Option<String>) -> ClientResult<Self> {
        let base = base.trim_end_matches('/').to_string();
        if !(base.starts_with("http://") || base.starts_with("https://")) {
            return Err(ClientError::Protocol(format!(
                "server URL `{base}` must start with http:// or https://"
            )));
        }
        let http = reqwest::Client::builder()
            .connect_timeout(Duration::from_secs(10))
            .build()
            .map_err(|e| ClientError::Protocol(e.to_string()))?;
        Ok(Self {
            http,
            base,
            token: token.filter(|t| !t.is_empty()),
        })
    }

    /// The server's base URL.
    pub fn base(&self) -> &str {
        &self.base
    }

    fn request(&self, method: reqwest::Method, path: &str) -> reqwest::RequestBuilder {
        let r = self.http.request(method, format!("{}{path}", self.base));
        match &self.token {
            Some(t) => r.bearer_auth(t),
            None => r,
        }
    }

    async fn send(
        &self,
        req: reqwest::RequestBuilder,
        path: &str,
    ) -> ClientResult<reqwest::Response> {
        let resp = req.send().await.map_err(|e| ClientError::Unreachable {
            url: format!("{}{path}", self.base),
            reason: transport_reason(&e),
        })?;
        let status = resp.status();
        if status.is_success() {
            return Ok(resp);
        }
        let text = resp.text().await.unwrap_or_default();
        let body: ErrorBody = serde_json::from_str(&text).unwrap_or_else(|_| ErrorBody {
            error: status.canonical_reason().unwrap_or("error").to_string(),
            field: None,
            message: text.trim().to_string(),
        });
        Err(if status == StatusCode::UNAUTHORIZED {
            ClientError::Unauthorized(body)
        } else if status.is_client_error() {
            ClientError::Refused {
                status: status.as_u16(),
                body,
            }
        } else {
            ClientError::Server {
                status: status.as_u16(),
                message: body.message,
            }
        })
    }

    async fn json<T: DeserializeOwned>(
        &self,
        req: reqwest::RequestBuilder,
        path: &str,
    ) -> ClientResult<Answer<T>> {
        let resp = self.send(req, path).await?;
        let body = resp
            .text()
            .await
            .map_err(|e| ClientError::Protocol(format!("{path}: {e}")))?;
        let value = serde_json::from_str(&body)
            .map_err(|e| ClientError::Protocol(format!("{path}: {e}")))?;
        Ok(Answer { value, body })
    }

    async fn get<T: DeserializeOwned>(&self, path: &str) -> ClientResult<Answer<T>> {
        self.json(self.request(reqwest::Method::GET, path), path)
            .await
    }

    async fn post<T: DeserializeOwned>(&self, path: &str, body: String) -> ClientResult<Answer<T>> {
        let req = self
            .request(reqwest::Method::POST, path)
            .header(reqwest::header::CONTENT_TYPE, "application/json")
            .body(body);
        self.json(req, path).await
    }

    /// `GET /healthz`: whether the server answers 200.
    pub async fn healthy(&self) -> bool {
        self.send(self.request(reqwest::Method::GET, "/healthz"), "/healthz")
            .await
            .is_ok()
    }

    /// `POST /v1/jobs`: submit a scenario (JSON text, sent as it is).
    pub async fn submit(&self, scenario: String) -> ClientResult<Answer<JobAccepted>> {
        self.post("/v1/jobs", scenario).await
    }

    /// `GET /v1/jobs/{id}`.
    pub async fn job(&self, id: Uuid) -> ClientResult<Answer<JobView>> {
        self.get(&format!("/v1/jobs/{id}")).await
    }

    /// `GET /v1/jobs?status=&limit=`: the newest jobs.
    pub async fn jobs(
        &self,
        status: Option<JobStatus>,
        limit: u32,
    ) -> ClientResult<Answer<JobPage>> {
        let mut path = format!("/v1/jobs?limit={limit}");
        if let Some(s) = status {
            let _ = write!(path, "&status={s}");
        }
        self.get(&path).await
    }

    /// `DELETE /v1/jobs/{id}`: cancel a job.
    pub async fn cancel(&self, id: Uuid) -> ClientResult<Answer<CancelAnswer>> {
        let path = format!("/v1/jobs/{id}");
        self.json(self.request(reqwest::Method::DELETE, &path), &path)
            .await
    }

    /// `GET /v1/jobs/{id}/trace?format=csv`, written to `out` as it arrives; returns the bytes
    /// written.
    pub async fn trace_csv(
        &self,
        id: Uuid,
        out: &mut (impl tokio::io::AsyncWrite + Unpin),
    ) -> ClientResult<u64> {
        use tokio::io::AsyncWriteExt;
        let path = format!("/v1/jobs/{id}/trace?format=csv");
        let mut resp = self
            .send(self.request(reqwest::Method::GET, &path), &path)
            .await?;
        let mut n = 0u64;
        while let Some(chunk) = resp
            .chunk()
            .await
            .map_err(|e| ClientError::Protocol(format!("{path}: {e}")))?
        {
            out.write_all(&chunk)
                .await
                .map_err(|e| ClientError::Protocol(format!("writing the trace: {e}")))?;
            n += chunk.len() as u64;
        }
        out.flush()
            .await
            .map_err(|e| ClientError::Protocol(format!("writing the trace: {e}")))?;
        Ok(n)
    }

    /// `POST /v1/sweeps`: submit a sweep (JSON text, sent as it is).
    pub async fn submit_sweep(&self, spec: String) -> ClientResult<Answer<SweepAccepted>> {
        self.post("/v1/sweeps", spec).await
    }

    /// `GET /v1/sweeps/{id}?sort=&order=`.
    pub async fn sweep(
        &self,
        id: Uuid,
        sort: Option<&str>,
        descending: bool,
    ) -> ClientResult<Answer<SweepView>> {
        let mut path = format!("/v1/sweeps/{id}");
        if let Some(s) = sort {
            let _ = write!(
                path,
                "?sort={s}&order={}",
                if descending { "desc" } else { "asc" }
            );
        }
        self.get(&path).await
    }

    /// Poll job `id` until it has ended, calling `seen` with each view read; returns the last
    /// view (as `GET /v1/jobs/{id}` answered it).
    pub async fn wait_job(
        &self,
        id: Uuid,
        mut seen: impl FnMut(&JobView),
    ) -> ClientResult<Answer<JobView>> {
        let mut pause = Duration::from_millis(50);
        loop {
            let job = self.job(id).await?;
            seen(&job.value);
            if job.value.status.is_final() {
                return Ok(job);
            }
            tokio::time::sleep(pause).await;
            pause = (pause * 2).min(Duration::from_millis(500));
        }
    }

    /// `GET /v1/sweeps/{id}?rows=false`: the sweep's counts, with no rows.
    pub async fn sweep_progress(&self, id: Uuid) -> ClientResult<Answer<SweepView>> {
        self.get(&format!("/v1/sweeps/{id}?rows=false")).await
    }

    /// Poll sweep `id`'s counts until every point has ended, calling `seen` with each view read
    /// (its `rows` empty); returns the whole view then, sorted as asked.
    pub async fn wait_sweep(
        &self,
        id: Uuid,
        sort: Option<&str>,
        descending: bool,
        mut seen: impl FnMut(&SweepView),
    ) -> ClientResult<Answer<SweepView>> {
        let mut pause = Duration::from_millis(100);
        loop {
            let counts = self.sweep_progress(id).await?;
            seen(&counts.value);
            if counts.value.done == counts.value.points {
                return self.sweep(id, sort, descending).await;
            }
            tokio::time::sleep(pause).await;
            pause = (pause * 2).min(Duration::from_secs(1));
        }
    }

    /// Open job `id`'s live stream (`GET /v1/jobs/{id}/stream`) at `rate_hz` samples per second of
    /// simulated time.
    pub async fn stream(&self, id: Uuid, rate_hz: f64) -> ClientResult<JobStream> {
        let ws_base = self
            .base
            .replacen("http://", "ws://", 1)
            .replacen("https://", "wss://", 1);
        let url = format!("{ws_base}/v1/jobs/{id}/stream?rate_hz={rate_hz}");
        let mut req = url
            .as_str()
            .into_client_request()
            .map_err(|e| ClientError::Protocol(e.to_string()))?;
        if let Some(t) = &self.token {
            let v = format!("Bearer {t}")
                .parse()
                .map_err(|_| ClientError::Protocol("the token is not a valid header".into()))?;
            req.headers_mut().insert("authorization", v);
        }
        match tokio_tungstenite::connect_async(req).await {
            Ok((ws, _)) => Ok(JobStream { ws }),
            Err(tungstenite::Error::Http(resp)) => {
                let status = resp.status().as_u16();
                let body: ErrorBody = resp
                    .body()
                    .as_deref()
                    .and_then(|b| serde_json::from_slice(b).ok())
                    .unwrap_or_else(|| ErrorBody {
                        error: "http".into(),
                        field: None,
                        message: format!("the stream's upgrade was answered {status}"),
                    });
                Err(match status {
                    401 => ClientError::Unauthorized(body),
                    400..=499 => ClientError::Refused { status, body },
                    _ => ClientError::Server {
                        status,
                        message: body.message,
                    },
                })
            }
            Err(e) => Err(ClientError::Unreachable {
                url,
                reason: e.to_string(),
            }),
        }
    }
}

/// A job's live stream: [`LiveMsg`]s until the `final` one.
#[derive(Debug)]
pub struct JobStream {
    ws: tokio_tungstenite::WebSocketStream<
        tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>,
    >,
}

impl JobStream {
    /// The next message, or `None` once the server has closed the stream.
    pub async fn next(&mut self) -> ClientResult<Option<LiveMsg>> {
        loop {
            match self.ws.next().await {
                None | Some(Ok(tungstenite::Message::Close(_))) => return Ok(None),
                Some(Err(e)) => return Err(ClientError::Protocol(format!("stream: {e}"))),
                Some(Ok(tungstenite::Message::Text(t))) => {
                    return serde_json::from_str(t.as_str())
                        .map(Some)
                        .map_err(|e| ClientError::Protocol(format!("stream message: {e}")));
                }
                Some(Ok(tungstenite::Message::Ping(p))) => {
                    let _ = self.ws.send(tungstenite::Message::Pong(p)).await;
                }
                Some(Ok(_)) => {}
            }
        }
    }
}

/// What a transport error says, with its causes (reqwest's own text is only "error sending
/// request").
fn transport_reason(e: &reqwest::Error) -> String {
    let mut out = e.to_string();
    let mut cause = std::error::Error::source(e);
    while let Some(c) = cause {
        out.push_str(": ");
        out.push_str(&c.to_string());
        cause = c.source();
    }
    out
}
