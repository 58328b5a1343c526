//! The `stairsense` command line: one binary, one subcommand per job.

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;

use anyhow::{Context, Result};
use clap::{Parser, Subcommand, ValueEnum};
use stairsense::config::{Config, ConfigError};
use stairsense::pipeline::{
    FrameRecord, HealthSnapshot, OutputSink, Pipeline, PipelineOptions, PolarSink, SinkError, StageTimes,
};
use stairsense::recon::{ReconSink, ReconStage};
use stairsense::replay_report::ReplayReport;
use stairsense::sources::SourcesError;
use stairsense::{daemon, inspect, polar};
use stairsense_drivers::dump::{DumpReader, Recorder, RecordingSource};
use stairsense_drivers::{FrameSource, PixelFormat, SourceError};
use stairsense_hw_mocks::faults::{FaultPlan, FaultySource};
use stairsense_hw_mocks::replay::{ReplayOptions, ReplaySource, ReplayTiming};
use stairsense_hw_mocks::synth::{self, Scene, SynthConfig};

mod detect_cli;

#[derive(Parser)]
#[command(name = "stairsense", version, about = "Stair perception for a lower-limb exoskeleton: polarization + TOF")]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Run the daemon from a TOML config (exits 2 on a config error).
    Run(RunArgs),
    /// Render a synthetic scene as a raw sensor dump, with ground truth.
    Synth(SynthArgs),
    /// Summarise a dump, or draw one of its frames as PNGs.
    Inspect(InspectArgs),
    /// Joint polarization–TOF calibration from a recorded checkerboard run → rig TOML.
    Calibrate(CalibrateArgs),
    /// Replay a dump through the pipeline (recorded timing, or --fast).
    Replay(ReplayArgs),
    /// Subscribe to the daemon's services and print what arrives (zero-copy).
    Listen(ListenArgs),
    /// Record the configured cameras into a dump (a new CI dump from a real capture).
    Record(RecordArgs),
    /// List the cameras the drivers can see (Aravis, the Vzense SDK, V4L2).
    Devices(DevicesArgs),
    /// Detect stairs in a dump frame or an image (YOLO on ONNX Runtime, issue 7).
    Detect(detect_cli::DetectArgs),
    /// Verdict accuracy on synthetic dumps: detector, depth, and both through Algorithm 1.
    EvalDetect(detect_cli::EvalArgs),
    /// Benchmarks.
    #[command(subcommand)]
    Bench(BenchCmd),
}

#[derive(clap::Args)]
struct ListenArgs {
    #[arg(long, default_value = stairsense_msgs::DEFAULT_PREFIX)]
    prefix: String,
    #[arg(long, value_enum, default_value = "all")]
    service: stairsense::listen::Service,
    /// Stop after this many samples.
    #[arg(long)]
    count: Option<u64>,
    /// JSON lines.
    #[arg(long)]
    json: bool,
    /// Stop after this many seconds without a sample (0: never).
    #[arg(long, default_value_t = 5.0)]
    timeout_s: f64,
    /// Print a CRC-32 of each polar payload.
    #[arg(long)]
    checksum: bool,
}

#[derive(clap::Args)]
struct RunArgs {
    #[arg(long)]
    config: PathBuf,
    /// Also record every frame the sources deliver into this dump.
    #[arg(long)]
    record: Option<PathBuf>,
}

#[derive(clap::Args)]
struct RecordArgs {
    /// Daemon config; its `[sensors]` say what to record.
    #[arg(long)]
    config: PathBuf,
    #[arg(short, long)]
    output: PathBuf,
    /// Stop after this many seconds (default: at SIGINT/SIGTERM).
    #[arg(long)]
    seconds: Option<f64>,
}

#[derive(clap::Args)]
struct DevicesArgs {
    /// The Vzense SDK library (libvzense_api.so) to ask for DCAM550s.
    #[arg(long, env = "STAIRSENSE_VZENSE_SDK")]
    vzense_sdk: Option<PathBuf>,
    /// Take the SDK path from this daemon config (sensors.tof.sdk.sdk_path).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Machine-readable output.
    #[arg(long)]
    json: bool,
    /// Also show libaravis's in-process fake camera (demos and tests), with
    /// this GenICam XML if given.
    #[arg(long, hide = true)]
    aravis_fake: Option<Option<PathBuf>>,
}

#[derive(Clone, Copy, ValueEnum)]
enum PixelFormatArg {
    Mono8,
    Mono12,
    Mono12p,
}

#[derive(clap::Args)]
struct SynthArgs {
    /// upstairs, downstairs, flat, wall, ramp, curb, vplate, checkerboard
    #[arg(long)]
    scene: String,
    #[arg(long, default_value_t = 30)]
    frames: u32,
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Also render the right camera of the 50 mm stereo pair.
    #[arg(long)]
    right: bool,
    #[arg(long, value_enum, default_value = "mono8")]
    pixel_format: PixelFormatArg,
    /// Start distance to the scene, metres.
    #[arg(long)]
    distance_m: Option<f64>,
    /// Walk away from the scene instead of towards it.
    #[arg(long)]
    away: bool,
    /// Render without sensor noise (for exactness checks).
    #[arg(long)]
    no_noise: bool,
    /// Dense depth and normal truth every N-th frame (0: never).
    #[arg(long, default_value_t = 10)]
    dense_every: u32,
    /// Only the TOF streams and the truth, no polarization images (fast
    /// depth-only test dumps).
    #[arg(long, conflicts_with = "right")]
    tof_only: bool,
    #[arg(short, long)]
    output: PathBuf,
}

#[derive(Clone, Copy, clap::ValueEnum)]
enum RigMethodArg {
    /// The paper's improved grey wolf optimiser (eq. 4).
    Igwo,
    /// Plain grey wolf optimiser (eq. 4).
    Gwo,
    /// Umeyama + LM on both cameras' reprojection errors.
    UmeyamaLm,
}

#[derive(clap::Args)]
struct CalibrateArgs {
    /// The calibration recording (MCAP dump with pol_left and tof_ir).
    dump: PathBuf,
    /// The rig file to write.
    #[arg(short, long)]
    output: PathBuf,
    /// Also write the JSON report here.
    #[arg(long)]
    report: Option<PathBuf>,
    /// Residual picture (PNG); default: the rig file's name with `.residuals.png`.
    #[arg(long)]
    residuals: Option<PathBuf>,
    /// Inner corners, COLSxROWS (OpenCV convention: 12x9 = 13×10 squares).
    #[arg(long, default_value = "12x9")]
    board: String,
    #[arg(long, default_value_t = 10.0)]
    square_mm: f64,
    /// Seed of the grey wolf optimisers (same seed, same output).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Which method's pol_from_tof goes into the rig file.
    #[arg(long, value_enum, default_value = "igwo")]
    method: RigMethodArg,
    #[arg(long, default_value_t = 600)]
    gwo_iterations: usize,
    #[arg(long, default_value_t = 30)]
    wolves: usize,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
    /// Write every view's averaged images as 16-bit PNGs into this folder.
    #[arg(long)]
    export_views: Option<PathBuf>,
}

#[derive(clap::Args)]
struct InspectArgs {
    file: PathBuf,
    /// Machine-readable summary.
    #[arg(long)]
    json: bool,
    /// Draw this pol_left frame (needs --out).
    #[arg(long, requires = "out")]
    frame: Option<u64>,
    #[arg(long)]
    out: Option<PathBuf>,
}

#[derive(clap::Args)]
struct ReplayArgs {
    dump: PathBuf,
    /// Daemon config for pipeline and publishing options (its `sensors` are ignored).
    #[arg(long)]
    config: Option<PathBuf>,
    /// As fast as possible instead of the recorded timing.
    #[arg(long)]
    fast: bool,
    /// Playback speed of the recorded timing (0.5 = half speed).
    #[arg(long, default_value_t = 1.0)]
    speed: f64,
    /// Start again at the end (use with --max-frames).
    #[arg(long = "loop")]
    looping: bool,
    #[arg(long)]
    max_frames: Option<u64>,
    /// Inject faults, e.g. "drop%10,truncate@3:100,stall@20:300ms".
    #[arg(long, default_value = "")]
    faults: String,
    #[arg(long, default_value_t = 0)]
    fault_seed: u64,
    #[arg(long)]
    json: bool,
    /// Write the per-frame report (records, stage times, truth) as JSON.
    #[arg(long)]
    report: Option<PathBuf>,
    /// Do not publish on iceoryx2.
    #[arg(long)]
    no_publish: bool,
    /// iceoryx2 service prefix (overrides the config).
    #[arg(long)]
    prefix: Option<String>,
}

#[derive(Subcommand)]
enum BenchCmd {
    /// The pipeline at the sensor rate: a dump looped with its recorded timing,
    /// or (with --config) the configured cameras.
    Pipeline {
        #[arg(required_unless_present = "config")]
        dump: Option<PathBuf>,
        /// Run on the cameras of this daemon config instead of a dump; with
        /// a dump, the dump's frames through that config's stages.
        #[arg(long)]
        config: Option<PathBuf>,
        #[arg(long, default_value_t = 10.0)]
        seconds: f64,
        #[arg(long)]
        json: bool,
    },
    /// The depth stage (issue 6) on a dump's TOF frames, one core.
    Depth {
        dump: PathBuf,
        /// Timed passes over the frames.
        #[arg(long, default_value_t = 10)]
        iterations: usize,
        /// Also write the first frame's cloud (valid points, mm) as .npy for a peer.
        #[arg(long)]
        export_cloud: Option<PathBuf>,
        #[arg(long)]
        json: bool,
    },
    /// The detector: fusion, letterbox, inference and post-processing per frame.
    Detect(detect_cli::BenchArgs),
    /// Polarization decoding chains on a raw PNG or a dump's first frame.
    Polar {
        file: PathBuf,
        #[arg(long)]
        json: bool,
        /// Timed iterations per chain.
        #[arg(long, default_value_t = 20)]
        iterations: usize,
    },
}

fn main() -> ExitCode {
    init_logging();
    let cli = Cli::parse();
    match dispatch(cli.cmd) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            // The one place errors are reported: the whole context chain, once.
            tracing::error!("{e:#}");
            let is_config = |c: &(dyn std::error::Error + 'static)| {
                c.is::<ConfigError>()
                    || matches!(c.downcast_ref::<stairsense::sources::SourcesError>(), Some(SourcesError::Config(_)))
            };
            if e.chain().any(is_config) {
                ExitCode::from(2)
            } else {
                ExitCode::FAILURE
            }
        }
    }
}

/// Structured logs: to journald (with fields) when systemd runs us, else to stderr.
fn init_logging() {
    use tracing_subscriber::layer::SubscriberExt;
    use tracing_subscriber::util::SubscriberInitExt;
    let filter = || tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "info".into());
    if std::env::var_os("JOURNAL_STREAM").is_some() {
        if let Ok(journald) = tracing_journald::layer() {
            tracing_subscriber::registry()
                .with(filter())
                .with(journald.with_syslog_identifier("stairsense".into()))
                .init();
            return;
        }
    }
    tracing_subscriber::fmt().with_env_filter(filter()).with_writer(std::io::stderr).init();
}

fn dispatch(cmd: Cmd) -> Result<()> {
    match cmd {
        Cmd::Run(a) => run_cmd(a),
        Cmd::Listen(a) => listen_cmd(a),
        Cmd::Record(a) => record_cmd(a),
        Cmd::Devices(a) => devices_cmd(a),
        Cmd::Synth(a) => synth_cmd(a),
        Cmd::Inspect(a) => inspect_cmd(a),
        Cmd::Calibrate(a) => calibrate_cmd(a),
        Cmd::Replay(a) => replay_cmd(a),
        Cmd::Detect(a) => detect_cli::detect_cmd(a),
        Cmd::EvalDetect(a) => detect_cli::eval_cmd(a),
        Cmd::Bench(BenchCmd::Detect(a)) => detect_cli::bench_cmd(a),
        Cmd::Bench(BenchCmd::Polar { file, json, iterations }) => bench_polar(file, json, iterations),
        Cmd::Bench(BenchCmd::Depth { dump, iterations, export_cloud, json }) => {
            bench_depth(&dump, iterations, export_cloud.as_deref(), json)
        }
        Cmd::Bench(BenchCmd::Pipeline { dump, config, seconds, json }) => bench_pipeline(dump, config, seconds, json),
    }
}

fn listen_cmd(a: ListenArgs) -> Result<()> {
    let opts = stairsense::listen::ListenOptions {
        prefix: a.prefix,
        service: a.service,
        count: a.count,
        json: a.json,
        timeout: std::time::Duration::from_secs_f64(a.timeout_s.max(0.0)),
        checksum: a.checksum,
    };
    let summary = stairsense::listen::run(&opts, &mut std::io::stdout().lock())?;
    tracing::info!(?summary, "listen finished");
    Ok(())
}

/// The sinks: iceoryx2 services when publishing, nothing otherwise.
/// The pipeline's sinks: the polar stage's, the output stage's and the recon stage's.
fn sinks(
    cfg: &Config,
    publish: bool,
) -> Result<(stairsense::pipeline::PolarSinkFactory, stairsense::pipeline::OutputSinkFactory, Box<dyn ReconSink>)> {
    if !publish || !cfg.publish.enabled {
        return Ok((
            Box::new(|| Ok(Box::new(NullSink) as Box<dyn PolarSink>)),
            Box::new(|| Ok(Box::new(NullSink) as Box<dyn OutputSink>)),
            Box::new(NullSink),
        ));
    }
    iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Error);
    let defaults = stairsense::ipc::IpcConfig::default();
    // Room for the configured reconstruction ROI.
    let (rw, rh) = match cfg.recon.roi {
        Some(r) => (r[2] as usize, r[3] as usize),
        None => (cfg.recon.roi_width as usize, cfg.recon.roi_height as usize),
    };
    let ipc_cfg = stairsense::ipc::IpcConfig {
        prefix: cfg.publish.prefix.clone(),
        recon_max_width: rw.max(defaults.recon_max_width),
        recon_max_height: rh.max(defaults.recon_max_height),
        ..defaults
    };
    let pubs = stairsense::publish::open(&ipc_cfg)
        .with_context(|| format!("opening iceoryx2 services under {:?}", ipc_cfg.prefix))?;
    let (p2, p3) = (pubs.clone(), pubs.clone());
    Ok((
        Box::new(move || Ok(Box::new(stairsense::publish::IpcPolarSink::new(pubs)) as Box<dyn PolarSink>)),
        Box::new(move || Ok(Box::new(stairsense::publish::IpcOutputSink::new(p2)) as Box<dyn OutputSink>)),
        Box::new(stairsense::publish::IpcReconSink::new(p3)),
    ))
}

fn synth_cmd(a: SynthArgs) -> Result<()> {
    let scene: Scene = a.scene.parse().with_context(|| format!("--scene {}", a.scene))?;
    let cfg = SynthConfig {
        scene,
        frames: a.frames,
        seed: a.seed,
        right: a.right,
        pixel_format: match a.pixel_format {
            PixelFormatArg::Mono8 => PixelFormat::Mono8,
            PixelFormatArg::Mono12 => PixelFormat::Mono12,
            PixelFormatArg::Mono12p => PixelFormat::Mono12p,
        },
        distance_m: a.distance_m,
        noise: !a.no_noise,
        dense_every: a.dense_every,
        walk_away: a.away,
        tof_only: a.tof_only,
        ..SynthConfig::default()
    };
    let report = synth::synthesize(&cfg, &a.output).with_context(|| format!("rendering {}", a.output.display()))?;
    println!(
        "{}: {} frames ({} polarization, {} TOF), {:.1} MB in {:.1} s",
        a.output.display(),
        report.frames,
        report.pol_frames,
        report.tof_frames,
        report.bytes as f64 / 1e6,
        report.render_ms / 1e3
    );
    Ok(())
}

fn parse_board(s: &str, square_mm: f64) -> Result<stairsense_calib::BoardSpec> {
    let (c, r) = s.split_once(['x', 'X']).with_context(|| format!("--board {s}: expected COLSxROWS, e.g. 12x9"))?;
    let cols: usize = c.trim().parse().with_context(|| format!("--board {s}: bad column count"))?;
    let rows: usize = r.trim().parse().with_context(|| format!("--board {s}: bad row count"))?;
    if cols < 3 || rows < 3 || cols > 100 || rows > 100 {
        anyhow::bail!("--board {s}: 3..=100 inner corners per side");
    }
    if !(square_mm.is_finite() && square_mm > 0.0) {
        anyhow::bail!("--square-mm {square_mm}: must be positive");
    }
    Ok(stairsense_calib::BoardSpec { inner_cols: cols, inner_rows: rows, square_mm })
}

fn calibrate_cmd(a: CalibrateArgs) -> Result<()> {
    use stairsense::calibrate::{self, CalibrateOptions, RigMethod};
    let board = parse_board(&a.board, a.square_mm)?;
    if a.wolves < 3 || a.gwo_iterations == 0 {
        anyhow::bail!("--wolves must be at least 3 and --gwo-iterations at least 1");
    }
    let opts = CalibrateOptions {
        board,
        export_views: a.export_views.clone(),
        seed: a.seed,
        method: match a.method {
            RigMethodArg::Igwo => RigMethod::ImprovedGwo,
            RigMethodArg::Gwo => RigMethod::Gwo,
            RigMethodArg::UmeyamaLm => RigMethod::UmeyamaLm,
        },
        gwo_iterations: a.gwo_iterations,
        wolves: a.wolves,
    };
    let reader = DumpReader::open(&a.dump).with_context(|| format!("calibrate {}", a.dump.display()))?;
    let bar = indicatif::ProgressBar::new(0);
    if a.quiet {
        bar.set_draw_target(indicatif::ProgressDrawTarget::hidden());
    } else if let Ok(style) = indicatif::ProgressStyle::with_template("{msg:>14} [{bar:40}] {pos}/{len}") {
        bar.set_style(style.progress_chars("=> "));
    }
    let mut last = String::new();
    let out = calibrate::calibrate(&reader, &opts, &mut |stage, i, n| {
        if stage != last {
            bar.set_message(stage.to_string());
            bar.set_length(n as u64);
            last = stage.to_string();
        }
        bar.set_position(i as u64);
    })
    .with_context(|| format!("calibrate {}", a.dump.display()))?;
    bar.finish_and_clear();
    let png = a.residuals.clone().unwrap_or_else(|| a.output.with_extension("residuals.png"));
    let written = calibrate::write_outputs(&out, &a.output, a.report.as_deref(), &png)?;
    let r = &out.report;
    println!(
        "polarization camera: {} views, {:.3} px RMS; TOF: {} views, {:.3} px RMS; {} joint views",
        r.pol.views.len(),
        r.pol.rms_px,
        r.tof.views.len(),
        r.tof.rms_px,
        r.joint_views.len()
    );
    println!("{:<36} {:>10} {:>10} {:>10} {:>10}", "method", "rms mm", "time ms", "rot deg", "trans mm");
    for m in &r.methods {
        let (rot, tr) = m.truth.map_or(("-".to_string(), "-".to_string()), |t| {
            (format!("{:.4}", t.rotation_deg), format!("{:.3}", t.translation_mm))
        });
        println!("{:<36} {:>10.4} {:>10.1} {:>10} {:>10}", m.method, m.registration_rms_mm, m.time_ms, rot, tr);
    }
    for p in written {
        println!("wrote {}", p.display());
    }
    Ok(())
}

fn inspect_cmd(a: InspectArgs) -> Result<()> {
    let reader = DumpReader::open(&a.file)?;
    if let (Some(frame), Some(out)) = (a.frame, &a.out) {
        let paths = inspect::render_frame(&reader, frame, out)?;
        for p in paths {
            println!("wrote {}", p.display());
        }
        return Ok(());
    }
    let summary = inspect::summarize(&reader)?;
    if a.json {
        println!("{}", serde_json::to_string_pretty(&summary)?);
    } else {
        print!("{summary}");
    }
    Ok(())
}

fn pipeline_options(cfg: &Config) -> PipelineOptions {
    let p = &cfg.pipeline;
    PipelineOptions {
        pair_tolerance_ns: (p.pair_tolerance_ms * 1e6) as u64,
        pair_wait_ns: (p.pair_wait_ms * 1e6) as u64,
        edge_depth: p.edge_queue_depth,
        stage_depth: p.stage_queue_depth,
        polar_threads: p.polar_threads,
        health_period: std::time::Duration::from_secs_f64(1.0 / cfg.publish.health_hz),
        depth: cfg.depth.options(),
        detector: cfg.detector.clone(),
        ..PipelineOptions::default()
    }
}

/// The rig the depth stage uses: the configured calibration, else `fallback`
/// (a replayed dump's own rig, or the recording rig).
fn pipeline_rig(cfg: &Config, fallback: Option<stairsense_drivers::Rig>) -> Result<Option<stairsense_drivers::Rig>> {
    match &cfg.rig.file {
        Some(path) => {
            let text = std::fs::read_to_string(path).with_context(|| format!("rig.file {}", path.display()))?;
            Ok(Some(toml::from_str(&text).with_context(|| format!("rig.file {}", path.display()))?))
        }
        None => Ok(fallback),
    }
}

fn run_cmd(a: RunArgs) -> Result<()> {
    let cfg = Config::load(&a.config)?;
    let (mut sources, tof_camera): (Vec<Box<dyn FrameSource>>, _) = match &cfg.sensors.replay {
        Some(dump) => (vec![Box::new(stairsense::sources::open_replay(dump, &cfg)?)], None),
        None => {
            let s = stairsense::sources::open_cameras(&cfg, &a.config)?;
            (s.sources, s.tof_camera)
        }
    };
    // Dropped on every path (errors included), which closes the file.
    let recorder = match &a.record {
        Some(path) => {
            let rig = stairsense::sources::recording_rig(&cfg, tof_camera)?;
            let rec = Recorder::create(path, &rig, 4 * sources.len(), RECORD_FRAME_BYTES)
                .with_context(|| format!("--record {}", path.display()))?;
            sources = sources
                .into_iter()
                .map(|s| Box::new(RecordingSource::new(s, rec.clone())) as Box<dyn FrameSource>)
                .collect();
            Some(rec)
        }
        None => None,
    };
    for s in &sources {
        tracing::info!(source = s.name(), "starting");
    }
    let dump_rig = match &cfg.sensors.replay {
        Some(dump) => DumpReader::open(dump).ok().and_then(|r| r.info().rig.clone()),
        None => Some(stairsense::sources::recording_rig(&cfg, tof_camera)?),
    };
    let popts = PipelineOptions { rig: pipeline_rig(&cfg, dump_rig)?, ..pipeline_options(&cfg) };
    let (polar_sink, output_sink, recon_sink) = sinks(&cfg, true)?;
    let recon = recon_stage(&cfg, popts.rig.as_ref(), recon_sink, None, false, false);
    let pipeline = Pipeline::start_with(sources, popts, polar_sink, output_sink, recon)?;
    let summary = daemon::supervise(pipeline, None)?;
    tracing::info!(frames = summary.frames, "stopped");
    if let Some(rec) = recorder {
        let stats = rec.finish()?;
        tracing::info!(path = %rec.path().display(), written = stats.written, skipped = stats.skipped, "recording closed");
    }
    Ok(())
}

/// Largest raw frame a recording buffer holds: a full 2448×2048 sensor in 16-bit.
const RECORD_FRAME_BYTES: usize = 2448 * 2048 * 2;

fn record_cmd(a: RecordArgs) -> Result<()> {
    use std::sync::atomic::{AtomicBool, Ordering};
    use std::sync::Arc;
    let cfg = Config::load(&a.config)?;
    let (sources, tof_camera): (Vec<Box<dyn FrameSource>>, _) = match &cfg.sensors.replay {
        Some(dump) => (vec![Box::new(stairsense::sources::open_replay(dump, &cfg)?)], None),
        None => {
            let s = stairsense::sources::open_cameras(&cfg, &a.config)?;
            (s.sources, s.tof_camera)
        }
    };
    let rig = stairsense::sources::recording_rig(&cfg, tof_camera)?;
    let rec = Recorder::create(&a.output, &rig, 4 * sources.len(), RECORD_FRAME_BYTES)
        .with_context(|| format!("creating {}", a.output.display()))?;
    let stop = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(sig, stop.clone()).context("installing signal handlers")?;
    }
    // Start every source before any recording thread runs, so a failure
    // leaves nothing running (the recorder closes the file when dropped).
    let mut started = Vec::new();
    for src in sources {
        let mut src = RecordingSource::new(src, rec.clone());
        if let Err(e) = src.start() {
            for s in started.iter_mut() {
                let _ = FrameSource::stop(s);
            }
            return Err(e).with_context(|| format!("starting {}", src.name()));
        }
        started.push(src);
    }
    let drains: Vec<_> = started
        .into_iter()
        .map(|mut src| {
            let stop = stop.clone();
            let name = src.name().to_string();
            std::thread::Builder::new().name(format!("rec-{}", name.split(':').next().unwrap_or("src"))).spawn(
                move || {
                    let mut frames = 0u64;
                    while !stop.load(Ordering::Relaxed) {
                        match src.next_frame(std::time::Duration::from_millis(200)) {
                            Ok(_) => frames += 1,
                            Err(SourceError::EndOfStream { .. }) => break,
                            Err(e) if e.is_transient() => {
                                tracing::debug!(source = %src.name(), error = %e, "waiting")
                            }
                            Err(e) => {
                                tracing::error!(source = %src.name(), error = %e, "source failed; its recording stops");
                                break;
                            }
                        }
                    }
                    let stats = src.stats();
                    let _ = src.stop();
                    (name, frames, stats)
                },
            )
        })
        .collect();
    tracing::info!(path = %a.output.display(), "recording; stop with Ctrl-C");
    let t0 = std::time::Instant::now();
    while !stop.load(Ordering::Relaxed) && !drains.iter().all(|d| d.as_ref().map_or(true, |h| h.is_finished())) {
        if a.seconds.is_some_and(|s| t0.elapsed().as_secs_f64() >= s) {
            break;
        }
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    stop.store(true, Ordering::Relaxed);
    // Join every thread before closing the file, whatever happened to one of them.
    let mut per_source = Vec::new();
    let mut failed = None;
    for d in drains {
        match d {
            Ok(h) => match h.join() {
                Ok(r) => per_source.push(r),
                Err(_) => failed = Some("a recording thread panicked".to_string()),
            },
            Err(e) => failed = Some(format!("spawning a recording thread: {e}")),
        }
    }
    let stats = rec.finish().with_context(|| format!("finishing {}", a.output.display()))?;
    if let Some(why) = failed {
        anyhow::bail!("{why}; {} frames were recorded in {}", stats.written, a.output.display());
    }
    println!(
        "{}: {} frames written ({:.1} MB raw), {} not recorded (writer behind), {:.1} s",
        a.output.display(),
        stats.written,
        stats.payload_bytes as f64 / 1e6,
        stats.skipped,
        t0.elapsed().as_secs_f64()
    );
    for (name, frames, s) in per_source {
        println!(
            "  {name}: {frames} frames, {} dropped, {} incomplete, {} timeouts, {} reconnects",
            s.dropped, s.incomplete, s.timeouts, s.reconnects
        );
    }
    Ok(())
}

fn devices_cmd(a: DevicesArgs) -> Result<()> {
    let mut sdk = a.vzense_sdk.clone();
    if sdk.is_none() {
        if let Some(path) = &a.config {
            let cfg = Config::load(path)?;
            sdk = cfg.sensors.tof.and_then(|t| t.sdk).map(|s| s.sdk_path);
        }
    }
    let report = stairsense::devices::scan(sdk, a.aravis_fake.clone());
    if a.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print!("{report}");
    }
    Ok(())
}

fn replay_cmd(a: ReplayArgs) -> Result<()> {
    let opts = ReplayOptions {
        timing: if a.fast { ReplayTiming::Fast } else { ReplayTiming::Recorded },
        looping: a.looping,
        buffers: 16,
        speed: a.speed,
        ..ReplayOptions::default()
    };
    if !(a.speed > 0.0 && a.speed <= 100.0) {
        anyhow::bail!("--speed {}: allowed: > 0 and ≤ 100", a.speed);
    }
    let replay = ReplaySource::open(&a.dump, opts)?;
    let scene = replay.reader().info().scene.clone();
    let dump_rig = replay.reader().info().rig.clone();
    let truths = replay.reader().truths()?;
    let plan = FaultPlan::parse(&a.faults, a.fault_seed).context("--faults")?;
    let source: Box<dyn FrameSource> =
        if plan.rules.is_empty() { Box::new(replay) } else { Box::new(FaultySource::new(replay, plan)) };
    let source: Box<dyn FrameSource> = match a.max_frames {
        Some(n) => Box::new(Limit { inner: source, left: n }),
        None => source,
    };
    let cfg = match &a.config {
        Some(p) => Config::load(p)?,
        None => Config::default(),
    };
    let mut cfg = cfg;
    if let Some(prefix) = &a.prefix {
        cfg.publish.prefix = prefix.clone();
    }
    let popts = PipelineOptions {
        lossless: a.fast,
        keep_records: true,
        rig: pipeline_rig(&cfg, dump_rig)?,
        ..pipeline_options(&cfg)
    };
    let (polar_sink, output_sink, recon_sink) = sinks(&cfg, !a.no_publish)?;
    // Dense truth for `recon_error_mm`, from a second reader of the dump.
    let truth: Option<stairsense::recon::TruthLookup> = DumpReader::open(&a.dump)
        .ok()
        .map(|r| Box::new(move |seq: u64| r.dense_truth(seq).ok().flatten()) as stairsense::recon::TruthLookup);
    let recon = recon_stage(&cfg, popts.rig.as_ref(), recon_sink, truth, true, a.fast);
    let pipeline = Pipeline::start_with(vec![source], popts, polar_sink, output_sink, recon.clone())?;
    let summary = daemon::supervise(pipeline, None)?;
    let report = ReplayReport::new(a.dump.display().to_string(), scene, &truths, summary).with_recon(&recon_log(recon));
    if let Some(path) = &a.report {
        let json = serde_json::to_string_pretty(&report)?;
        std::fs::write(path, json).with_context(|| format!("writing {}", path.display()))?;
    }
    if a.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print!("{report}");
    }
    Ok(())
}

/// The reconstruction stage for `rig`, when `[recon]` enables it; a setup
/// failure leaves the daemon running without it (logged, and in health).
fn recon_stage(
    cfg: &Config,
    rig: Option<&stairsense_drivers::Rig>,
    sink: Box<dyn ReconSink>,
    truth: Option<stairsense::recon::TruthLookup>,
    keep_log: bool,
    blocking: bool,
) -> Option<Arc<ReconStage>> {
    let rig = rig?;
    if !cfg.recon.enabled {
        return None;
    }
    match ReconStage::start(rig, &cfg.recon, sink, truth, keep_log, blocking) {
        Ok(s) => Some(Arc::new(s)),
        Err(e) => {
            tracing::warn!(error = %e, "reconstruction off");
            None
        }
    }
}

/// The reconstructions a stage kept, once the pipeline (its only other holder) has ended.
fn recon_log(stage: Option<Arc<ReconStage>>) -> Vec<stairsense::recon::ReconSummary> {
    stage.and_then(|s| Arc::try_unwrap(s).ok()).map(ReconStage::finish).unwrap_or_default()
}

/// Discards results (publishing comes with the iceoryx2 services).
struct NullSink;

impl PolarSink for NullSink {
    fn publish(
        &mut self,
        _: &stairsense_drivers::FrameMeta,
        _: &StageTimes,
        _: &stairsense::polar::Products,
    ) -> Result<(), SinkError> {
        Ok(())
    }
}

impl ReconSink for NullSink {
    fn publish(&mut self, _: &stairsense::recon::ReconFrame<'_>) -> Result<(), SinkError> {
        Ok(())
    }
}

impl OutputSink for NullSink {
    fn frame(&mut self, _: &FrameRecord) -> Result<(), SinkError> {
        Ok(())
    }
    fn health(&mut self, _: &HealthSnapshot) -> Result<(), SinkError> {
        Ok(())
    }
}

/// Ends a source after `left` frames (`--max-frames`).
struct Limit {
    inner: Box<dyn FrameSource>,
    left: u64,
}

impl FrameSource for Limit {
    fn name(&self) -> &str {
        self.inner.name()
    }
    fn start(&mut self) -> Result<(), SourceError> {
        self.inner.start()
    }
    fn next_frame(&mut self, timeout: std::time::Duration) -> Result<stairsense_drivers::Frame, SourceError> {
        if self.left == 0 {
            return Err(SourceError::EndOfStream { source_name: self.inner.name().to_string() });
        }
        let f = self.inner.next_frame(timeout)?;
        self.left -= 1;
        Ok(f)
    }
    fn stop(&mut self) -> Result<(), SourceError> {
        self.inner.stop()
    }
    fn state(&self) -> stairsense_drivers::SourceState {
        self.inner.state()
    }
    fn stats(&self) -> stairsense_drivers::source::SourceStats {
        self.inner.stats()
    }
}

fn bench_depth(dump: &std::path::Path, iterations: usize, export: Option<&std::path::Path>, json: bool) -> Result<()> {
    use stairsense::depth::{bench, DepthAnalyzer, DepthOptions};
    use stairsense_drivers::dump::DumpRecord;
    let reader = DumpReader::open(dump)?;
    let rig = reader.info().rig.clone().with_context(|| format!("{}: the dump has no rig", dump.display()))?;
    let mut frames = Vec::new();
    let mut cur = reader.cursor();
    while let Some(rec) = cur.next() {
        if let DumpRecord::Frame { meta, data } = rec? {
            if meta.stream == stairsense_drivers::StreamId::TofDepth {
                frames.push(data.chunks_exact(2).map(|b| u16::from_le_bytes([b[0], b[1]])).collect::<Vec<u16>>());
            }
        }
    }
    anyhow::ensure!(!frames.is_empty(), "{}: no TOF depth frames", dump.display());
    let mut a = DepthAnalyzer::new(&rig.tof, &rig.pol_from_tof, DepthOptions::default());
    let b = bench::run(&mut a, &frames, iterations.max(1));
    if let Some(path) = export {
        a.reset();
        a.analyse(&frames[0])?;
        let n = bench::write_cloud_npy(&a, path).with_context(|| format!("writing {}", path.display()))?;
        tracing::info!(points = n, path = %path.display(), "cloud of TOF frame 0 written");
    }
    if json {
        println!("{}", serde_json::to_string_pretty(&b)?);
    } else {
        println!("depth stage on {} TOF frames × {} passes, one core:", b.frames, b.iterations);
        println!(
            "  total {:.2} ms/frame (best {:.2})  cloud {:.2}  normals {:.2}  up {:.2}  segment {:.2}  levels {:.2}  model {:.2}",
            b.total_ms, b.min_ms, b.cloud_ms, b.normals_ms, b.up_ms, b.segment_ms, b.levels_ms, b.model_ms
        );
    }
    Ok(())
}

fn bench_pipeline(dump: Option<PathBuf>, config: Option<PathBuf>, seconds: f64, json: bool) -> Result<()> {
    // A config with a dump: the dump's frames through that config's stages
    // (detector, depth, recon settings).
    let mut cfg = match &config {
        Some(path) => Config::load(path)?,
        None => Config::default(),
    };
    let (sources, what, rig): (Vec<Box<dyn FrameSource>>, String, _) = match (&config, &dump) {
        (Some(path), None) => {
            let cams = stairsense::sources::open_cameras(&cfg, path)?;
            let rig = pipeline_rig(&cfg, Some(stairsense::sources::recording_rig(&cfg, cams.tof_camera)?))?;
            (cams.sources, format!("the cameras of {}", path.display()), rig)
        }
        (_, Some(dump)) => {
            let opts = ReplayOptions {
                timing: ReplayTiming::Recorded,
                looping: true,
                buffers: 16,
                ..ReplayOptions::default()
            };
            let src = ReplaySource::open(dump, opts)?;
            let rig = src.reader().info().rig.clone();
            (vec![Box::new(src)], dump.display().to_string(), rig)
        }
        (None, None) => anyhow::bail!("give a dump or --config"),
    };
    let rig = pipeline_rig(&cfg, rig)?;
    cfg.publish.prefix = format!("stairsense-bench-{}/", std::process::id());
    let popts = PipelineOptions { rig, ..pipeline_options(&cfg) };
    let (polar_sink, output_sink, recon_sink) = sinks(&cfg, true)?;
    let recon = recon_stage(&cfg, popts.rig.as_ref(), recon_sink, None, false, false);
    let pipeline = Pipeline::start_with(sources, popts, polar_sink, output_sink, recon.clone())?;
    let summary = daemon::supervise(pipeline, Some(std::time::Duration::from_secs_f64(seconds)))?;
    let recon_counts = recon.as_ref().map(|r| r.counts());
    drop(recon);
    let h = &summary.health;
    if json {
        println!("{}", serde_json::to_string_pretty(h)?);
        return Ok(());
    }
    let drops: u64 = h.edge_drops.iter().sum();
    println!("pipeline bench: {what} for {seconds:.0} s at the sensor rate");
    println!("  frames published {}, edge drops {drops}, bad frames {}", summary.frames, h.bad_frames);
    println!(
        "  pairing: {} paired, {} pol without TOF, {} TOF without pol, {} right frames unpaired",
        h.pairing.paired, h.pairing.unpaired_pol, h.pairing.unpaired_tof, h.pairing.unpaired_right
    );
    if let Some(c) = recon_counts {
        println!(
            "  recon (best effort, SCHED_IDLE): {} done, {} skipped while busy, {} off the rate, {} failed, \
             {} depth flights skipped while it read them",
            c.done, c.skipped_busy, c.skipped_rate, c.failed, c.flights_skipped_busy
        );
    }
    for (stage, l) in &h.stages {
        println!("  {:<11} p50 {:>8.0} µs  p99 {:>8.0} µs  max {:>8.0} µs", stage.name(), l.p50_us, l.p99_us, l.max_us);
    }
    Ok(())
}

fn bench_polar(file: PathBuf, json: bool, iterations: usize) -> Result<()> {
    let raw = if file.extension().is_some_and(|e| e.eq_ignore_ascii_case("png")) {
        polar::io::load_png(&file, stairsense_drivers::MosaicLayout::IMX250MZR)?
    } else {
        first_pol_frame(&file)?
    };
    let view = raw.view()?;
    let opts = polar::BenchOptions { iterations, ..polar::BenchOptions::default() };
    let report = polar::run_polar_bench(&view, &opts)?;
    if json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print!("{report}");
    }
    Ok(())
}

fn first_pol_frame(path: &std::path::Path) -> Result<polar::RawImage> {
    use stairsense_drivers::dump::DumpRecord;
    let reader = DumpReader::open(path)?;
    let mut cur = reader.cursor();
    while let Some(rec) = cur.next() {
        if let DumpRecord::Frame { meta, data } = rec? {
            if let (true, Some(layout)) = (meta.stream.is_polarization(), meta.layout) {
                return Ok(polar::RawImage {
                    data: data.to_vec(),
                    width: meta.width,
                    height: meta.height,
                    format: meta.pixel_format,
                    layout,
                });
            }
        }
    }
    anyhow::bail!("{}: no polarization frame in this dump", path.display())
}
