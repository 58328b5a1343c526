//! The C header `include/stairsense_msgs.h` states every size, alignment and
//! field offset in `STAIRSENSE_CHECK_*` lines (which a C compiler checks on the
//! C side); this test parses those lines and checks them against the Rust
//! types, so both sides agree on one set of numbers.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::collections::BTreeMap;
use std::mem::{align_of, offset_of, size_of};

use stairsense_msgs::*;

const HEADER: &str = include_str!("../include/stairsense_msgs.h");

#[derive(Default)]
struct Stated {
    sizes: BTreeMap<String, (usize, usize)>,
    offsets: BTreeMap<(String, String), usize>,
    defines: BTreeMap<String, String>,
}

fn parse_header() -> Stated {
    let mut st = Stated::default();
    for line in HEADER.lines() {
        let line = line.trim();
        if let Some(rest) = line.strip_prefix("STAIRSENSE_CHECK_SIZE(") {
            let args: Vec<&str> = rest.trim_end_matches(");").split(',').map(str::trim).collect();
            assert_eq!(args.len(), 3, "{line}");
            st.sizes.insert(args[0].to_owned(), (args[1].parse().unwrap(), args[2].parse().unwrap()));
        } else if let Some(rest) = line.strip_prefix("STAIRSENSE_CHECK_OFFSET(") {
            let args: Vec<&str> = rest.trim_end_matches(");").split(',').map(str::trim).collect();
            assert_eq!(args.len(), 3, "{line}");
            st.offsets.insert((args[0].to_owned(), args[1].to_owned()), args[2].parse().unwrap());
        } else if let Some(rest) = line.strip_prefix("#define STAIRSENSE_") {
            let mut it = rest.splitn(2, ' ');
            let name = it.next().unwrap_or_default().to_owned();
            let value = it.next().unwrap_or_default().trim().to_owned();
            st.defines.insert(name, value);
        }
    }
    st
}

macro_rules! check_type {
    ($st:expr, $seen:expr, $cname:literal, $t:ty, [$($f:ident),* $(,)?]) => {{
        let (size, align) = $st.sizes.get($cname).copied().unwrap_or_else(|| panic!("header states no size for {}", $cname));
        assert_eq!(size_of::<$t>(), size, "size of {}", $cname);
        assert_eq!(align_of::<$t>(), align, "alignment of {}", $cname);
        let mut fields = 0usize;
        $(
            let key = ($cname.to_owned(), stringify!($f).to_owned());
            let off = $st.offsets.get(&key).copied().unwrap_or_else(|| panic!("header states no offset for {}.{}", $cname, stringify!($f)));
            assert_eq!(offset_of!($t, $f), off, "offset of {}.{}", $cname, stringify!($f));
            $seen.push(key);
            fields += 1;
        )*
        let stated = $st.offsets.keys().filter(|(t, _)| t == $cname).count();
        assert_eq!(stated, fields, "{}: the header checks {} fields, the Rust test {}", $cname, stated, fields);
    }};
}

#[test]
fn header_matches_rust_layout() {
    let st = parse_header();
    let mut seen = Vec::new();
    check_type!(
        st,
        seen,
        "stairsense_polar_header_t",
        PolarHeader,
        [
            version,
            planes,
            seq,
            capture_ns,
            publish_ns,
            width,
            height,
            layout_deg,
            stream,
            _reserved0,
            stage_start_ns,
            stage_end_ns,
        ]
    );
    check_type!(
        st,
        seen,
        "stairsense_stair_step_t",
        StairStep,
        [
            riser_mm,
            tread_mm,
            edge_distance_horizontal_mm,
            edge_distance_vertical_mm,
            edge_left_mm,
            edge_right_mm,
            foot_horizontal_mm,
            foot_vertical_mm,
            flags,
        ]
    );
    check_type!(
        st,
        seen,
        "stairsense_stairs_msg_t",
        StairsMsg,
        [
            version,
            verdict,
            step_count,
            reason,
            raw_verdict,
            seq,
            capture_ns,
            publish_ns,
            verdict_confidence,
            stable_frames,
            yaw_deg,
            width_mm,
            confidence,
            flags,
            steps,
        ]
    );
    check_type!(
        st,
        seen,
        "stairsense_sensor_health_t",
        SensorHealth,
        [present, state, _reserved0, fps, delivered, dropped, incomplete, timeouts, reconnects,]
    );
    check_type!(
        st,
        seen,
        "stairsense_stage_health_t",
        StageHealth,
        [name, p50_us, p99_us, max_us, _reserved0, frames, drops,]
    );
    check_type!(
        st,
        seen,
        "stairsense_health_msg_t",
        HealthMsg,
        [
            version,
            stage_count,
            seq,
            uptime_ns,
            publish_ns,
            last_error_ns,
            sensors,
            stages,
            last_error,
            detector,
            recon,
            recon_status,
            recon_reason,
            _reserved1,
        ]
    );
    check_type!(
        st,
        seen,
        "stairsense_recon_header_t",
        ReconHeader,
        [
            version,
            status,
            reason,
            _reserved0,
            reason_flags,
            valid_count,
            seq,
            polar_seq,
            tof_seq,
            capture_ns,
            publish_ns,
            stage_start_ns,
            stage_end_ns,
            image_width,
            image_height,
            roi_col0,
            roi_row0,
            width,
            height,
            fx,
            fy,
            cx,
            cy,
            distortion,
            valid_fraction,
            stereo_coverage,
            depth_min_mm,
            depth_max_mm,
            depth_mean_mm,
            _reserved1,
            stairs,
        ]
    );
    assert_eq!(seen.len(), st.offsets.len(), "every offset the header states is checked");
    assert_eq!(st.sizes.len(), 7);
    assert_eq!(size_of::<ReconHeader>(), layout::RECON_HEADER_SIZE);
}

#[test]
fn header_constants_match_rust_constants() {
    let st = parse_header();
    let d = |name: &str| st.defines.get(name).cloned().unwrap_or_else(|| panic!("no #define STAIRSENSE_{name}"));
    let num = |name: &str| -> u64 {
        let v = d(name);
        let v = v.trim_end_matches('u');
        if let Some(shift) = v.strip_prefix("(1u << ") {
            1u64 << shift.trim_end_matches(')').parse::<u32>().unwrap()
        } else {
            v.parse().unwrap_or_else(|_| panic!("{name} = {v}"))
        }
    };
    let string = |name: &str| d(name).trim_matches('"').to_owned();

    assert_eq!(num("MSG_VERSION"), MSG_VERSION as u64);
    assert_eq!(string("DEFAULT_PREFIX"), DEFAULT_PREFIX);
    assert_eq!(string("SERVICE_POLAR"), SERVICE_POLAR);
    assert_eq!(string("SERVICE_STAIRS"), SERVICE_STAIRS);
    assert_eq!(string("SERVICE_HEALTH"), SERVICE_HEALTH);
    assert_eq!(string("SERVICE_EVENTS"), SERVICE_EVENTS);
    assert_eq!(string("SERVICE_RECON"), SERVICE_RECON);
    assert_eq!(num("EVENT_POLAR"), EVENT_POLAR as u64);
    assert_eq!(num("EVENT_STAIRS"), EVENT_STAIRS as u64);
    assert_eq!(num("EVENT_HEALTH"), EVENT_HEALTH as u64);
    assert_eq!(num("EVENT_PUBLISHER_GONE"), EVENT_PUBLISHER_GONE as u64);
    assert_eq!(num("EVENT_PUBLISHER_DEAD"), EVENT_PUBLISHER_DEAD as u64);
    assert_eq!(num("EVENT_RECON"), EVENT_RECON as u64);
    assert_eq!(num("EVENT_ID_MAX"), EVENT_ID_MAX as u64);
    assert_eq!(string("TYPE_NAME_POLAR_HEADER"), TYPE_NAME_POLAR_HEADER);
    assert_eq!(string("TYPE_NAME_STAIRS_MSG"), TYPE_NAME_STAIRS_MSG);
    assert_eq!(string("TYPE_NAME_HEALTH_MSG"), TYPE_NAME_HEALTH_MSG);
    assert_eq!(string("TYPE_NAME_POLAR_ELEMENT"), TYPE_NAME_POLAR_ELEMENT);
    assert_eq!(string("TYPE_NAME_RECON_HEADER"), TYPE_NAME_RECON_HEADER);
    assert_eq!(string("TYPE_NAME_RECON_ELEMENT"), TYPE_NAME_RECON_ELEMENT);
    assert_eq!(num("RECON_STATUS_NONE"), RECON_STATUS_NONE as u64);
    assert_eq!(num("RECON_STATUS_OK"), RECON_STATUS_OK as u64);
    assert_eq!(num("RECON_STATUS_DEGRADED"), RECON_STATUS_DEGRADED as u64);
    assert_eq!(num("RECON_REASON_NONE"), RECON_REASON_NONE as u64);
    assert_eq!(num("RECON_REASON_NO_RIGHT_CAMERA"), RECON_REASON_NO_RIGHT_CAMERA as u64);
    assert_eq!(num("RECON_REASON_NO_STEREO"), RECON_REASON_NO_STEREO as u64);
    assert_eq!(num("RECON_REASON_LOW_DOP"), RECON_REASON_LOW_DOP as u64);
    assert_eq!(num("RECON_REASON_NO_TOF"), RECON_REASON_NO_TOF as u64);
    assert_eq!(num("RECON_REASON_NO_REFERENCE"), RECON_REASON_NO_REFERENCE as u64);
    assert_eq!(num("RECON_REASON_MAX"), RECON_REASON_MAX as u64);
    assert_eq!(d("RECON_SEQ_NONE"), "UINT64_MAX");
    assert_eq!(RECON_SEQ_NONE, u64::MAX);
    assert_eq!(num("RECON_STATE_OFF"), RECON_STATE_OFF as u64);
    assert_eq!(num("RECON_STATE_ON"), RECON_STATE_ON as u64);
    assert_eq!(num("RECON_STATE_FAILED"), RECON_STATE_FAILED as u64);
    assert_eq!(num("RECON_STAGE_STEREO"), RECON_STAGE_STEREO as u64);
    assert_eq!(num("RECON_STAGE_RECONSTRUCTION"), RECON_STAGE_RECONSTRUCTION as u64);
    assert_eq!(num("RECON_STAGE_PUBLISH"), RECON_STAGE_PUBLISH as u64);
    assert_eq!(num("RECON_STAGES"), RECON_STAGES as u64);
    assert_eq!(num("PLANE_INTENSITY"), PLANE_INTENSITY as u64);
    assert_eq!(num("PLANE_DOP"), PLANE_DOP as u64);
    assert_eq!(num("PLANE_AOP"), PLANE_AOP as u64);
    assert_eq!(num("POLAR_PLANES"), POLAR_PLANES as u64);
    assert_eq!(num("STAGE_ACQUISITION"), STAGE_ACQUISITION as u64);
    assert_eq!(num("STAGE_PAIRING"), STAGE_PAIRING as u64);
    assert_eq!(num("STAGE_POLAR"), STAGE_POLAR as u64);
    assert_eq!(num("STAGE_PUBLISH"), STAGE_PUBLISH as u64);
    assert_eq!(num("POLAR_STAGES"), POLAR_STAGES as u64);
    assert_eq!(num("VERDICT_UNKNOWN"), VERDICT_UNKNOWN as u64);
    assert_eq!(num("VERDICT_NONE"), VERDICT_NONE as u64);
    assert_eq!(num("VERDICT_UPSTAIRS"), VERDICT_UPSTAIRS as u64);
    assert_eq!(num("VERDICT_DOWNSTAIRS"), VERDICT_DOWNSTAIRS as u64);
    assert_eq!(num("STAIRS_FLAG_GEOMETRY_VALID"), STAIRS_FLAG_GEOMETRY_VALID as u64);
    assert_eq!(num("STAIRS_FLAG_FROM_DEPTH"), STAIRS_FLAG_FROM_DEPTH as u64);
    assert_eq!(num("STAIRS_FLAG_FROM_POLARIZATION"), STAIRS_FLAG_FROM_POLARIZATION as u64);
    assert_eq!(num("STAIRS_FLAG_REFINED_BY_POLARIZATION"), STAIRS_FLAG_REFINED_BY_POLARIZATION as u64);
    assert_eq!(num("STAIRS_FLAG_TRUNCATED"), STAIRS_FLAG_TRUNCATED as u64);
    assert_eq!(num("STEP_FLAG_EDGE_SEEN"), STEP_FLAG_EDGE_SEEN as u64);
    assert_eq!(num("STEP_FLAG_TREAD_MEASURED"), STEP_FLAG_TREAD_MEASURED as u64);
    assert_eq!(num("STEP_FLAG_RISER_MEASURED"), STEP_FLAG_RISER_MEASURED as u64);
    assert_eq!(num("STEP_FLAG_FOOT_VALID"), STEP_FLAG_FOOT_VALID as u64);
    assert_eq!(num("STEP_FLAG_HEIGHT_REFINED"), STEP_FLAG_HEIGHT_REFINED as u64);
    assert_eq!(num("STEP_FLAG_NOSING_REFINED"), STEP_FLAG_NOSING_REFINED as u64);
    assert_eq!(num("STEP_FLAG_RISER_REFINED"), STEP_FLAG_RISER_REFINED as u64);
    assert_eq!(num("MAX_STEPS"), MAX_STEPS as u64);
    assert_eq!(num("SENSOR_POL_LEFT"), SENSOR_POL_LEFT as u64);
    assert_eq!(num("SENSOR_POL_RIGHT"), SENSOR_POL_RIGHT as u64);
    assert_eq!(num("SENSOR_TOF_DEPTH"), SENSOR_TOF_DEPTH as u64);
    assert_eq!(num("SENSOR_TOF_IR"), SENSOR_TOF_IR as u64);
    assert_eq!(num("MAX_SENSORS"), MAX_SENSORS as u64);
    assert_eq!(num("SENSOR_IDLE"), SENSOR_IDLE as u64);
    assert_eq!(num("SENSOR_STREAMING"), SENSOR_STREAMING as u64);
    assert_eq!(num("SENSOR_STALLED"), SENSOR_STALLED as u64);
    assert_eq!(num("SENSOR_DISCONNECTED"), SENSOR_DISCONNECTED as u64);
    assert_eq!(num("SENSOR_RECONNECTING"), SENSOR_RECONNECTING as u64);
    assert_eq!(num("SENSOR_ENDED"), SENSOR_ENDED as u64);
    assert_eq!(num("MAX_STAGES"), MAX_STAGES as u64);
    assert_eq!(num("STAGE_NAME_LEN"), STAGE_NAME_LEN as u64);
    assert_eq!(num("LAST_ERROR_LEN"), LAST_ERROR_LEN as u64);
}

/// Where a C compiler exists, the header's own static asserts must hold too.
#[test]
fn header_compiles_with_its_static_asserts() {
    let Some(cc) = ["cc", "gcc", "clang"]
        .into_iter()
        .find(|c| std::process::Command::new(c).arg("--version").output().map(|o| o.status.success()).unwrap_or(false))
    else {
        println!("skipped: no C compiler on PATH");
        return;
    };
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("include");
    let out = std::process::Command::new(cc)
        .args(["-std=c11", "-Wall", "-Werror", "-Wpadded", "-fsyntax-only", "-x", "c", "-"])
        .arg(format!("-I{}", dir.display()))
        .stdin(std::process::Stdio::piped())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .and_then(|mut child| {
            use std::io::Write;
            if let Some(mut stdin) = child.stdin.take() {
                stdin.write_all(b"#include \"stairsense_msgs.h\"\n")?;
            }
            child.wait_with_output()
        })
        .unwrap();
    assert!(out.status.success(), "{cc} rejected the header:\n{}", String::from_utf8_lossy(&out.stderr));
}
