//! Loading ONNX Runtime at run time (`ort` with `load-dynamic`): the library
//! path comes from the config, else `ORT_DYLIB_PATH`, else the packaged copy.
//! One library and one environment per process (an ONNX Runtime rule), so
//! the first successful load wins and a later load of another path is an
//! error instead of a silent mismatch. We check the file ourselves before
//! handing it to `ort`, whose own fallback would panic on a missing library.

use std::path::{Path, PathBuf};
use std::sync::{Mutex, OnceLock};

use ort::environment::Environment;
use ort::session::builder::GraphOptimizationLevel;
use ort::session::Session;

use super::DetectError;

/// Where the Debian package installs the library (from the PyPI wheel).
pub const PACKAGED_LIBRARY: &str = "/usr/lib/stairsense/libonnxruntime.so";

/// The loaded runtime.
#[derive(Debug)]
pub struct Runtime {
    path: PathBuf,
    env: Environment,
}

static RUNTIME: OnceLock<Runtime> = OnceLock::new();
static LOADING: Mutex<()> = Mutex::new(());

/// The library to load: `configured`, else `ORT_DYLIB_PATH`, else the
/// packaged copy; the first that is given (a given path must exist).
pub fn resolve_library(configured: Option<&Path>) -> Result<PathBuf, DetectError> {
    let env = std::env::var_os("ORT_DYLIB_PATH").filter(|v| !v.is_empty()).map(PathBuf::from);
    let (path, source) = match (configured, env) {
        (Some(p), _) => (p.to_path_buf(), "detector.runtime_library"),
        (None, Some(p)) => (p, "ORT_DYLIB_PATH"),
        (None, None) => (PathBuf::from(PACKAGED_LIBRARY), "the packaged default"),
    };
    if path.is_file() {
        Ok(path)
    } else {
        Err(DetectError::RuntimeMissing { tried: format!("{} ({source})", path.display()) })
    }
}

impl Runtime {
    /// Loads the library at `path` (once per process) and creates the environment.
    pub fn load(path: &Path) -> Result<&'static Runtime, DetectError> {
        if !path.is_file() {
            return Err(DetectError::RuntimeMissing { tried: path.display().to_string() });
        }
        let _guard = LOADING.lock().unwrap_or_else(|p| p.into_inner());
        if let Some(rt) = RUNTIME.get() {
            return if same_file(&rt.path, path) {
                Ok(rt)
            } else {
                Err(DetectError::RuntimeConflict { loaded: rt.path.clone(), requested: path.to_path_buf() })
            };
        }
        let fail = |detail: String| DetectError::RuntimeLoad { path: path.to_path_buf(), detail };
        let builder = ort::init_from(path).map_err(|e| fail(e.to_string()))?;
        let env = builder.with_name("stairsense").build().map_err(|e| fail(e.to_string()))?;
        Ok(RUNTIME.get_or_init(|| Runtime { path: path.to_path_buf(), env }))
    }

    /// Resolves (config, `ORT_DYLIB_PATH`, packaged) and loads.
    pub fn from_config(configured: Option<&Path>) -> Result<&'static Runtime, DetectError> {
        Runtime::load(&resolve_library(configured)?)
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// A CPU session on `threads` intra-op threads, without spinning (ONNX
    /// Runtime's pools busy-wait by default, which steals the other stages' cores).
    pub fn session(&self, model: &Path, threads: usize) -> Result<Session, DetectError> {
        if !model.is_file() {
            return Err(DetectError::ModelMissing { path: model.to_path_buf() });
        }
        let fail = |detail: String| DetectError::ModelLoad { path: model.to_path_buf(), detail };
        Session::builder(&self.env)
            .map_err(|e| fail(e.to_string()))?
            .with_optimization_level(GraphOptimizationLevel::Level3)
            .map_err(|e| fail(e.to_string()))?
            .with_intra_threads(threads.max(1))
            .map_err(|e| fail(e.to_string()))?
            .with_inter_threads(1)
            .map_err(|e| fail(e.to_string()))?
            .with_intra_op_spinning(false)
            .map_err(|e| fail(e.to_string()))?
            .with_inter_op_spinning(false)
            .map_err(|e| fail(e.to_string()))?
            .commit_from_file(model)
            .map_err(|e| fail(e.to_string()))
    }
}

fn same_file(a: &Path, b: &Path) -> bool {
    match (a.canonicalize(), b.canonicalize()) {
        (Ok(x), Ok(y)) => x == y,
        _ => a == b,
    }
}

/// The runtime library inside a Python virtual environment's onnxruntime
/// wheel (`.venv/lib/python3.*/site-packages/onnxruntime/capi/`), for tests
/// and tools that run from a checkout.
pub fn find_in_venv(venv: &Path) -> Option<PathBuf> {
    let lib = std::fs::read_dir(venv.join("lib")).ok()?;
    for py in lib.flatten() {
        let capi = py.path().join("site-packages/onnxruntime/capi");
        let Ok(files) = std::fs::read_dir(&capi) else { continue };
        for f in files.flatten() {
            let name = f.file_name();
            let name = name.to_string_lossy();
            if name.starts_with("libonnxruntime.so.") && !name.contains("providers") {
                return Some(f.path());
            }
        }
    }
    None
}
