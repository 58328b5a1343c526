//! The daemon's main loop around a running pipeline: SIGTERM/SIGINT, systemd
//! readiness, a watchdog that is petted only while frames are published, and
//! STATUS lines.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use crate::pipeline::{Pipeline, PipelineError, PipelineSummary};

/// Why the service loop could not run.
#[derive(Debug, thiserror::Error)]
pub enum DaemonError {
    #[error("installing the {signal} handler: {source}")]
    Signal { signal: &'static str, source: std::io::Error },
    #[error(transparent)]
    Pipeline(#[from] PipelineError),
}

/// Runs until the pipeline ends by itself, a termination signal arrives or
/// `run_for` has passed, then drains and returns the summary.
pub fn supervise(pipeline: Pipeline, run_for: Option<Duration>) -> Result<PipelineSummary, DaemonError> {
    let started = Instant::now();
    let term = Arc::new(AtomicBool::new(false));
    for (sig, name) in [(signal_hook::consts::SIGTERM, "SIGTERM"), (signal_hook::consts::SIGINT, "SIGINT")] {
        signal_hook::flag::register(sig, term.clone())
            .map_err(|source| DaemonError::Signal { signal: name, source })?;
    }
    let handle = pipeline.handle();
    let watchdog = sd_notify::watchdog_enabled();
    let mut ready = false;
    let mut last_progress = 0u64;
    let mut last_status = Instant::now();
    let mut stopping = false;
    while !pipeline.is_finished() {
        std::thread::sleep(Duration::from_millis(50));
        let timed_out = run_for.is_some_and(|d| started.elapsed() >= d);
        if (term.load(Ordering::Relaxed) || timed_out) && !stopping {
            stopping = true;
            tracing::info!("termination requested; draining");
            let _ = sd_notify::notify(&[sd_notify::NotifyState::Stopping]);
            handle.request_stop();
        }
        if !ready && handle.all_streaming() {
            ready = true;
            tracing::info!("all sensors streaming");
            let _ = sd_notify::notify(&[sd_notify::NotifyState::Ready]);
        }
        // Pet the watchdog only when frames went out since the last time: a
        // wedged pipeline must let systemd restart us.
        let progress = handle.progress();
        if watchdog.is_some() && progress > last_progress {
            let _ = sd_notify::notify(&[sd_notify::NotifyState::Watchdog]);
        }
        if last_status.elapsed() >= Duration::from_secs(1) {
            let fps = (progress - last_progress) as f64 / last_status.elapsed().as_secs_f64();
            let status = format!("{progress} frames published, {fps:.1} fps");
            let _ = sd_notify::notify(&[sd_notify::NotifyState::Status(&status)]);
            last_status = Instant::now();
            last_progress = progress;
        }
    }
    Ok(pipeline.wait()?)
}
