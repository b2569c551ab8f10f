//! Rerun for server jobs (cargo feature `rerun`, on by default): every job streams live to the
//! configured viewer or the in-process hub, and leaves `<data dir>/<job id>.rrd` behind.
//!
//! The simulation thread only pushes samples into a [`seasim_rerun::LiveJob`] (a bounded,
//! never-blocking channel). The recording file is written from the job's complete trace once the
//! run ends, on a plain thread, through a file stream of its own: a stalled gRPC viewer cannot
//! stall it, and it holds exactly the samples of the JSON trace.

use crate::config::Config;
use seasim_api::ViewerReport;
use sim_engine::{Geometry, Sample};
use std::path::Path;

#[cfg(feature = "rerun")]
use seasim_rerun::{Hub, JobMeta, LiveJob, LiveStreamer};

/// The server's Rerun connections.
#[derive(Debug, Default)]
pub struct Viz {
    #[cfg(feature = "rerun")]
    live: Option<LiveStreamer>,
    #[cfg(feature = "rerun")]
    hub: Option<Hub>,
}

/// One job's Rerun side.
#[derive(Debug)]
pub struct JobViz {
    #[cfg(feature = "rerun")]
    live: Option<LiveJob>,
    #[cfg(feature = "rerun")]
    url: Option<String>,
    #[cfg(feature = "rerun")]
    meta: JobMeta,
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
        name: &str,
        scenario_json: &str,
        plant: Geometry,
        telemetry_hz: f64,
    ) -> JobViz {
        #[cfg(feature = "rerun")]
        {
            let meta = JobMeta {
                recording_id: id.to_string(),
                name: name.to_string(),
                scenario_json: scenario_json.to_string(),
                geometry: plant,
                telemetry_hz,
            };
            JobViz {
                live: self.live.as_ref().map(|l| l.job(meta.clone())),
                url: self.live.as_ref().map(|l| l.url().to_string()),
                meta,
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

    /// End the live stream (waiting briefly for the viewer to confirm) and write the recording of
    /// `samples` to `path`. Blocking: call it off the async runtime.
    #[allow(unused_variables)]
    pub fn finish(self, samples: &[Sample], path: &Path) -> Option<ViewerReport> {
        #[cfg(feature = "rerun")]
        {
            let report = self.live.map(|l| {
                let r = l.finish(
                    seasim_rerun::live::FLUSH_TIMEOUT + std::time::Duration::from_millis(500),
                );
                ViewerReport {
                    url: self.url.clone().unwrap_or_default(),
                    samples_sent: r.samples_sent,
                    samples_dropped: r.samples_dropped,
                    delivered: r.delivered,
                }
            });
            // A plain thread: the SDK must not see the blocking pool's runtime context.
            let meta = self.meta;
            let path = path.to_path_buf();
            let samples = samples.to_vec();
            let written =
                std::thread::spawn(move || seasim_rerun::write_rrd(&path, &meta, &samples))
                    .join()
                    .unwrap_or_else(|_| Err("the recording writer panicked".into()));
            if let Err(e) = written {
                tracing::warn!(error = %e, "writing a job's recording failed");
            }
            report
        }
        #[cfg(not(feature = "rerun"))]
        None
    }
}
