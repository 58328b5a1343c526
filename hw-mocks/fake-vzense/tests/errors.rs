//! Configuration and device errors are typed, name what failed, and never panic.

mod common;

use std::path::PathBuf;

use common::Fake;
use stairsense_drivers::vzense::{list_devices, VzenseConnectStatus, VzenseError, VzenseSdkOptions, VzenseSdkSource};
use stairsense_drivers::{FrameSource, SourceError};

#[test]
fn missing_library_says_which_path_was_tried() {
    let path = PathBuf::from("/nonexistent/vzense/libvzense_api.so");
    let e = VzenseSdkSource::open(VzenseSdkOptions::new(&path)).err().expect("must fail");
    assert!(matches!(&e, VzenseError::LibraryNotFound { path: p } if *p == path), "{e}");
    assert!(e.to_string().contains("/nonexistent/vzense/libvzense_api.so"));
    // A directory is searched for libvzense_api.so.
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let e = list_devices(&dir).unwrap_err();
    assert!(matches!(&e, VzenseError::LibraryNotFound { path: p } if *p == dir.join("libvzense_api.so")), "{e}");
}

#[test]
fn a_library_without_the_api_is_a_missing_symbol() {
    // The C library: a loadable .so that is no Vzense SDK.
    let libc = PathBuf::from(format!("/lib/{}-linux-gnu/libc.so.6", std::env::consts::ARCH));
    assert!(libc.is_file(), "{} not found on this system", libc.display());
    let e = VzenseSdkSource::open(VzenseSdkOptions::new(&libc)).err().expect("must fail");
    assert!(matches!(e, VzenseError::MissingSymbol { symbol: "Ps2_Initialize", .. }), "{e}");
}

#[test]
fn unknown_serial_is_device_not_found_listing_what_exists() {
    let fake = Fake::acquire();
    let mut o = fake.options();
    o.serial = Some("NOPE".into());
    let e = VzenseSdkSource::open(o).err().expect("must fail");
    match &e {
        VzenseError::DeviceNotFound { wanted, found } => {
            assert!(wanted.contains("NOPE"));
            assert_eq!(found.len(), 1);
            assert!(found[0].contains("FAKE550U0001"));
        }
        other => panic!("expected DeviceNotFound, got {other}"),
    }
    // The right serial and the URI both open it.
    let mut o = fake.options();
    o.serial = Some("FAKE550U0001".into());
    drop(VzenseSdkSource::open(o).unwrap());
    let mut o = fake.options();
    o.uri = Some("DCAM550U:sn=FAKE550U0001".into());
    drop(VzenseSdkSource::open(o).unwrap());
}

#[test]
fn unsupported_fps_is_rejected_before_touching_the_device() {
    let fake = Fake::acquire();
    let mut o = fake.options();
    o.fps = Some(25);
    let e = VzenseSdkSource::open(o).err().expect("must fail");
    assert!(matches!(e, VzenseError::InvalidFps { fps: 25 }), "{e}");
    let mut o = fake.options();
    o.fps = Some(15);
    drop(VzenseSdkSource::open(o).unwrap());
}

#[test]
fn list_devices_reports_the_fake_camera() {
    let fake = Fake::acquire();
    let devices = list_devices(&fake.sdk_path).unwrap();
    assert_eq!(devices.len(), 1);
    let d = &devices[0];
    assert_eq!(d.model, "DCAM550U");
    assert_eq!(d.serial, "FAKE550U0001");
    assert_eq!(d.uri, "DCAM550U:sn=FAKE550U0001");
    assert!(!d.firmware.is_empty());
    assert_eq!(d.status, VzenseConnectStatus::Connected);
}

#[test]
fn unplugged_at_start_is_a_typed_device_error() {
    let fake = Fake::acquire();
    let mut src = fake.open_started();
    src.stop().unwrap();
    fake.unplug();
    let e = src.start().unwrap_err();
    match &e {
        SourceError::Device { operation, detail, .. } => {
            assert_eq!(*operation, "Ps2_StartStream");
            assert_eq!(detail, "PsRetNoDeviceConnected (-1)");
        }
        other => panic!("expected a Device error, got {other}"),
    }
    assert!(VzenseSdkSource::open(fake.options()).is_err());
    fake.replug();
}

#[test]
fn next_frame_before_start_is_not_started() {
    let fake = Fake::acquire();
    let mut src = VzenseSdkSource::open(fake.options()).unwrap();
    let e = src.next_frame(std::time::Duration::from_millis(10)).unwrap_err();
    assert!(matches!(e, SourceError::NotStarted { .. }));
}
