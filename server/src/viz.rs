//! Rerun for server jobs (cargo feature `rerun`, on by default): every job streams live to the
//! configured viewer or the in-process hub, and has a `.rrd` recording.
//!
//! The simulation thread only pushes samples into a [`seasim_rerun::JobStream`] (a bounded,
//! never-blocking channel). A job's recording is rendered from its stored trace when it is first
//! asked for ([`render_recording`]) and kept as `<data dir>/<job id>.rrd`: it holds exactly the
//! samples of the JSON trace, and a sweep of thousands of jobs, most of which nobody opens in a
//! viewer, does not spend CPU time on recordings while its simulations wait for cores.

use crate::config::Config;
use seasim_api::{RunResult, ViewerReport};
use sim_engine::{Sample, Scenario};
use std::path::Path;

#[cfg(feature = "rerun")]
use seasim_rerun::{JobMeta, JobStream, LiveStreamer, ViewerHub};

/// The server's Rerun connections.
#[derive(Debug, Default)]
pub struct Viz {
    #[cfg(feature = "rerun")]
    live: Option<LiveStreamer>,
    #[cfg(feature = "rerun")]
    hub: Option<ViewerHub>,
}

/// One job's Rerun side.
#[derive(Debug)]
pub struct JobViz {
    #[cfg(feature = "rerun")]
    live: Option<JobStream>,
    #[cfg(feature = "rerun")]
    url: Option<String>,
}

impl Viz {
    /// Connect to `--rerun-url` or host the `--rerun-serve` hub.
    #[cfg(feature = "rerun")]
    pub fn start(cfg: &Config) -> Result<Self, String> {
        let hub = match cfg.rerun_serve {
            Some(port) => Some(seasim_rerun::serve_hub(
                &cfg.addr.ip().to_string(),
                port,
                &cfg.rerun_memory_limit,
            )?),
            None => None,
        };
        let url = match (&hub, &cfg.rerun_url) {
            (Some(h), _) => Some(h.url().to_string()),
            (None, Some(u)) => Some(u.clone()),
            (None, None) => None,
        };
        let live = url.map(LiveStreamer::connect).transpose()?;
        if let Some(l) = &live {
            tracing::info!(url = l.url(), "streaming jobs to Rerun");
        }
        Ok(Self { live, hub })
    }

    /// Without the `rerun` feature there is nothing to start; asking for it is an error.
    #[cfg(not(feature = "rerun"))]
    pub fn start(cfg: &Config) -> Result<Self, String> {
        if cfg.rerun_url.is_some() || cfg.rerun_serve.is_some() {
            return Err("this build has no Rerun support (cargo feature `rerun`)".into());
        }
        Ok(Self::default())
    }

    /// The hub's URL, when the server hosts one.
    pub fn hub_url(&self) -> Option<String> {
        #[cfg(feature = "rerun")]
        return self.hub.as_ref().map(|h| h.url().to_string());
        #[cfg(not(feature = "rerun"))]
        None
    }

    /// Live samples dropped over all jobs.
    pub fn dropped_total(&self) -> u64 {
        #[cfg(feature = "rerun")]
        return self.live.as_ref().map_or(0, LiveStreamer::dropped_total);
        #[cfg(not(feature = "rerun"))]
        0
    }

    /// Open a job's live recording.
    #[allow(unused_variables)]
    pub fn job(
        &self,
        id: &str,
        name: Option<&str>,
        scenario_json: &str,
        scenario: &Scenario,
    ) -> JobViz {
        #[cfg(feature = "rerun")]
        {
            let meta = JobMeta::new(id, name, scenario_json, scenario);
            JobViz {
                live: self.live.as_ref().map(|l| l.job(meta)),
                url: self.live.as_ref().map(|l| l.url().to_string()),
            }
        }
        #[cfg(not(feature = "rerun"))]
        JobViz {}
    }
}

impl JobViz {
    /// A telemetry sample (called on the simulation thread; never blocks).
    #[inline]
    #[allow(unused_variables)]
    pub fn sample(&mut self, s: &Sample) {
        #[cfg(feature = "rerun")]
        if let Some(l) = &mut self.live {
            l.push(s);
        }
    }

    /// End the live stream with the run's result (`None`: it could not run), waiting briefly for
    /// the viewer to confirm. Blocking: call it off the async runtime.
    #[allow(unused_variables)]
    pub fn finish(self, end: Option<&RunResult>) -> Option<ViewerReport> {
        #[cfg(feature = "rerun")]
        {
            let url = self.url;
            self.live.map(|l| {
                let r = l.finish(
                    end,
                    seasim_rerun::live::FLUSH_TIMEOUT + std::time::Duration::from_millis(500),
                );
                ViewerReport {
                    url: url.unwrap_or_default(),
                    samples_sent: r.samples_sent,
                    samples_dropped: r.samples_dropped,
                    delivered: r.delivered,
                }
            })
        }
        #[cfg(not(feature = "rerun"))]
        None
    }
}

/// Write the recording of a finished job to `path`: its summary and properties, the leg and every
/// sample of `samples` (its stored trace), and its result. The file appears whole or not at all
/// (written beside `path`, then renamed), so concurrent requests for the same recording are safe.
/// Blocking: it runs the SDK's file stream on a plain thread of its own, which must not see an
/// async runtime.
#[allow(unused_variables)]
pub fn render_recording(
    id: &str,
    name: Option<&str>,
    scenario_json: &str,
    scenario: &Scenario,
    samples: Vec<Sample>,
    result: Option<RunResult>,
    path: &Path,
) -> Result<(), String> {
    #[cfg(feature = "rerun")]
    {
        let meta = JobMeta::new(id, name, scenario_json, scenario);
        let tmp = path.with_extension(format!("rrd.{}.tmp", uuid::Uuid::new_v4()));
        let out = tmp.clone();
        std::thread::spawn(move || seasim_rerun::write_rrd(&out, &meta, &samples, result.as_ref()))
            .join()
            .unwrap_or_else(|_| Err("the recording writer panicked".into()))
            .and_then(|()| std::fs::rename(&tmp, path).map_err(|e| e.to_string()))
            .inspect_err(|_| {
                let _ = std::fs::remove_file(&tmp);
            })
    }
    #[cfg(not(feature = "rerun"))]
    Err("this build has no Rerun support (cargo feature `rerun`)".into())
}

/// A sweep point's run, for the sweep's recording.
#[derive(Debug)]
pub struct SweepPoint {
    /// Its index in the sweep.
    pub index: i64,
    /// The job that ran it.
    pub job_id: uuid::Uuid,
    /// The job's scenario JSON.
    pub scenario_json: String,
    /// The job's scenario.
    pub scenario: Scenario,
    /// Its stored trace.
    pub samples: Vec<Sample>,
    /// Its result.
    pub result: Option<RunResult>,
}

/// A sweep's recording (see [`seasim_rerun::sweep`]) as bytes, written through `tmp` (removed
/// after). Blocking, as [`render_recording`].
#[allow(unused_variables)]
pub fn render_sweep_recording(
    view: &seasim_api::SweepView,
    points: Vec<SweepPoint>,
    tmp: &Path,
) -> Result<Vec<u8>, String> {
    #[cfg(feature = "rerun")]
    {
        use seasim_rerun::sweep::{PointRun, Row, Table};
        let row = |r: &seasim_api::SweepRow| Row {
            index: r.index,
            values: view
                .axes
                .iter()
                .map(|a| {
                    r.values
                        .get(a)
                        .and_then(serde_json::Value::as_f64)
                        .unwrap_or(f64::NAN)
                })
                .collect(),
            status: r.status.as_str().to_string(),
            metrics: r.metrics.as_ref().map(seasim_api::MetricsReport::values),
        };
        let table = Table {
            id: view.id.to_string(),
            name: view.name.clone(),
            axes: view.axes.clone(),
            rows: view.rows.iter().map(row).collect(),
        };
        let runs: Vec<PointRun> = points
            .into_iter()
            .filter_map(|p| {
                let r = table.rows.iter().find(|r| r.index == p.index)?;
                let meta = JobMeta::new(p.job_id.to_string(), None, p.scenario_json, &p.scenario);
                Some(PointRun {
                    meta: table.point_meta(r, meta),
                    samples: p.samples,
                    result: p.result,
                })
            })
            .collect();
        rendered(tmp, move |out| {
            seasim_rerun::sweep::write_sweep_rrd(out, &table, &runs)
        })
    }
    #[cfg(not(feature = "rerun"))]
    Err("this build has no Rerun support (cargo feature `rerun`)".into())
}

/// A design search's recording (see [`seasim_rerun::design`]) as bytes, written through `tmp`
/// (removed after). Blocking, as [`render_recording`].
#[allow(unused_variables)]
pub fn render_design_recording(
    view: &seasim_api::design::DesignView,
    tmp: &Path,
) -> Result<Vec<u8>, String> {
    #[cfg(feature = "rerun")]
    {
        let view = view.clone();
        rendered(tmp, move |out| {
            let d = seasim_rerun::design::DesignRecording {
                id: view.id.to_string(),
                name: view.name.as_deref(),
                parameters: &view.parameters,
                history: &view.history,
                best: view.best.as_ref(),
                stopped: view.stopped.as_deref(),
            };
            seasim_rerun::design::write_design_rrd(out, &d)
        })
    }
    #[cfg(not(feature = "rerun"))]
    Err("this build has no Rerun support (cargo feature `rerun`)".into())
}

/// Run `write` on a plain thread of its own (the SDK's file stream must not see an async
/// runtime) to make the recording at `tmp`, then read it and remove the file.
#[cfg(feature = "rerun")]
fn rendered(
    tmp: &Path,
    write: impl FnOnce(&Path) -> Result<(), String> + Send + 'static,
) -> Result<Vec<u8>, String> {
    let out = tmp.to_path_buf();
    let written = std::thread::spawn(move || write(&out))
        .join()
        .unwrap_or_else(|_| Err("the recording writer panicked".into()))
        .and_then(|()| std::fs::read(tmp).map_err(|e| format!("{}: {e}", tmp.display())));
    let _ = std::fs::remove_file(tmp);
    written
}
