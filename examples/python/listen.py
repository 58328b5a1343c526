#!/usr/bin/env python3
"""Python subscriber of the stairsense daemon (PyPI `iceoryx2==0.10.0`).

Receives `polar`, `stairs`, `health` and `recon` samples zero-copy through
ctypes mirrors of the Rust `#[repr(C)]` types in `msgs/src/lib.rs` (same
iceoryx2 type names, sizes and alignments), validates them and prints one
line per sample, JSON lines with `--json`. It blocks in a WaitSet on the
`events` service like the Rust `stairsense listen`.

    .venv/bin/python examples/python/listen.py --prefix stairsense/ --count 10 --json

Exit status: 0 when `--count` samples arrived (or, without `--count`, on
timeout/signal), 2 when the timeout hit before `--count`, 3 when the services
never appeared, 1 when a sample failed validation.

Note the binding's bug in 0.10.0: for a slice of elements larger than one
byte, `sample.payload().len()` returns bytes, not elements. This script sizes
the `polar` and `recon` payloads from `sample.header.number_of_elements` instead.
"""

import argparse
import ctypes
import json
import math
import sys
import time
import zlib

import iceoryx2 as iox2

try:  # optional: faster statistics on full-size frames
    import numpy as np
except ImportError:  # pragma: no cover - numpy is optional
    np = None

MSG_VERSION = 3
SERVICE_POLAR = "polar"
SERVICE_STAIRS = "stairs"
SERVICE_HEALTH = "health"
SERVICE_RECON = "recon"
STAIRS_FLAG_REFINED_BY_POLARIZATION = 1 << 3
SERVICE_EVENTS = "events"
EVENT_POLAR = 1
EVENT_STAIRS = 2
EVENT_HEALTH = 3
EVENT_RECON = 4
EVENT_PUBLISHER_GONE = 14
# The longest wait between drains (as `stairsense listen`'s 200 ms slice).
WAIT_SLICE_S = 0.2
EVENT_PUBLISHER_DEAD = 15
EVENT_ID_MAX = 15
POLAR_STAGES = 4
MAX_STEPS = 16
MAX_SENSORS = 4
MAX_STAGES = 8
VERDICTS = {0: "unknown", 1: "none", 2: "upstairs", 3: "downstairs"}
SENSOR_NAMES = ["pol_left", "pol_right", "tof_depth", "tof_ir"]
SENSOR_STATES = {0: "idle", 1: "streaming", 2: "stalled", 3: "disconnected", 4: "reconnecting", 5: "ended"}
RECON_STAGES = 3
RECON_STATUS_NONE, RECON_STATUS_OK, RECON_STATUS_DEGRADED = 0, 1, 2
RECON_STATUSES = {RECON_STATUS_NONE: "none", RECON_STATUS_OK: "ok", RECON_STATUS_DEGRADED: "degraded"}
RECON_REASON_NONE = 0
RECON_REASON_NO_RIGHT_CAMERA = 1
RECON_REASON_NO_STEREO = 2
RECON_REASON_LOW_DOP = 3
RECON_REASON_NO_TOF = 4
RECON_REASON_NO_REFERENCE = 5
RECON_REASONS = {0: "none", 1: "no_right_camera", 2: "no_stereo", 3: "low_dop", 4: "no_tof", 5: "no_reference"}
RECON_SEQ_NONE = 2**64 - 1


class PolarHeader(ctypes.Structure):
    """User header of a `polar` sample (msgs::PolarHeader)."""

    _fields_ = [
        ("version", ctypes.c_uint32),
        ("planes", ctypes.c_uint32),
        ("seq", ctypes.c_uint64),
        ("capture_ns", ctypes.c_uint64),
        ("publish_ns", ctypes.c_uint64),
        ("width", ctypes.c_uint32),
        ("height", ctypes.c_uint32),
        ("layout_deg", ctypes.c_uint16 * 4),
        ("stream", ctypes.c_uint32),
        ("_reserved0", ctypes.c_uint32),
        ("stage_start_ns", ctypes.c_uint64 * POLAR_STAGES),
        ("stage_end_ns", ctypes.c_uint64 * POLAR_STAGES),
    ]

    @staticmethod
    def type_name() -> str:
        return "stairsense/v3/PolarHeader"


class StairStep(ctypes.Structure):
    """msgs::StairStep."""

    _fields_ = [
        ("riser_mm", ctypes.c_float),
        ("tread_mm", ctypes.c_float),
        ("edge_distance_horizontal_mm", ctypes.c_float),
        ("edge_distance_vertical_mm", ctypes.c_float),
        ("edge_left_mm", ctypes.c_float * 3),
        ("edge_right_mm", ctypes.c_float * 3),
        ("foot_horizontal_mm", ctypes.c_float),
        ("foot_vertical_mm", ctypes.c_float),
        ("flags", ctypes.c_uint32),
    ]

    @staticmethod
    def type_name() -> str:
        return "stairsense/v3/StairStep"


class StairsMsg(ctypes.Structure):
    """Payload of the `stairs` service (msgs::StairsMsg)."""

    _fields_ = [
        ("version", ctypes.c_uint32),
        ("verdict", ctypes.c_uint8),
        ("step_count", ctypes.c_uint8),
        ("reason", ctypes.c_uint8),
        ("raw_verdict", ctypes.c_uint8),
        ("seq", ctypes.c_uint64),
        ("capture_ns", ctypes.c_uint64),
        ("publish_ns", ctypes.c_uint64),
        ("verdict_confidence", ctypes.c_float),
        ("stable_frames", ctypes.c_uint32),
        ("yaw_deg", ctypes.c_float),
        ("width_mm", ctypes.c_float),
        ("confidence", ctypes.c_float),
        ("flags", ctypes.c_uint32),
        ("steps", StairStep * MAX_STEPS),
    ]

    @staticmethod
    def type_name() -> str:
        return "stairsense/v3/StairsMsg"


class SensorHealth(ctypes.Structure):
    """msgs::SensorHealth."""

    _fields_ = [
        ("present", ctypes.c_uint8),
        ("state", ctypes.c_uint8),
        ("_reserved0", ctypes.c_uint8 * 2),
        ("fps", ctypes.c_float),
        ("delivered", ctypes.c_uint64),
        ("dropped", ctypes.c_uint64),
        ("incomplete", ctypes.c_uint64),
        ("timeouts", ctypes.c_uint64),
        ("reconnects", ctypes.c_uint64),
    ]

    @staticmethod
    def type_name() -> str:
        return "stairsense/v3/SensorHealth"


class StageHealth(ctypes.Structure):
    """msgs::StageHealth."""

    _fields_ = [
        ("name", ctypes.c_char * 16),
        ("p50_us", ctypes.c_float),
        ("p99_us", ctypes.c_float),
        ("max_us", ctypes.c_float),
        ("_reserved0", ctypes.c_uint32),
        ("frames", ctypes.c_uint64),
        ("drops", ctypes.c_uint64),
    ]

    @staticmethod
    def type_name() -> str:
        return "stairsense/v3/StageHealth"


class HealthMsg(ctypes.Structure):
    """Payload of the `health` service (msgs::HealthMsg)."""

    _fields_ = [
        ("version", ctypes.c_uint32),
        ("stage_count", ctypes.c_uint32),
        ("seq", ctypes.c_uint64),
        ("uptime_ns", ctypes.c_uint64),
        ("publish_ns", ctypes.c_uint64),
        ("last_error_ns", ctypes.c_uint64),
        ("sensors", SensorHealth * MAX_SENSORS),
        ("stages", StageHealth * MAX_STAGES),
        ("last_error", ctypes.c_char * 128),
        ("detector", ctypes.c_uint32),
        ("recon", ctypes.c_uint8),
        ("recon_status", ctypes.c_uint8),
        ("recon_reason", ctypes.c_uint8),
        ("_reserved1", ctypes.c_uint8),
    ]

    @staticmethod
    def type_name() -> str:
        return "stairsense/v3/HealthMsg"


class ReconHeader(ctypes.Structure):
    """User header of a `recon` sample (msgs::ReconHeader); payload: width*height f32 z mm, NaN = invalid."""

    _fields_ = [
        ("version", ctypes.c_uint32),
        ("status", ctypes.c_uint8),
        ("reason", ctypes.c_uint8),
        ("_reserved0", ctypes.c_uint8 * 2),
        ("reason_flags", ctypes.c_uint32),
        ("valid_count", ctypes.c_uint32),
        ("seq", ctypes.c_uint64),
        ("polar_seq", ctypes.c_uint64),
        ("tof_seq", ctypes.c_uint64),
        ("capture_ns", ctypes.c_uint64),
        ("publish_ns", ctypes.c_uint64),
        ("stage_start_ns", ctypes.c_uint64 * RECON_STAGES),
        ("stage_end_ns", ctypes.c_uint64 * RECON_STAGES),
        ("image_width", ctypes.c_uint32),
        ("image_height", ctypes.c_uint32),
        ("roi_col0", ctypes.c_uint32),
        ("roi_row0", ctypes.c_uint32),
        ("width", ctypes.c_uint32),
        ("height", ctypes.c_uint32),
        ("fx", ctypes.c_double),
        ("fy", ctypes.c_double),
        ("cx", ctypes.c_double),
        ("cy", ctypes.c_double),
        ("distortion", ctypes.c_double * 5),
        ("valid_fraction", ctypes.c_float),
        ("stereo_coverage", ctypes.c_float),
        ("depth_min_mm", ctypes.c_float),
        ("depth_max_mm", ctypes.c_float),
        ("depth_mean_mm", ctypes.c_float),
        ("_reserved1", ctypes.c_uint32),
        ("stairs", StairsMsg),
    ]

    @staticmethod
    def type_name() -> str:
        return "stairsense/v3/ReconHeader"


MIRRORS = [PolarHeader, StairStep, StairsMsg, SensorHealth, StageHealth, HealthMsg, ReconHeader]


def layout() -> dict:
    """Sizes, alignments and field offsets of the mirrors (checked by tests/ipc_roundtrip.rs)."""
    return {
        t.type_name(): {
            "size": ctypes.sizeof(t),
            "align": ctypes.alignment(t),
            "offsets": {name: getattr(t, name).offset for name, _ in t._fields_},
        }
        for t in MIRRORS
    }


def monotonic_ns() -> int:
    return time.clock_gettime_ns(time.CLOCK_MONOTONIC)


def event_value(activation) -> int:
    ev = activation.id
    v = ev.as_value
    return v() if callable(v) else v


class Track:
    """Sequence bookkeeping of one service, like the Rust ServiceSummary."""

    def __init__(self):
        self.received = 0
        self.gaps = 0
        self.missed = 0
        self.restarts = 0
        self.last_seq = None

    def record(self, seq: int) -> int:
        self.received += 1
        missing = 0
        if self.last_seq is not None:
            if seq > self.last_seq + 1:
                missing = seq - self.last_seq - 1
                self.gaps += 1
                self.missed += missing
            elif seq <= self.last_seq:
                self.restarts += 1
        self.last_seq = seq
        return missing

    def summary(self) -> dict:
        return {"received": self.received, "gaps": self.gaps, "missed": self.missed,
                "restarts": self.restarts, "last_seq": self.last_seq}


def plane_means(data, plane: int, planes: int):
    if plane == 0 or planes < 3:
        return [0.0, 0.0, 0.0]
    if np is not None:
        arr = np.frombuffer(data, dtype=np.float32)
        return [float(arr[i * plane:(i + 1) * plane].mean(dtype=np.float64)) for i in range(3)]
    return [sum(data[i * plane:(i + 1) * plane]) / plane for i in range(3)]


def handle_polar(sample, track, args, out):
    h = sample.user_header().contents
    recv_ns = monotonic_ns()
    # The binding's payload().len() counts bytes for slices of f32: use the header.
    elements = sample.header.number_of_elements
    reported_len = sample.payload().len()
    data = (ctypes.c_float * elements).from_address(sample.payload_ptr)
    plane = h.width * h.height
    errors = []
    if h.version != MSG_VERSION:
        errors.append(f"version {h.version}")
    if elements != h.planes * plane:
        errors.append(f"{elements} elements for {h.planes}x{h.width}x{h.height}")
    if reported_len not in (elements, elements * 4):
        errors.append(f"payload().len() = {reported_len}")
    means = plane_means(data, plane, h.planes) if not errors else [0.0, 0.0, 0.0]
    missing = track.record(h.seq)
    line = {
        "service": "polar", "seq": h.seq, "capture_ns": h.capture_ns, "publish_ns": h.publish_ns,
        "receive_ns": recv_ns, "latency_us": (recv_ns - h.publish_ns) / 1e3, "gap": missing,
        "width": h.width, "height": h.height, "planes": h.planes, "elements": elements,
        "payload_len_reported": reported_len, "layout_deg": list(h.layout_deg), "stream": h.stream,
        "mean_intensity": means[0], "mean_dop": means[1], "mean_aop": means[2], "errors": errors,
    }
    if args.checksum:
        line["crc32"] = zlib.crc32(memoryview(data).cast("B"))
    emit(line, args, out)
    return not errors


def steps_json(m) -> list:
    """A StairsMsg's valid steps (the `stairs` samples' and a `recon` header's refined flight)."""
    return [
        {"riser_mm": s.riser_mm, "tread_mm": s.tread_mm,
         "edge_distance_horizontal_mm": s.edge_distance_horizontal_mm,
         "edge_distance_vertical_mm": s.edge_distance_vertical_mm,
         "edge_left_mm": list(s.edge_left_mm), "edge_right_mm": list(s.edge_right_mm), "flags": s.flags}
        for s in list(m.steps)[: min(m.step_count, MAX_STEPS)]
    ]


def handle_stairs(sample, track, args, out):
    m = sample.payload().contents
    recv_ns = monotonic_ns()
    errors = []
    if m.version != MSG_VERSION:
        errors.append(f"version {m.version}")
    if m.verdict not in VERDICTS:
        errors.append(f"verdict {m.verdict}")
    if m.step_count > MAX_STEPS:
        errors.append(f"step_count {m.step_count}")
    steps = steps_json(m)
    missing = track.record(m.seq)
    emit({
        "service": "stairs", "seq": m.seq, "capture_ns": m.capture_ns, "publish_ns": m.publish_ns,
        "receive_ns": recv_ns, "latency_us": (recv_ns - m.publish_ns) / 1e3, "gap": missing,
        "verdict": VERDICTS.get(m.verdict, "invalid"), "verdict_code": m.verdict,
        "verdict_confidence": m.verdict_confidence, "stable_frames": m.stable_frames,
        "step_count": m.step_count, "yaw_deg": m.yaw_deg, "width_mm": m.width_mm,
        "confidence": m.confidence, "flags": m.flags, "steps": steps, "errors": errors,
    }, args, out)
    return not errors


def handle_health(sample, track, args, out):
    m = sample.payload().contents
    recv_ns = monotonic_ns()
    errors = [] if m.version == MSG_VERSION else [f"version {m.version}"]
    sensors = [
        {"sensor": SENSOR_NAMES[i], "state": SENSOR_STATES.get(s.state, "invalid"), "fps": s.fps,
         "delivered": s.delivered, "dropped": s.dropped, "incomplete": s.incomplete}
        for i, s in enumerate(m.sensors) if s.present
    ]
    stages = [
        {"name": s.name.decode("utf-8", "replace"), "p50_us": s.p50_us, "p99_us": s.p99_us,
         "max_us": s.max_us, "frames": s.frames, "drops": s.drops}
        for s in list(m.stages)[: min(m.stage_count, MAX_STAGES)]
    ]
    missing = track.record(m.seq)
    emit({
        "service": "health", "seq": m.seq, "publish_ns": m.publish_ns, "receive_ns": recv_ns,
        "latency_us": (recv_ns - m.publish_ns) / 1e3, "gap": missing, "uptime_ns": m.uptime_ns,
        "sensors": sensors, "stages": stages, "last_error": m.last_error.decode("utf-8", "replace"),
        "detector": ["off", "on", "failed"][m.detector] if m.detector < 3 else "invalid",
        "recon": {
            "state": ["off", "on", "failed"][m.recon] if m.recon < 3 else "invalid",
            "status": RECON_STATUSES.get(m.recon_status, "invalid"),
            "reason": RECON_REASONS.get(m.recon_reason, "invalid"),
        },
        "errors": errors,
    }, args, out)
    return not errors


def finite_or_none(x: float):
    return x if math.isfinite(x) else None


def depth_stats(data):
    """(valid_count, min, max, mean) of the finite z > 0 values, like msgs::DepthStats."""
    if np is not None:
        arr = np.frombuffer(data, dtype=np.float32) if len(data) else np.zeros(0, dtype=np.float32)
        valid = arr[np.isfinite(arr) & (arr > 0)]
        if valid.size == 0:
            return 0, None, None, None
        return int(valid.size), float(valid.min()), float(valid.max()), float(valid.mean(dtype=np.float64))
    valid = [z for z in data if math.isfinite(z) and z > 0]
    if not valid:
        return 0, None, None, None
    return len(valid), min(valid), max(valid), sum(valid) / len(valid)


def handle_recon(sample, track, args, out):
    h = sample.user_header().contents
    recv_ns = monotonic_ns()
    # As for polar: size the payload from the sample header, not payload().len().
    elements = sample.header.number_of_elements
    data = (ctypes.c_float * elements).from_address(sample.payload_ptr) if elements else (ctypes.c_float * 0)()
    errors = []
    if h.version != MSG_VERSION:
        errors.append(f"version {h.version}")
    if elements != h.width * h.height:
        errors.append(f"{elements} elements for {h.width}x{h.height}")
    if h.status not in RECON_STATUSES:
        errors.append(f"status {h.status}")
    if h.reason not in RECON_REASONS:
        errors.append(f"reason {h.reason}")
    count, zmin, zmax, zmean = depth_stats(data) if not errors else (0, None, None, None)
    if not errors and count != h.valid_count:
        errors.append(f"valid_count {h.valid_count} but {count} valid elements")
    missing = track.record(h.seq)
    line = {
        "service": "recon", "seq": h.seq, "polar_seq": h.polar_seq,
        "tof_seq": None if h.tof_seq == RECON_SEQ_NONE else h.tof_seq,
        "capture_ns": h.capture_ns, "publish_ns": h.publish_ns, "receive_ns": recv_ns,
        "latency_us": (recv_ns - h.publish_ns) / 1e3, "gap": missing, "version": h.version,
        "status": RECON_STATUSES.get(h.status, "invalid"), "status_code": h.status,
        "reason": RECON_REASONS.get(h.reason, "invalid"), "reason_code": h.reason, "reason_flags": h.reason_flags,
        "image_width": h.image_width, "image_height": h.image_height,
        "roi_col0": h.roi_col0, "roi_row0": h.roi_row0, "width": h.width, "height": h.height,
        "fx": h.fx, "fy": h.fy, "cx": h.cx, "cy": h.cy, "distortion": list(h.distortion),
        "stage_start_ns": list(h.stage_start_ns), "stage_end_ns": list(h.stage_end_ns),
        "valid_count": h.valid_count, "valid_fraction": h.valid_fraction, "stereo_coverage": h.stereo_coverage,
        "depth_min_mm": finite_or_none(h.depth_min_mm), "depth_max_mm": finite_or_none(h.depth_max_mm),
        "depth_mean_mm": finite_or_none(h.depth_mean_mm), "elements": elements,
        "payload_valid_count": count, "payload_min_mm": zmin, "payload_max_mm": zmax, "payload_mean_mm": zmean,
        "stairs": {
            "seq": h.stairs.seq, "verdict": VERDICTS.get(h.stairs.verdict, "invalid"), "flags": h.stairs.flags,
            "refined": bool(h.stairs.flags & STAIRS_FLAG_REFINED_BY_POLARIZATION),
            "step_count": h.stairs.step_count, "steps": steps_json(h.stairs),
        },
        "errors": errors,
    }
    if args.checksum:
        line["crc32"] = zlib.crc32(memoryview(data).cast("B")) if elements else 0
    emit(line, args, out)
    return not errors


def emit(line: dict, args, out):
    if args.json:
        out.write(json.dumps(line) + "\n")
    else:
        svc = line.get("service", "event")
        extra = ""
        if svc == "polar":
            extra = f"{line['width']}x{line['height']} mean DoP {line['mean_dop']:.4f}"
        elif svc == "stairs":
            extra = f"{line['verdict']} steps {line['step_count']}"
        elif svc == "health":
            extra = " ".join(f"{s['sensor']}={s['state']}" for s in line["sensors"])
        elif svc == "recon":
            depth = (f"{line['depth_min_mm']:.0f}..{line['depth_max_mm']:.0f} mm"
                     if line["valid_count"] else "none")
            extra = (f"polar_seq {line['polar_seq']} {line['status']}/{line['reason']} "
                     f"roi {line['roi_col0']},{line['roi_row0']} {line['width']}x{line['height']} "
                     f"valid {100 * line['valid_fraction']:.1f}% depth {depth}")
        else:
            extra = line.get("event", "")
        gap = f" GAP {line['gap']}" if line.get("gap") else ""
        errs = f" ERRORS {line['errors']}" if line.get("errors") else ""
        seq = f"seq {line['seq']:>6} " if "seq" in line else ""
        lat = f" latency {line['latency_us']:.1f} us" if "latency_us" in line else ""
        out.write(f"{svc:<6} {seq}{extra}{lat}{gap}{errs}\n")
    out.flush()


def open_services(node, args, deadline):
    """Opens the events service and the wanted services; retries until they exist."""
    wanted = {"polar", "stairs", "health", "recon"} if args.service == "all" else {args.service}
    last_error = None
    while True:
        try:
            events = node.service_builder(iox2.ServiceName.new(args.prefix + SERVICE_EVENTS)).event().open()
            subs = {}
            if "polar" in wanted:
                svc = (node.service_builder(iox2.ServiceName.new(args.prefix + SERVICE_POLAR))
                       .publish_subscribe(iox2.Slice[ctypes.c_float])
                       .user_header(PolarHeader)
                       .open())
                subs["polar"] = (svc, svc.subscriber_builder().create())
            if "stairs" in wanted:
                svc = (node.service_builder(iox2.ServiceName.new(args.prefix + SERVICE_STAIRS))
                       .publish_subscribe(StairsMsg)
                       .open())
                subs["stairs"] = (svc, svc.subscriber_builder().create())
            if "health" in wanted:
                svc = (node.service_builder(iox2.ServiceName.new(args.prefix + SERVICE_HEALTH))
                       .publish_subscribe(HealthMsg)
                       .open())
                subs["health"] = (svc, svc.subscriber_builder().create())
            if "recon" in wanted:
                svc = (node.service_builder(iox2.ServiceName.new(args.prefix + SERVICE_RECON))
                       .publish_subscribe(iox2.Slice[ctypes.c_float])
                       .user_header(ReconHeader)
                       .open())
                subs["recon"] = (svc, svc.subscriber_builder().create())
            listener = events.listener_builder().create()
            return events, listener, subs
        except Exception as e:  # noqa: BLE001 - the binding raises one class per failure
            last_error = e
        if deadline is not None and time.monotonic() >= deadline:
            raise TimeoutError(f"services under {args.prefix!r} did not appear: {last_error!r}")
        try:
            node.wait(iox2.Duration.from_millis(50))
        except iox2.NodeWaitFailure:
            return None


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--prefix", default="stairsense/", help="service prefix (default stairsense/)")
    ap.add_argument("--service", default="all", choices=["polar", "stairs", "health", "recon", "all"])
    ap.add_argument("--count", type=int, default=None, help="stop after this many samples")
    ap.add_argument("--json", action="store_true", help="JSON lines")
    ap.add_argument("--timeout", type=float, default=5.0, help="seconds without data before stopping (0 = forever)")
    ap.add_argument("--checksum", action="store_true", help="CRC-32 of each polar and recon payload")
    ap.add_argument("--layout", action="store_true", help="print the ctypes mirrors' layout as JSON and exit")
    args = ap.parse_args()

    if args.layout:
        print(json.dumps(layout()))
        return 0

    iox2.set_log_level_from_env_or(iox2.LogLevel.Error)
    out = sys.stdout
    node = (iox2.NodeBuilder.new()
            .signal_handling_mode(iox2.SignalHandlingMode.HandleTerminationRequests)
            .create(iox2.ServiceType.Ipc))
    timeout = args.timeout if args.timeout > 0 else None
    try:
        opened = open_services(node, args, None if timeout is None else time.monotonic() + timeout)
    except TimeoutError as e:
        print(f"listen.py: {e}", file=sys.stderr)
        return 3
    if opened is None:
        return 0
    _events, listener, subs = opened
    waitset = (iox2.WaitSetBuilder.new()
               .signal_handling_mode(iox2.SignalHandlingMode.HandleTerminationRequests)
               .create(iox2.ServiceType.Ipc))
    guard = waitset.attach_notification(listener)
    handlers = {"polar": handle_polar, "stairs": handle_stairs, "health": handle_health, "recon": handle_recon}
    tracks = {name: Track() for name in subs}
    received = 0
    invalid = 0
    stop = "timeout"
    last_data = time.monotonic()

    def drain():
        nonlocal received, invalid, last_data
        progress = True
        while progress and (args.count is None or received < args.count):
            progress = False
            for name, (_svc, sub) in subs.items():
                if args.count is not None and received >= args.count:
                    break
                sample = sub.receive()
                if sample is None:
                    continue
                try:
                    if not handlers[name](sample, tracks[name], args, out):
                        invalid += 1
                finally:
                    sample.delete()  # give the shared-memory sample back before the next receive
                received += 1
                progress = True
                last_data = time.monotonic()

    while True:
        drain()
        if args.count is not None and received >= args.count:
            stop = "count"
            break
        # Wait in slices of at most WAIT_SLICE_S and drain after each: a
        # wake-up can be missed (iceoryx2 does not retry a notifier's failed
        # connection to a new listener), and samples must not sit unread.
        if timeout is None:
            wait = iox2.Duration.from_secs_f64(WAIT_SLICE_S)
        else:
            remaining = timeout - (time.monotonic() - last_data)
            if remaining <= 0:
                stop = "timeout"
                break
            wait = iox2.Duration.from_secs_f64(min(remaining, WAIT_SLICE_S))
        notifications, result = waitset.wait_and_process_with_timeout(wait)
        for attachment in notifications:
            if attachment.has_event_from(guard):
                for activation in listener.try_wait():
                    value = event_value(activation)
                    if value == EVENT_PUBLISHER_DEAD:
                        emit({"event": "publisher_dead", "receive_ns": monotonic_ns()}, args, out)
                    elif value == EVENT_PUBLISHER_GONE:
                        emit({"event": "publisher_gone", "receive_ns": monotonic_ns()}, args, out)
        if result in (iox2.WaitSetRunResult.TerminationRequest, iox2.WaitSetRunResult.Interrupt):
            drain()
            stop = "signal"
            break

    summary = {"stop": stop, "received": received, "invalid": invalid,
               **{name: t.summary() for name, t in tracks.items()}}
    if args.json:
        out.write(json.dumps({"summary": summary}) + "\n")
    else:
        out.write(f"summary: {summary}\n")
    out.flush()
    if invalid:
        return 1
    if args.count is not None and received < args.count:
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
