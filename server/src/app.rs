//! The router with its layers, and the server's life cycle (start, graceful shutdown).

use crate::config::Config;
use crate::error::AppError;
use crate::live::{Hub, StopReason};
use crate::relay::{self, Relay};
use crate::routes::{designs, jobs, margins, ops, sweeps};
use crate::state::{AppState, Inner, Queue, Runner};
use crate::stats::Stats;
use crate::store::postgres::PgStore;
use crate::store::sqlite::SqliteStore;
use crate::store::{JobStatus, Store};
use crate::{pages, worker, ws};
use axum::Router;
use axum::extract::{ConnectInfo, DefaultBodyLimit, MatchedPath, Request, State};
use axum::http::{HeaderValue, Method, StatusCode, header};
use axum::middleware::{self, Next};
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use std::net::{IpAddr, Ipv4Addr, SocketAddr};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};
use tower_http::catch_panic::CatchPanicLayer;
use tower_http::compression::CompressionLayer;
use tower_http::cors::{AllowOrigin, Any, CorsLayer};
use tower_http::timeout::TimeoutLayer;
use tower_http::trace::TraceLayer;

/// The routes of a worker process: health, readiness and metrics.
pub fn worker_router(state: AppState) -> Router {
    Router::new()
        .route("/healthz", get(ops::healthz))
        .route("/readyz", get(ops::readyz))
        .route("/metrics", get(ops::metrics))
        .fallback(|| async { AppError::NotFound("route".into()) })
        .layer(TraceLayer::new_for_http())
        .with_state(state)
}

/// Build the router over `state`.
pub fn router(state: AppState) -> Router {
    let cfg = &state.config;
    let submissions = Router::new()
        .route("/jobs", get(jobs::list).post(jobs::submit))
        .route("/sweeps", axum::routing::post(sweeps::submit))
        .route("/margins", axum::routing::post(margins::submit))
        .route("/designs", axum::routing::post(designs::submit))
        .route_layer(middleware::from_fn_with_state(
            state.clone(),
            limit_submissions,
        ));
    let rest = submissions
        .route("/jobs/{id}", get(jobs::get).delete(jobs::cancel))
        .route("/jobs/{id}/trace", get(jobs::trace))
        .route("/jobs/{id}/recording.rrd", get(jobs::recording))
        .route("/sweeps/{id}", get(sweeps::get).delete(sweeps::remove))
        .route("/sweeps/{id}/results.csv", get(sweeps::results_csv))
        .route("/sweeps/{id}/recording.rrd", get(sweeps::recording))
        .route("/margins/{id}", get(margins::get).delete(margins::remove))
        .route("/designs/{id}", get(designs::get).delete(designs::remove))
        .route("/designs/{id}/recording.rrd", get(designs::recording))
        .layer(CompressionLayer::new())
        .layer(TimeoutLayer::with_status_code(
            StatusCode::REQUEST_TIMEOUT,
            Duration::from_secs_f64(cfg.request_timeout_s),
        ));
    // WebSocket streams live as long as their job: no timeout, no compression.
    let v1 = rest
        .route("/jobs/{id}/stream", get(ws::stream))
        .route_layer(middleware::from_fn_with_state(state.clone(), auth));
    // The web pages answer to the same token as the API.
    let pages = Router::new()
        .route("/", get(pages::index))
        .route("/jobs/{id}", get(pages::job))
        .route("/sweeps/{id}", get(pages::sweep))
        .route("/designs/{id}", get(pages::searches::design))
        .route("/margins/{id}", get(pages::searches::margin))
        .route_layer(middleware::from_fn_with_state(state.clone(), page_auth))
        .route("/login", get(pages::login_form).post(pages::login))
        .layer(CompressionLayer::new());
    let ops_routes = Router::new()
        .route("/healthz", get(ops::healthz))
        .route("/readyz", get(ops::readyz))
        .route("/metrics", get(ops::metrics))
        .route("/openapi.json", get(ops::openapi))
        .layer(CompressionLayer::new());
    Router::new()
        .nest("/v1", v1)
        .merge(ops_routes)
        .merge(pages)
        .fallback(|| async { AppError::NotFound("route".into()) })
        .layer(DefaultBodyLimit::max(cfg.body_limit))
        .layer(middleware::from_fn_with_state(
            state.clone(),
            record_latency,
        ))
        .layer(TraceLayer::new_for_http())
        .layer(cors(&cfg.cors_origins))
        // A bug in a handler answers 500 with the JSON error body instead of dropping the
        // connection.
        .layer(CatchPanicLayer::custom(
            |_: Box<dyn std::any::Any + Send>| {
                AppError::Internal("the request's handler panicked".into()).into_response()
            },
        ))
        .with_state(state)
}

fn cors(origins: &[String]) -> CorsLayer {
    let base = CorsLayer::new()
        .allow_methods([Method::GET, Method::POST, Method::DELETE])
        .allow_headers([header::CONTENT_TYPE, header::AUTHORIZATION, header::ACCEPT]);
    if origins.iter().any(|o| o == "*") {
        base.allow_origin(Any)
    } else {
        let list: Vec<HeaderValue> = origins
            .iter()
            .filter_map(|o| HeaderValue::from_str(o.trim()).ok())
            .collect();
        base.allow_origin(AllowOrigin::list(list))
    }
}

/// The bearer token, or on a `GET` the signed-in browser's cookie ([`pages::TOKEN_COOKIE`]; set
/// `SameSite=Strict`, and never enough to submit, cancel or purge).
fn admitted(state: &AppState, req: &Request) -> bool {
    let headers = req.headers();
    let bearer = headers
        .get(header::AUTHORIZATION)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.strip_prefix("Bearer "));
    let cookie = (req.method() == Method::GET)
        .then(|| pages::cookie_token(headers))
        .flatten();
    bearer.or(cookie).is_some_and(|g| state.tokens.admit(g))
}

async fn auth(State(state): State<AppState>, req: Request, next: Next) -> Response {
    if state.tokens.required() && !admitted(&state, &req) {
        return AppError::Unauthorized.into_response();
    }
    next.run(req).await
}

/// [`auth`] for the pages: a browser that is not signed in is sent to `/login`.
async fn page_auth(State(state): State<AppState>, req: Request, next: Next) -> Response {
    if state.tokens.required() && !admitted(&state, &req) {
        return (
            StatusCode::SEE_OTHER,
            [(header::LOCATION, HeaderValue::from_static("/login"))],
        )
            .into_response();
    }
    next.run(req).await
}

/// `--submit-rate`: each client address's submissions are paced. A request that reached the
/// router without a connection (tests through `oneshot`) counts as the unspecified address.
async fn limit_submissions(State(state): State<AppState>, req: Request, next: Next) -> Response {
    if let Some(limit) = &state.submit_limit
        && req.method() == Method::POST
    {
        let client = req
            .extensions()
            .get::<ConnectInfo<SocketAddr>>()
            .map_or(IpAddr::V4(Ipv4Addr::UNSPECIFIED), |c| c.0.ip());
        if let Err(e) = limit.check(client) {
            return e.into_response();
        }
    }
    next.run(req).await
}

async fn record_latency(State(state): State<AppState>, req: Request, next: Next) -> Response {
    let route = req
        .extensions()
        .get::<MatchedPath>()
        .map_or_else(|| "unmatched".to_string(), |p| p.as_str().to_string());
    let method = req.method().to_string();
    let t = Instant::now();
    let resp = next.run(req).await;
    state.stats.observe_request(
        &method,
        &route,
        resp.status().as_u16(),
        t.elapsed().as_secs_f64(),
    );
    resp
}

/// A server that runs until [`RunningServer::shutdown`].
#[derive(Debug)]
pub struct RunningServer {
    /// Where it listens.
    pub addr: SocketAddr,
    /// Its state.
    pub state: AppState,
    serve: tokio::task::JoinHandle<std::io::Result<()>>,
    workers: Vec<tokio::task::JoinHandle<()>>,
    /// The reaper and the notification listener: stopped once the workers have.
    background: Vec<tokio::task::JoinHandle<()>>,
    stop_http: tokio::sync::watch::Sender<bool>,
}

/// Open the store the configuration names (PostgreSQL for `--database-url`, else the embedded
/// SQLite file), re-queue what was running when the last process ended (embedded store), start
/// the role's workers and listen on `config.addr`.
pub async fn start(config: Config, runner: Runner) -> Result<RunningServer, String> {
    config.validate()?;
    std::fs::create_dir_all(&config.data_dir)
        .map_err(|e| format!("{}: {e}", config.data_dir.display()))?;
    if let Some(url) = &config.database_url {
        let pg = PgStore::connect(url)
            .await
            .map_err(|e| format!("PostgreSQL: {e}"))?;
        let pg = Arc::new(pg);
        return start_with(config, runner, pg.clone(), Some(pg)).await;
    }
    let store = SqliteStore::open(&config.db_path())
        .await
        .map_err(|e| format!("{}: {e}", config.db_path().display()))?;
    start_with(config, runner, Arc::new(store), None).await
}

/// `host/pid`: the prefix of this process's worker ids.
fn process_id() -> String {
    let host = rustix::system::uname()
        .nodename()
        .to_string_lossy()
        .into_owned();
    format!("{host}/{}", std::process::id())
}

/// The shared state over `store`, after putting back in the queue the jobs that were running when
/// the last process ended. No listener, no workers: [`start_with_store`] adds those, and tests use
/// this alone to drive [`router`] with `tower::ServiceExt::oneshot`.
pub async fn build_state(
    config: Config,
    runner: Runner,
    store: Arc<dyn Store>,
) -> Result<AppState, String> {
    build_state_with(config, runner, store, None).await
}

async fn build_state_with(
    config: Config,
    runner: Runner,
    store: Arc<dyn Store>,
    relay: Option<Relay>,
) -> Result<AppState, String> {
    // A shared store's running jobs may be running in other processes: they come back through
    // their leases. The embedded store's belong to the process that stopped.
    if !store.shared() {
        let requeued = store.requeue_running().await.map_err(|e| e.to_string())?;
        if requeued > 0 {
            tracing::warn!(
                jobs = requeued,
                "re-queued jobs that were running when the server last stopped"
            );
        }
    }
    let queued = store
        .count_by_status()
        .await
        .map_err(|e| e.to_string())?
        .into_iter()
        .find(|(s, _)| *s == JobStatus::Queued)
        .map_or(0, |(_, n)| n as usize);
    // Jobs accepted before a restart always fit, even if the queue was made smaller since.
    let queue = Queue::new(config.queue_size.max(queued));
    queue.set(queued);
    let mut limits = config.limits();
    // Traces are kept in memory while a job runs: at most 2 million samples (160 MB).
    limits.max_samples = limits.max_samples.min(2_000_000.0);
    let (shutdown_tx, _) = tokio::sync::watch::channel(false);
    let viz = crate::viz::Viz::start(&config)?;
    let tokens = crate::access::Tokens::from_config(&config)?;
    let submit_limit = crate::access::SubmitLimit::from_config(&config);
    Ok(AppState(Arc::new(Inner {
        config,
        limits,
        memo: sim_engine::Memo::new(),
        store,
        hub: Hub::default(),
        queue,
        stats: Stats::default(),
        runner,
        viz,
        relay,
        tokens,
        submit_limit,
        process_id: process_id(),
        validations: tokio::sync::Semaphore::new(
            std::thread::available_parallelism().map_or(2, std::num::NonZero::get),
        ),
        shutting_down: AtomicBool::new(false),
        shutdown_tx,
        search_wake: tokio::sync::Notify::new(),
    })))
}

/// [`start`] with a store of the caller's choosing.
pub async fn start_with_store(
    config: Config,
    runner: Runner,
    store: Arc<dyn Store>,
) -> Result<RunningServer, String> {
    start_with(config, runner, store, None).await
}

/// Put jobs whose lease expired back in the queue, every reap period; with a shared store, also
/// bring this process's queue count up to date (other processes queue and claim jobs too).
async fn reap(state: AppState) {
    let mut tick = tokio::time::interval(state.config.reap_period());
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    loop {
        tick.tick().await;
        if let Some(limit) = &state.submit_limit {
            limit.forget_idle();
        }
        let mut changed = state.store.shared();
        match state.store.reap_expired().await {
            Ok(r) if r.requeued + r.cancelled > 0 => {
                tracing::warn!(
                    requeued = r.requeued,
                    cancelled = r.cancelled,
                    "reaped jobs whose lease expired"
                );
                state.stats.leases_reaped.inc_by(r.requeued + r.cancelled);
                state.queue.notify.notify_one();
                changed = true;
            }
            Ok(_) => {}
            Err(e) => tracing::warn!(error = %e, "reaping expired leases failed"),
        }
        if changed && let Ok(counts) = state.store.count_by_status().await {
            let queued = counts
                .iter()
                .find(|(s, _)| *s == JobStatus::Queued)
                .map_or(0, |(_, n)| *n as usize);
            state.queue.set(queued);
        }
    }
}

async fn start_with(
    config: Config,
    runner: Runner,
    store: Arc<dyn Store>,
    pg: Option<Arc<PgStore>>,
) -> Result<RunningServer, String> {
    let role = config.role;
    let workers_n = config.worker_count();
    let relay = pg.clone().filter(|_| role.runs_workers()).map(Relay::start);
    let state = build_state_with(config, runner, store, relay).await?;
    let listener = tokio::net::TcpListener::bind(state.config.addr)
        .await
        .map_err(|e| format!("bind {}: {e}", state.config.addr))?;
    let addr = listener.local_addr().map_err(|e| e.to_string())?;
    let workers = worker::spawn_workers(&state, workers_n)?;
    let mut background = vec![
        tokio::spawn(reap(state.clone())),
        tokio::spawn(crate::margins::drive(state.clone())),
    ];
    if role.serves_api() {
        background.push(tokio::spawn(crate::retention::run(state.clone())));
    }
    if let Some(pg) = pg {
        background.push(tokio::spawn(relay::listen(
            state.clone(),
            pg,
            role.runs_workers(),
            role.serves_api(),
        )));
    }
    let (stop_http, mut stop_rx) = tokio::sync::watch::channel(false);
    let app = if role.serves_api() {
        router(state.clone())
    } else {
        worker_router(state.clone())
    };
    let serve = tokio::spawn(async move {
        axum::serve(
            listener,
            app.into_make_service_with_connect_info::<SocketAddr>(),
        )
        .with_graceful_shutdown(async move {
            let _ = stop_rx.wait_for(|v| *v).await;
        })
        .await
    });
    tracing::info!(%addr, role = role.as_str(), workers = workers_n, "seasim-server listening");
    Ok(RunningServer {
        addr,
        state,
        serve,
        workers,
        background,
        stop_http,
    })
}

impl RunningServer {
    /// The base URL, `http://addr`.
    pub fn url(&self) -> String {
        format!("http://{}", self.addr)
    }

    /// Graceful shutdown: stop accepting requests, stop workers claiming, put running jobs back in
    /// the queue (they run again at the next start), wait for everything to settle.
    pub async fn shutdown(self) {
        self.state.shutting_down.store(true, Ordering::Release);
        let _ = self.state.shutdown_tx.send(true);
        for live in self.state.hub.all() {
            live.request_stop(StopReason::Shutdown);
        }
        let _ = self.stop_http.send(true);
        // Open WebSocket streams end when their jobs do; do not wait on them forever.
        let _ = tokio::time::timeout(Duration::from_secs(5), self.serve).await;
        for w in self.workers {
            let _ = w.await;
        }
        for b in self.background {
            b.abort();
        }
    }
}
