/*
 * stairsense_msgs.h — C/C++ mirror of the `stairsense-msgs` Rust crate
 * (msgs/src/lib.rs), message layout version 3 (STAIRSENSE_MSG_VERSION).
 *
 * Every struct has the exact layout of its `#[repr(C)]` Rust twin: fixed-width
 * types, natural alignment, and no implicit padding (padding is spelled out as
 * `_reserved*` fields, always zero). The size and offset checks at the end of
 * this file are compiled by C11/C++11 compilers, and the Rust test
 * msgs/tests/layout.rs parses the very same STAIRSENSE_CHECK_* lines and
 * compares them with `size_of`/`offset_of!` on the Rust side: the numbers
 * below are the contract.
 *
 * iceoryx2 identifies a payload type by name, size and alignment. Use the
 * STAIRSENSE_TYPE_NAME_* strings: in C++ the wrapper structs at the end carry
 * them as IOX2_TYPE_NAME; in C pass them to the type-detail setters.
 * The `polar` payload is a slice of `float` (iceoryx2 type name "f32") with a
 * stairsense_polar_header_t user header; the `recon` payload is a slice of
 * `float` (z in mm, NaN = invalid) with a stairsense_recon_header_t user header.
 *
 * All *_ns timestamps are CLOCK_MONOTONIC nanoseconds of the daemon's host.
 */
#ifndef STAIRSENSE_MSGS_H
#define STAIRSENSE_MSGS_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

#define STAIRSENSE_MSG_VERSION 3u

/* Services, relative to the prefix (default "stairsense/"). */
#define STAIRSENSE_DEFAULT_PREFIX "stairsense/"
#define STAIRSENSE_SERVICE_POLAR "polar"
#define STAIRSENSE_SERVICE_STAIRS "stairs"
#define STAIRSENSE_SERVICE_HEALTH "health"
#define STAIRSENSE_SERVICE_RECON "recon"
#define STAIRSENSE_SERVICE_EVENTS "events"

/* Event ids notified on the "events" service. */
#define STAIRSENSE_EVENT_POLAR 1u
#define STAIRSENSE_EVENT_STAIRS 2u
#define STAIRSENSE_EVENT_HEALTH 3u
#define STAIRSENSE_EVENT_RECON 4u
#define STAIRSENSE_EVENT_PUBLISHER_GONE 14u
#define STAIRSENSE_EVENT_PUBLISHER_DEAD 15u
#define STAIRSENSE_EVENT_ID_MAX 15u

/* iceoryx2 type names. */
#define STAIRSENSE_TYPE_NAME_POLAR_HEADER "stairsense/v3/PolarHeader"
#define STAIRSENSE_TYPE_NAME_STAIRS_MSG "stairsense/v3/StairsMsg"
#define STAIRSENSE_TYPE_NAME_HEALTH_MSG "stairsense/v3/HealthMsg"
#define STAIRSENSE_TYPE_NAME_RECON_HEADER "stairsense/v3/ReconHeader"
#define STAIRSENSE_TYPE_NAME_POLAR_ELEMENT "f32"
#define STAIRSENSE_TYPE_NAME_RECON_ELEMENT "f32"

/* ------------------------------------------------------------ polar */

#define STAIRSENSE_PLANE_INTENSITY 0u
#define STAIRSENSE_PLANE_DOP 1u
#define STAIRSENSE_PLANE_AOP 2u
#define STAIRSENSE_POLAR_PLANES 3u

#define STAIRSENSE_STAGE_ACQUISITION 0
#define STAIRSENSE_STAGE_PAIRING 1
#define STAIRSENSE_STAGE_POLAR 2
#define STAIRSENSE_STAGE_PUBLISH 3
#define STAIRSENSE_POLAR_STAGES 4

/* User header of a `polar` sample; the payload is planes*width*height floats. */
typedef struct stairsense_polar_header {
    uint32_t version;        /* STAIRSENSE_MSG_VERSION */
    uint32_t planes;         /* number of f32 planes: intensity, DoP, AoP */
    uint64_t seq;            /* +1 per sample */
    uint64_t capture_ns;     /* host receive time of the source frame */
    uint64_t publish_ns;     /* just before send */
    uint32_t width;          /* pixels per plane row */
    uint32_t height;         /* rows per plane */
    uint16_t layout_deg[4];  /* mosaic angles (0,0),(0,1),(1,0),(1,1), degrees */
    uint32_t stream;         /* 0 = pol_left, 1 = pol_right */
    uint32_t _reserved0;
    uint64_t stage_start_ns[STAIRSENSE_POLAR_STAGES]; /* by STAIRSENSE_STAGE_* */
    uint64_t stage_end_ns[STAIRSENSE_POLAR_STAGES];
} stairsense_polar_header_t;

/* ------------------------------------------------------------ stairs */

#define STAIRSENSE_VERDICT_UNKNOWN 0u
#define STAIRSENSE_VERDICT_NONE 1u
#define STAIRSENSE_VERDICT_UPSTAIRS 2u
#define STAIRSENSE_VERDICT_DOWNSTAIRS 3u

#define STAIRSENSE_STAIRS_FLAG_GEOMETRY_VALID (1u << 0)
#define STAIRSENSE_STAIRS_FLAG_FROM_DEPTH (1u << 1)
#define STAIRSENSE_STAIRS_FLAG_FROM_POLARIZATION (1u << 2)
#define STAIRSENSE_STAIRS_FLAG_REFINED_BY_POLARIZATION (1u << 3)
#define STAIRSENSE_STAIRS_FLAG_TRUNCATED (1u << 4)

#define STAIRSENSE_MAX_STEPS 16

#define STAIRSENSE_STEP_FLAG_EDGE_SEEN (1u << 0)
#define STAIRSENSE_STEP_FLAG_TREAD_MEASURED (1u << 1)
#define STAIRSENSE_STEP_FLAG_RISER_MEASURED (1u << 2)
#define STAIRSENSE_STEP_FLAG_FOOT_VALID (1u << 3)
#define STAIRSENSE_STEP_FLAG_HEIGHT_REFINED (1u << 4)
#define STAIRSENSE_STEP_FLAG_NOSING_REFINED (1u << 5)
#define STAIRSENSE_STEP_FLAG_RISER_REFINED (1u << 6)

#define STAIRSENSE_DETECTOR_OFF 0u
#define STAIRSENSE_DETECTOR_ON 1u
#define STAIRSENSE_DETECTOR_FAILED 2u

#define STAIRSENSE_RECON_STATE_OFF 0u
#define STAIRSENSE_RECON_STATE_ON 1u
#define STAIRSENSE_RECON_STATE_FAILED 2u

#define STAIRSENSE_REASON_NONE 0
#define STAIRSENSE_REASON_NO_DEPTH 1
#define STAIRSENSE_REASON_NO_SURFACES 2
#define STAIRSENSE_REASON_NO_FLOOR 3
#define STAIRSENSE_REASON_FLOOR_OUT_OF_VIEW 4
#define STAIRSENSE_REASON_SINGLE_LEVEL 5
#define STAIRSENSE_REASON_NO_EDGES 6
#define STAIRSENSE_REASON_IMPLAUSIBLE_STEPS 7
#define STAIRSENSE_REASON_NO_TOF 8

/* Points in the left polarization camera's optical frame (x right, y down, z forward), mm. */
typedef struct stairsense_stair_step {
    float riser_mm;
    float tread_mm;
    float edge_distance_horizontal_mm;
    float edge_distance_vertical_mm;
    float edge_left_mm[3];
    float edge_right_mm[3];
    float foot_horizontal_mm; /* valid with STAIRSENSE_STEP_FLAG_FOOT_VALID */
    float foot_vertical_mm;
    uint32_t flags;          /* STAIRSENSE_STEP_FLAG_* */
} stairsense_stair_step_t;

typedef struct stairsense_stairs_msg {
    uint32_t version;
    uint8_t verdict;         /* STAIRSENSE_VERDICT_* */
    uint8_t step_count;      /* valid entries in steps */
    uint8_t reason;          /* STAIRSENSE_REASON_*: why this frame's verdict is none */
    uint8_t raw_verdict;     /* this frame's verdict before the stability filter */
    uint64_t seq;
    uint64_t capture_ns;
    uint64_t publish_ns;
    float verdict_confidence; /* 0..1 */
    uint32_t stable_frames;
    float yaw_deg;
    float width_mm;
    float confidence;        /* geometry, 0..1 */
    uint32_t flags;          /* STAIRSENSE_STAIRS_FLAG_* */
    stairsense_stair_step_t steps[STAIRSENSE_MAX_STEPS];
} stairsense_stairs_msg_t;

/* ------------------------------------------------------------ health */

#define STAIRSENSE_SENSOR_POL_LEFT 0
#define STAIRSENSE_SENSOR_POL_RIGHT 1
#define STAIRSENSE_SENSOR_TOF_DEPTH 2
#define STAIRSENSE_SENSOR_TOF_IR 3
#define STAIRSENSE_MAX_SENSORS 4

#define STAIRSENSE_SENSOR_IDLE 0u
#define STAIRSENSE_SENSOR_STREAMING 1u
#define STAIRSENSE_SENSOR_STALLED 2u
#define STAIRSENSE_SENSOR_DISCONNECTED 3u
#define STAIRSENSE_SENSOR_RECONNECTING 4u
#define STAIRSENSE_SENSOR_ENDED 5u

#define STAIRSENSE_MAX_STAGES 8
#define STAIRSENSE_STAGE_NAME_LEN 16
#define STAIRSENSE_LAST_ERROR_LEN 128

typedef struct stairsense_sensor_health {
    uint8_t present;
    uint8_t state;           /* STAIRSENSE_SENSOR_* */
    uint8_t _reserved0[2];
    float fps;
    uint64_t delivered;
    uint64_t dropped;
    uint64_t incomplete;
    uint64_t timeouts;
    uint64_t reconnects;
} stairsense_sensor_health_t;

typedef struct stairsense_stage_health {
    char name[STAIRSENSE_STAGE_NAME_LEN]; /* UTF-8, NUL-padded, not always terminated */
    float p50_us;
    float p99_us;
    float max_us;
    uint32_t _reserved0;
    uint64_t frames;
    uint64_t drops;
} stairsense_stage_health_t;

typedef struct stairsense_health_msg {
    uint32_t version;
    uint32_t stage_count;
    uint64_t seq;
    uint64_t uptime_ns;
    uint64_t publish_ns;
    uint64_t last_error_ns;  /* 0 = no error yet */
    stairsense_sensor_health_t sensors[STAIRSENSE_MAX_SENSORS];
    stairsense_stage_health_t stages[STAIRSENSE_MAX_STAGES];
    char last_error[STAIRSENSE_LAST_ERROR_LEN]; /* UTF-8, NUL-padded */
    uint32_t detector;       /* STAIRSENSE_DETECTOR_*: off means depth-only */
    uint8_t recon;           /* STAIRSENSE_RECON_STATE_* */
    uint8_t recon_status;    /* latest reconstruction: STAIRSENSE_RECON_STATUS_* */
    uint8_t recon_reason;    /* and its STAIRSENSE_RECON_REASON_* */
    uint8_t _reserved1;
} stairsense_health_msg_t;

/* ------------------------------------------------------------ recon */

#define STAIRSENSE_RECON_STATUS_NONE 0u
#define STAIRSENSE_RECON_STATUS_OK 1u
#define STAIRSENSE_RECON_STATUS_DEGRADED 2u

#define STAIRSENSE_RECON_REASON_NONE 0u
#define STAIRSENSE_RECON_REASON_NO_RIGHT_CAMERA 1u
#define STAIRSENSE_RECON_REASON_NO_STEREO 2u
#define STAIRSENSE_RECON_REASON_LOW_DOP 3u
#define STAIRSENSE_RECON_REASON_NO_TOF 4u
#define STAIRSENSE_RECON_REASON_NO_REFERENCE 5u
#define STAIRSENSE_RECON_REASON_MAX 5u

/* tof_seq when no TOF frame was used. */
#define STAIRSENSE_RECON_SEQ_NONE UINT64_MAX

#define STAIRSENSE_RECON_STAGE_STEREO 0
#define STAIRSENSE_RECON_STAGE_RECONSTRUCTION 1
#define STAIRSENSE_RECON_STAGE_PUBLISH 2
#define STAIRSENSE_RECON_STAGES 3

/* User header of a `recon` sample; the payload is width*height floats, z in mm
 * along the left polarization camera's optical axis, row-major, NaN = invalid.
 * Element r*width+c is angle-image pixel (u, v) = (roi_col0+c, roi_row0+r);
 * back-project with ((u-cx)/fx, (v-cy)/fy), undistorted with `distortion`
 * (k1 k2 p1 p2 k3, OpenCV order; all 0 = none), times z. */
typedef struct stairsense_recon_header {
    uint32_t version;        /* STAIRSENSE_MSG_VERSION */
    uint8_t status;          /* STAIRSENSE_RECON_STATUS_* */
    uint8_t reason;          /* STAIRSENSE_RECON_REASON_*: main reason when degraded/none */
    uint8_t _reserved0[2];
    uint32_t reason_flags;   /* every reason that applies: bits 1u << STAIRSENSE_RECON_REASON_* */
    uint32_t valid_count;    /* payload elements with a depth (finite, > 0) */
    uint64_t seq;            /* +1 per recon sample */
    uint64_t polar_seq;      /* seq of the polar frame it was built from */
    uint64_t tof_seq;        /* TOF frame used, STAIRSENSE_RECON_SEQ_NONE without one */
    uint64_t capture_ns;     /* host receive time of that polar frame */
    uint64_t publish_ns;     /* just before send */
    uint64_t stage_start_ns[STAIRSENSE_RECON_STAGES]; /* by STAIRSENSE_RECON_STAGE_*, 0 = not run */
    uint64_t stage_end_ns[STAIRSENSE_RECON_STAGES];
    uint32_t image_width;    /* the full angle image the ROI refers to */
    uint32_t image_height;
    uint32_t roi_col0;       /* ROI in angle-image pixels */
    uint32_t roi_row0;
    uint32_t width;          /* = depth map width */
    uint32_t height;         /* = depth map height */
    double fx;               /* left angle image camera model, pixels */
    double fy;
    double cx;
    double cy;
    double distortion[5];    /* k1 k2 p1 p2 k3 */
    float valid_fraction;    /* valid_count / (width*height) */
    float stereo_coverage;   /* fraction of the ROI with a stereo depth */
    float depth_min_mm;      /* of the valid elements; NaN when none */
    float depth_max_mm;
    float depth_mean_mm;
    uint32_t _reserved1;
    /* the depth stage's result for tof_seq, its steps refined on this surface
       (STAIRS_FLAG_REFINED_BY_POLARIZATION, STEP_FLAG_*_REFINED); capture_ns
       is this sample's */
    stairsense_stairs_msg_t stairs;
} stairsense_recon_header_t;

/* ------------------------------------------------------------ layout contract */

#ifdef __cplusplus
#define STAIRSENSE_STATIC_ASSERT(c, m) static_assert(c, m)
#define STAIRSENSE_ALIGNOF(T) alignof(T)
#else
#define STAIRSENSE_STATIC_ASSERT(c, m) _Static_assert(c, m)
#define STAIRSENSE_ALIGNOF(T) _Alignof(T)
#endif
#define STAIRSENSE_CHECK_SIZE(T, size, align)                              \
    STAIRSENSE_STATIC_ASSERT(sizeof(T) == (size), #T " size");           \
    STAIRSENSE_STATIC_ASSERT(STAIRSENSE_ALIGNOF(T) == (align), #T " alignment")
#define STAIRSENSE_CHECK_OFFSET(T, field, off) \
    STAIRSENSE_STATIC_ASSERT(offsetof(T, field) == (off), #T "." #field " offset")

STAIRSENSE_CHECK_SIZE(stairsense_polar_header_t, 120, 8);
STAIRSENSE_CHECK_OFFSET(stairsense_polar_header_t, version, 0);
STAIRSENSE_CHECK_OFFSET(stairsense_polar_header_t, planes, 4);
STAIRSENSE_CHECK_OFFSET(stairsense_polar_header_t, seq, 8);
STAIRSENSE_CHECK_OFFSET(stairsense_polar_header_t, capture_ns, 16);
STAIRSENSE_CHECK_OFFSET(stairsense_polar_header_t, publish_ns, 24);
STAIRSENSE_CHECK_OFFSET(stairsense_polar_header_t, width, 32);
STAIRSENSE_CHECK_OFFSET(stairsense_polar_header_t, height, 36);
STAIRSENSE_CHECK_OFFSET(stairsense_polar_header_t, layout_deg, 40);
STAIRSENSE_CHECK_OFFSET(stairsense_polar_header_t, stream, 48);
STAIRSENSE_CHECK_OFFSET(stairsense_polar_header_t, _reserved0, 52);
STAIRSENSE_CHECK_OFFSET(stairsense_polar_header_t, stage_start_ns, 56);
STAIRSENSE_CHECK_OFFSET(stairsense_polar_header_t, stage_end_ns, 88);

STAIRSENSE_CHECK_SIZE(stairsense_stair_step_t, 52, 4);
STAIRSENSE_CHECK_OFFSET(stairsense_stair_step_t, riser_mm, 0);
STAIRSENSE_CHECK_OFFSET(stairsense_stair_step_t, tread_mm, 4);
STAIRSENSE_CHECK_OFFSET(stairsense_stair_step_t, edge_distance_horizontal_mm, 8);
STAIRSENSE_CHECK_OFFSET(stairsense_stair_step_t, edge_distance_vertical_mm, 12);
STAIRSENSE_CHECK_OFFSET(stairsense_stair_step_t, edge_left_mm, 16);
STAIRSENSE_CHECK_OFFSET(stairsense_stair_step_t, edge_right_mm, 28);
STAIRSENSE_CHECK_OFFSET(stairsense_stair_step_t, foot_horizontal_mm, 40);
STAIRSENSE_CHECK_OFFSET(stairsense_stair_step_t, foot_vertical_mm, 44);
STAIRSENSE_CHECK_OFFSET(stairsense_stair_step_t, flags, 48);

STAIRSENSE_CHECK_SIZE(stairsense_stairs_msg_t, 888, 8);
STAIRSENSE_CHECK_OFFSET(stairsense_stairs_msg_t, version, 0);
STAIRSENSE_CHECK_OFFSET(stairsense_stairs_msg_t, verdict, 4);
STAIRSENSE_CHECK_OFFSET(stairsense_stairs_msg_t, step_count, 5);
STAIRSENSE_CHECK_OFFSET(stairsense_stairs_msg_t, reason, 6);
STAIRSENSE_CHECK_OFFSET(stairsense_stairs_msg_t, raw_verdict, 7);
STAIRSENSE_CHECK_OFFSET(stairsense_stairs_msg_t, seq, 8);
STAIRSENSE_CHECK_OFFSET(stairsense_stairs_msg_t, capture_ns, 16);
STAIRSENSE_CHECK_OFFSET(stairsense_stairs_msg_t, publish_ns, 24);
STAIRSENSE_CHECK_OFFSET(stairsense_stairs_msg_t, verdict_confidence, 32);
STAIRSENSE_CHECK_OFFSET(stairsense_stairs_msg_t, stable_frames, 36);
STAIRSENSE_CHECK_OFFSET(stairsense_stairs_msg_t, yaw_deg, 40);
STAIRSENSE_CHECK_OFFSET(stairsense_stairs_msg_t, width_mm, 44);
STAIRSENSE_CHECK_OFFSET(stairsense_stairs_msg_t, confidence, 48);
STAIRSENSE_CHECK_OFFSET(stairsense_stairs_msg_t, flags, 52);
STAIRSENSE_CHECK_OFFSET(stairsense_stairs_msg_t, steps, 56);

STAIRSENSE_CHECK_SIZE(stairsense_sensor_health_t, 48, 8);
STAIRSENSE_CHECK_OFFSET(stairsense_sensor_health_t, present, 0);
STAIRSENSE_CHECK_OFFSET(stairsense_sensor_health_t, state, 1);
STAIRSENSE_CHECK_OFFSET(stairsense_sensor_health_t, _reserved0, 2);
STAIRSENSE_CHECK_OFFSET(stairsense_sensor_health_t, fps, 4);
STAIRSENSE_CHECK_OFFSET(stairsense_sensor_health_t, delivered, 8);
STAIRSENSE_CHECK_OFFSET(stairsense_sensor_health_t, dropped, 16);
STAIRSENSE_CHECK_OFFSET(stairsense_sensor_health_t, incomplete, 24);
STAIRSENSE_CHECK_OFFSET(stairsense_sensor_health_t, timeouts, 32);
STAIRSENSE_CHECK_OFFSET(stairsense_sensor_health_t, reconnects, 40);

STAIRSENSE_CHECK_SIZE(stairsense_stage_health_t, 48, 8);
STAIRSENSE_CHECK_OFFSET(stairsense_stage_health_t, name, 0);
STAIRSENSE_CHECK_OFFSET(stairsense_stage_health_t, p50_us, 16);
STAIRSENSE_CHECK_OFFSET(stairsense_stage_health_t, p99_us, 20);
STAIRSENSE_CHECK_OFFSET(stairsense_stage_health_t, max_us, 24);
STAIRSENSE_CHECK_OFFSET(stairsense_stage_health_t, _reserved0, 28);
STAIRSENSE_CHECK_OFFSET(stairsense_stage_health_t, frames, 32);
STAIRSENSE_CHECK_OFFSET(stairsense_stage_health_t, drops, 40);

STAIRSENSE_CHECK_SIZE(stairsense_health_msg_t, 752, 8);
STAIRSENSE_CHECK_OFFSET(stairsense_health_msg_t, version, 0);
STAIRSENSE_CHECK_OFFSET(stairsense_health_msg_t, stage_count, 4);
STAIRSENSE_CHECK_OFFSET(stairsense_health_msg_t, seq, 8);
STAIRSENSE_CHECK_OFFSET(stairsense_health_msg_t, uptime_ns, 16);
STAIRSENSE_CHECK_OFFSET(stairsense_health_msg_t, publish_ns, 24);
STAIRSENSE_CHECK_OFFSET(stairsense_health_msg_t, last_error_ns, 32);
STAIRSENSE_CHECK_OFFSET(stairsense_health_msg_t, sensors, 40);
STAIRSENSE_CHECK_OFFSET(stairsense_health_msg_t, stages, 232);
STAIRSENSE_CHECK_OFFSET(stairsense_health_msg_t, last_error, 616);
STAIRSENSE_CHECK_OFFSET(stairsense_health_msg_t, detector, 744);
STAIRSENSE_CHECK_OFFSET(stairsense_health_msg_t, recon, 748);
STAIRSENSE_CHECK_OFFSET(stairsense_health_msg_t, recon_status, 749);
STAIRSENSE_CHECK_OFFSET(stairsense_health_msg_t, recon_reason, 750);
STAIRSENSE_CHECK_OFFSET(stairsense_health_msg_t, _reserved1, 751);

STAIRSENSE_CHECK_SIZE(stairsense_recon_header_t, 1112, 8);
STAIRSENSE_CHECK_OFFSET(stairsense_recon_header_t, version, 0);
STAIRSENSE_CHECK_OFFSET(stairsense_recon_header_t, status, 4);
STAIRSENSE_CHECK_OFFSET(stairsense_recon_header_t, reason, 5);
STAIRSENSE_CHECK_OFFSET(stairsense_recon_header_t, _reserved0, 6);
STAIRSENSE_CHECK_OFFSET(stairsense_recon_header_t, reason_flags, 8);
STAIRSENSE_CHECK_OFFSET(stairsense_recon_header_t, valid_count, 12);
STAIRSENSE_CHECK_OFFSET(stairsense_recon_header_t, seq, 16);
STAIRSENSE_CHECK_OFFSET(stairsense_recon_header_t, polar_seq, 24);
STAIRSENSE_CHECK_OFFSET(stairsense_recon_header_t, tof_seq, 32);
STAIRSENSE_CHECK_OFFSET(stairsense_recon_header_t, capture_ns, 40);
STAIRSENSE_CHECK_OFFSET(stairsense_recon_header_t, publish_ns, 48);
STAIRSENSE_CHECK_OFFSET(stairsense_recon_header_t, stage_start_ns, 56);
STAIRSENSE_CHECK_OFFSET(stairsense_recon_header_t, stage_end_ns, 80);
STAIRSENSE_CHECK_OFFSET(stairsense_recon_header_t, image_width, 104);
STAIRSENSE_CHECK_OFFSET(stairsense_recon_header_t, image_height, 108);
STAIRSENSE_CHECK_OFFSET(stairsense_recon_header_t, roi_col0, 112);
STAIRSENSE_CHECK_OFFSET(stairsense_recon_header_t, roi_row0, 116);
STAIRSENSE_CHECK_OFFSET(stairsense_recon_header_t, width, 120);
STAIRSENSE_CHECK_OFFSET(stairsense_recon_header_t, height, 124);
STAIRSENSE_CHECK_OFFSET(stairsense_recon_header_t, fx, 128);
STAIRSENSE_CHECK_OFFSET(stairsense_recon_header_t, fy, 136);
STAIRSENSE_CHECK_OFFSET(stairsense_recon_header_t, cx, 144);
STAIRSENSE_CHECK_OFFSET(stairsense_recon_header_t, cy, 152);
STAIRSENSE_CHECK_OFFSET(stairsense_recon_header_t, distortion, 160);
STAIRSENSE_CHECK_OFFSET(stairsense_recon_header_t, valid_fraction, 200);
STAIRSENSE_CHECK_OFFSET(stairsense_recon_header_t, stereo_coverage, 204);
STAIRSENSE_CHECK_OFFSET(stairsense_recon_header_t, depth_min_mm, 208);
STAIRSENSE_CHECK_OFFSET(stairsense_recon_header_t, depth_max_mm, 212);
STAIRSENSE_CHECK_OFFSET(stairsense_recon_header_t, depth_mean_mm, 216);
STAIRSENSE_CHECK_OFFSET(stairsense_recon_header_t, _reserved1, 220);
STAIRSENSE_CHECK_OFFSET(stairsense_recon_header_t, stairs, 224);

#ifdef __cplusplus
} /* extern "C" */

/* C++ (iceoryx2-cxx): payload types carrying the iceoryx2 type name. Deriving
 * without adding members keeps the layout (standard-layout types). */
namespace stairsense {
struct PolarHeader : stairsense_polar_header_t {
    static constexpr const char* IOX2_TYPE_NAME = STAIRSENSE_TYPE_NAME_POLAR_HEADER;
};
struct StairsMsg : stairsense_stairs_msg_t {
    static constexpr const char* IOX2_TYPE_NAME = STAIRSENSE_TYPE_NAME_STAIRS_MSG;
};
struct HealthMsg : stairsense_health_msg_t {
    static constexpr const char* IOX2_TYPE_NAME = STAIRSENSE_TYPE_NAME_HEALTH_MSG;
};
struct ReconHeader : stairsense_recon_header_t {
    static constexpr const char* IOX2_TYPE_NAME = STAIRSENSE_TYPE_NAME_RECON_HEADER;
};
static_assert(sizeof(PolarHeader) == 120, "PolarHeader");
static_assert(sizeof(StairsMsg) == 888, "StairsMsg");
static_assert(sizeof(HealthMsg) == 752, "HealthMsg");
static_assert(sizeof(ReconHeader) == 224, "ReconHeader");
} /* namespace stairsense */
#endif

#endif /* STAIRSENSE_MSGS_H */
