//! Shared by the fake-SDK tests: finds the built `libvzense_api.so`, loads
//! its test controls, and serialises tests (the fake's state is process-global).

#![allow(dead_code, clippy::unwrap_used, clippy::expect_used)]

use std::ffi::{c_char, c_int, CString};
use std::path::{Path, PathBuf};
use std::sync::{Mutex, MutexGuard};
use std::time::Duration;

use stairsense_drivers::vzense::{VzenseSdkOptions, VzenseSdkSource, SDK_LIBRARY_NAME};
use stairsense_drivers::{Frame, FrameSource, SourceError};

/// One test at a time per process touches the fake (cargo test runs tests on threads).
static FAKE_LOCK: Mutex<()> = Mutex::new(());

/// `libvzense_api.so` as cargo built it: next to the test binary
/// (`target/<profile>/deps/`) or one level up (`target/<profile>/`).
pub fn fake_sdk_path() -> PathBuf {
    let exe = std::env::current_exe().expect("test binary path");
    let deps = exe.parent().expect("test binary directory").to_path_buf();
    let mut tried = Vec::new();
    for dir in [Some(deps.as_path()), deps.parent()].into_iter().flatten() {
        let candidate = dir.join(SDK_LIBRARY_NAME);
        if candidate.is_file() {
            return candidate;
        }
        tried.push(candidate);
    }
    panic!(
        "the fake SDK {SDK_LIBRARY_NAME} was not built; looked at {tried:?} \
         (build it with `cargo test -p stairsense-fake-vzense`)"
    );
}

/// The dump the tests replay.
pub fn dump_path() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../dumps/upstairs.mcap")
}

/// The loaded fake with its test controls; holds the process-wide test lock.
pub struct Fake {
    pub sdk_path: PathBuf,
    lib: libloading::Library,
    _guard: MutexGuard<'static, ()>,
}

impl Fake {
    /// Locks, loads the fake, resets it to a plugged camera replaying
    /// `upstairs.mcap` from its start, unpaced.
    pub fn acquire() -> Fake {
        let guard = FAKE_LOCK.lock().unwrap_or_else(|e| e.into_inner());
        let sdk_path = fake_sdk_path();
        // SAFETY: our own fake; no initialisers with requirements.
        let lib = unsafe { libloading::Library::new(&sdk_path) }.expect("load fake SDK");
        let fake = Fake { sdk_path, lib, _guard: guard };
        fake.call0("stairsense_fake_vzense_reset");
        let path = CString::new(dump_path().to_str().unwrap()).unwrap();
        // SAFETY: exported with this signature by the fake.
        let rc = unsafe {
            let f: libloading::Symbol<unsafe extern "C" fn(*const c_char) -> c_int> =
                fake.lib.get(b"stairsense_fake_vzense_set_dump").unwrap();
            f(path.as_ptr())
        };
        assert_eq!(rc, 0, "fake could not read {}", dump_path().display());
        fake.set_fast(true);
        fake
    }

    fn call0(&self, name: &str) {
        // SAFETY: exported with this signature by the fake.
        unsafe {
            let f: libloading::Symbol<unsafe extern "C" fn()> = self.lib.get(name.as_bytes()).unwrap();
            f()
        }
    }

    pub fn set_fast(&self, fast: bool) {
        // SAFETY: exported with this signature by the fake.
        unsafe {
            let f: libloading::Symbol<unsafe extern "C" fn(c_int)> =
                self.lib.get(b"stairsense_fake_vzense_set_fast").unwrap();
            f(c_int::from(fast))
        }
    }

    pub fn stall(&self, ms: u32) {
        // SAFETY: exported with this signature by the fake.
        unsafe {
            let f: libloading::Symbol<unsafe extern "C" fn(u32)> =
                self.lib.get(b"stairsense_fake_vzense_stall").unwrap();
            f(ms)
        }
    }

    pub fn corrupt_next(&self, n: u32) {
        // SAFETY: exported with this signature by the fake.
        unsafe {
            let f: libloading::Symbol<unsafe extern "C" fn(u32)> =
                self.lib.get(b"stairsense_fake_vzense_corrupt_next").unwrap();
            f(n)
        }
    }

    pub fn unplug(&self) {
        self.call0("stairsense_fake_vzense_unplug");
    }

    pub fn replug(&self) {
        self.call0("stairsense_fake_vzense_replug");
    }

    /// Options for the fake with short timeouts and backoff.
    pub fn options(&self) -> VzenseSdkOptions {
        let mut o = VzenseSdkOptions::new(&self.sdk_path);
        o.read_timeout_ms = 100;
        o.reconnect_backoff_ms = 20;
        o.reconnect_backoff_max_ms = 80;
        o
    }

    pub fn open_started(&self) -> VzenseSdkSource {
        let mut s = VzenseSdkSource::open(self.options()).expect("open the fake DCAM550");
        s.start().expect("start");
        s
    }
}

/// The next frame, skipping transient errors, within `total`.
pub fn next_frame_within(s: &mut impl FrameSource, total: Duration) -> Frame {
    let t0 = std::time::Instant::now();
    loop {
        match s.next_frame(Duration::from_millis(200)) {
            Ok(f) => return f,
            Err(e) if e.is_transient() && t0.elapsed() < total => continue,
            Err(e) => panic!("no frame within {total:?}: {e}"),
        }
    }
}

/// Whether an error is the given variant (for readable asserts).
pub fn is_timeout(e: &SourceError) -> bool {
    matches!(e, SourceError::Timeout { .. })
}
