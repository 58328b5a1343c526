//! A MER-502 stand-in on libaravis's own in-process fake device: a custom
//! GenICam description (2448×2048, Mono8/Mono12/Mono12p, ReverseX/Y, user
//! id) and a fill callback that writes a dump's raw frames into the real
//! ArvBuffer/ArvStream path. The driver under test is the production
//! [`Mer502Source`]; only the camera is fake.
//!
//! Unplug is simulated the way a real camera signals it: the device emits
//! `control-lost`, and opening fails until [`FakeMer502::replug`].

use std::ffi::{c_void, CString};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicPtr, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, Once};

use aravis::glib::object::ObjectExt;
use aravis::glib::translate::ToGlibPtr;
use aravis::{Camera, FakeDevice};
use stairsense_drivers::dump::{DumpReader, DumpRecord};
use stairsense_drivers::mer502::{CameraOpener, Mer502Error, Mer502Options, Mer502Source};
use stairsense_drivers::{PixelFormat, StreamId};

/// The GenICam XML shipped with hw-mocks.
pub fn genicam_path() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("data/fake-mer502.xml")
}

/// Why the harness could not be set up.
#[derive(Debug, thiserror::Error)]
pub enum FakeAravisError {
    #[error(transparent)]
    Dump(#[from] stairsense_drivers::dump::DumpError),
    #[error("{path}: no {stream} frames to serve")]
    NoFrames { path: PathBuf, stream: StreamId },
    #[error("{path}: {stream} frames change size or format (frame {index}); the fake serves one geometry")]
    Mixed { path: PathBuf, stream: StreamId, index: usize },
}

/// Frames the fill callback serves, in order, looping.
struct FillPlayer {
    frames: Vec<Vec<u8>>,
    pfnc: u32,
    filled: AtomicU64,
    mismatched: AtomicU64,
    /// The current device's fake camera, to act as its trigger logic.
    camera: AtomicPtr<aravis_sys::ArvFakeCamera>,
    /// TriggerSoftware commands seen and acknowledged.
    triggers: AtomicU64,
}

/// Writes the next dump frame into the buffer the fake stream thread fills.
unsafe extern "C" fn fill_from_dump(
    buffer: *mut aravis_sys::ArvBuffer,
    data: *mut c_void,
    _exposure_us: u32,
    _gain: u32,
    pixel_format: aravis_sys::ArvPixelFormat,
) {
    if buffer.is_null() || data.is_null() {
        return;
    }
    // SAFETY: `data` is the FillPlayer the opener registered; it lives in an
    // Arc held by the harness and by every opener closure.
    let player = unsafe { &*(data as *const FillPlayer) };
    let _ = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        // SAFETY: a valid ArvBuffer passed by libaravis for the duration of the call.
        let (ptr, w, h) = unsafe {
            let mut size = 0usize;
            let ptr = aravis_sys::arv_buffer_get_data(buffer, &mut size);
            (ptr, aravis_sys::arv_buffer_get_image_width(buffer), aravis_sys::arv_buffer_get_image_height(buffer))
        };
        let bits = ((pixel_format >> 16) & 0xff) as usize;
        let need = (w.max(0) as usize * h.max(0) as usize * bits) / 8;
        // The in-process fake stream ignores trigger mode; acknowledge the
        // driver's TriggerSoftware commands here, as the camera would.
        let cam = player.camera.load(Ordering::Acquire);
        // SAFETY: the camera of the device whose stream is calling us.
        if !cam.is_null() && unsafe { aravis_sys::arv_fake_camera_check_and_acknowledge_software_trigger(cam) } != 0 {
            player.triggers.fetch_add(1, Ordering::Relaxed);
        }
        let k = player.filled.fetch_add(1, Ordering::Relaxed) as usize;
        let frame = &player.frames[k % player.frames.len()];
        if ptr.is_null() || frame.len() != need || pixel_format != player.pfnc {
            player.mismatched.fetch_add(1, Ordering::Relaxed);
            return;
        }
        // SAFETY: arv_fake_camera_fill_buffer checked that the buffer holds
        // the payload (width × height × bpp) before calling us.
        unsafe { std::ptr::copy_nonoverlapping(frame.as_ptr(), ptr, need) };
    }));
}

/// The fake camera with its frames, unplug switch and opener.
pub struct FakeMer502 {
    player: Arc<FillPlayer>,
    serial: String,
    width: u32,
    height: u32,
    pixel_format: PixelFormat,
    unplugged: Arc<AtomicBool>,
    current: Arc<Mutex<Option<FakeDevice>>>,
    opens: Arc<AtomicU64>,
}

static GENICAM: Once = Once::new();

impl FakeMer502 {
    /// Serves the frames of `stream` from the dump at `path`.
    pub fn from_dump(path: &Path, stream: StreamId, serial: &str) -> Result<Self, FakeAravisError> {
        let reader = DumpReader::open(path)?;
        let mut frames = Vec::new();
        let mut geometry = None;
        let mut cursor = reader.cursor();
        while let Some(rec) = cursor.next() {
            if let DumpRecord::Frame { meta, data } = rec? {
                if meta.stream != stream {
                    continue;
                }
                let g = (meta.width, meta.height, meta.pixel_format);
                if *geometry.get_or_insert(g) != g {
                    return Err(FakeAravisError::Mixed { path: path.into(), stream, index: frames.len() });
                }
                frames.push(data.to_vec());
            }
        }
        let Some((width, height, pixel_format)) = geometry else {
            return Err(FakeAravisError::NoFrames { path: path.into(), stream });
        };
        Ok(Self::from_frames(frames, width, height, pixel_format, serial))
    }

    /// Serves `frames` (raw payloads of `width`×`height` `pixel_format`).
    pub fn from_frames(frames: Vec<Vec<u8>>, width: u32, height: u32, pixel_format: PixelFormat, serial: &str) -> Self {
        GENICAM.call_once(|| {
            if let Ok(p) = CString::new(genicam_path().to_string_lossy().as_bytes()) {
                // SAFETY: set once per process, before any fake device exists.
                unsafe { aravis_sys::arv_set_fake_camera_genicam_filename(p.as_ptr()) };
            }
        });
        FakeMer502 {
            player: Arc::new(FillPlayer {
                frames,
                pfnc: pixel_format.pfnc(),
                filled: AtomicU64::new(0),
                mismatched: AtomicU64::new(0),
                camera: AtomicPtr::new(std::ptr::null_mut()),
                triggers: AtomicU64::new(0),
            }),
            serial: serial.to_string(),
            width,
            height,
            pixel_format,
            unplugged: Arc::new(AtomicBool::new(false)),
            current: Arc::new(Mutex::new(None)),
            opens: Arc::new(AtomicU64::new(0)),
        }
    }

    /// Driver options matching the served frames (ROI = frame size at 0,0).
    pub fn options(&self, fps: f64) -> Mer502Options {
        Mer502Options {
            serial: Some(self.serial.clone()),
            pixel_format: self.pixel_format,
            fps,
            roi: Some(stairsense_drivers::mer502::Roi {
                offset_x: 0,
                offset_y: 0,
                width: self.width,
                height: self.height,
            }),
            reconnect_ms: 50,
            reconnect_max_ms: 400,
            stall_ms: 500,
            ..Mer502Options::default()
        }
    }

    /// The frames served, in order.
    pub fn frames(&self) -> &[Vec<u8>] {
        &self.player.frames
    }

    /// Frames the fake has filled so far, and fills whose geometry did not match.
    pub fn filled(&self) -> (u64, u64) {
        (self.player.filled.load(Ordering::Relaxed), self.player.mismatched.load(Ordering::Relaxed))
    }

    /// TriggerSoftware commands the fake acknowledged.
    pub fn triggers(&self) -> u64 {
        self.player.triggers.load(Ordering::Relaxed)
    }

    /// A register of the current fake device (0x300 TriggerMode, 0x304 TriggerSource, ...).
    pub fn register(&self, address: u32) -> Option<u32> {
        let cur = self.current.lock().ok()?;
        cur.as_ref()?.fake_camera()?.read_register(address)
    }

    /// Successful opens (1 + reconnects).
    pub fn opens(&self) -> u64 {
        self.opens.load(Ordering::Relaxed)
    }

    /// Opens a fresh fake device with the dump fill; fails while unplugged.
    pub fn opener(&self) -> CameraOpener {
        let player = self.player.clone();
        let serial = self.serial.clone();
        let unplugged = self.unplugged.clone();
        let current = self.current.clone();
        let opens = self.opens.clone();
        Box::new(move || {
            if unplugged.load(Ordering::Relaxed) {
                return Err(Mer502Error::NotFound {
                    wanted: format!("serial {serial:?}"),
                    found: "none (unplugged)".into(),
                });
            }
            let aravis_err = |op: &str, e: aravis::glib::Error| Mer502Error::Aravis {
                device: format!("fake:{serial}"),
                operation: op.into(),
                detail: e.message().to_string(),
            };
            let device = FakeDevice::new(&serial).map_err(|e| aravis_err("create fake device", e))?;
            let Some(fake) = device.fake_camera() else {
                return Err(Mer502Error::Aravis {
                    device: format!("fake:{serial}"),
                    operation: "get fake camera".into(),
                    detail: "none".into(),
                });
            };
            // Poll for triggers well above any rate the driver is asked for.
            fake.set_trigger_frequency(200.0);
            player.camera.store(fake.to_glib_none().0, Ordering::Release);
            // SAFETY: the player outlives the device (Arc held by this closure and the harness).
            unsafe {
                aravis_sys::arv_fake_camera_set_fill_pattern(
                    fake.to_glib_none().0,
                    Some(fill_from_dump),
                    Arc::as_ptr(&player) as *mut c_void,
                )
            };
            let camera = Camera::with_device(&device).map_err(|e| aravis_err("open fake camera", e))?;
            if let Ok(mut cur) = current.lock() {
                *cur = Some(device);
            }
            opens.fetch_add(1, Ordering::Relaxed);
            Ok(camera)
        })
    }

    /// The production driver on this fake.
    pub fn source(&self, opts: Mer502Options, stream: StreamId) -> Mer502Source {
        Mer502Source::with_opener(opts, stream, self.opener())
    }

    /// Pulls the cable: the device signals control-lost, and opens fail.
    pub fn unplug(&self) {
        self.unplugged.store(true, Ordering::Relaxed);
        if let Ok(cur) = self.current.lock() {
            if let Some(dev) = cur.as_ref() {
                dev.emit_by_name::<()>("control-lost", &[]);
            }
        }
    }

    /// Plugs it back in: the next reconnect attempt succeeds.
    pub fn replug(&self) {
        self.unplugged.store(false, Ordering::Relaxed);
    }
}
