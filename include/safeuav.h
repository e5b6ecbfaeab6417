/* safeuav — C interface to the SafeUAV inference engine (depth / HVO segmentation of aerial frames).
 *
 * Link against the static library (libsafeuav.a, plus -lm -ldl -lpthread on Linux) or the shared
 * one (libsafeuav.so / .dylib / .dll), both built by `cargo build --release`.
 *
 * Every call returns a status; on failure suav_last_error() says what was expected and what was
 * found. No call panics or aborts: an internal failure is SUAV_ERR_INTERNAL; memory the engine
 * would need beyond what is available (or SAFEUAV_MEMORY_LIMIT, in bytes or with a K/M/G suffix)
 * is SUAV_ERR_TOO_LARGE, refused before anything is allocated.
 *
 * Numerical faults: a NaN or infinity in the input, computed inside the net (e.g. beyond f16's
 * range) or in its output is SUAV_ERR_NON_FINITE. A run that fails for any reason but an invalid
 * argument leaves its output poisoned: every float NaN, every class 255 (unknown). A class map
 * never says H (0, safe to land) where the engine does not know.
 *
 * Handles: a pointer that is not a live engine (never created, or destroyed) is
 * SUAV_ERR_INVALID_ARGUMENT; suav_engine_destroy on it is a no-op, so destroying twice is
 * harmless. Using an engine after destroying it is still a bug: its address may be reused.
 *
 * Threading: an engine must not be used from two threads at once (calls on one engine are not
 * synchronised); different engines may be used from different threads. suav_last_error() is per
 * thread and valid until the next call on that thread.
 *
 * Lengths are element counts. Buffers are owned by the caller; the engine allocates everything it
 * needs when it is created, so a run allocates no engine memory.
 */
#ifndef SAFEUAV_H
#define SAFEUAV_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

typedef struct suav_engine suav_engine;

typedef enum suav_status {
    SUAV_OK = 0,
    SUAV_ERR_INVALID_ARGUMENT = 1, /* null pointer, wrong length, bad config */
    SUAV_ERR_IO = 2,               /* a file could not be read */
    SUAV_ERR_MODEL = 3,            /* the model file is not valid */
    SUAV_ERR_NO_DEVICE = 4,        /* no GPU adapter (SUAV_BACKEND_GPU) */
    SUAV_ERR_DEVICE_LOST = 5,      /* the GPU failed while running (lost device: create a new engine) */
    SUAV_ERR_INTERNAL = 6,         /* a bug in the engine */
    SUAV_ERR_NON_FINITE = 7,       /* numerical fault: NaN/inf in input, net or output; output poisoned */
    SUAV_ERR_TOO_LARGE = 8         /* more memory (or a larger device binding) than available or allowed */
} suav_status;

typedef enum suav_backend {
    SUAV_BACKEND_AUTO = 0,     /* a hardware GPU if one exists, else the fast CPU engine; suav_engine_device says which, and why */
    SUAV_BACKEND_GPU = 1,      /* a GPU adapter, a software one (lavapipe) too */
    SUAV_BACKEND_CPU = 2,      /* the fast CPU engine */
    SUAV_BACKEND_REFERENCE = 3 /* the plain CPU reference engine */
} suav_backend;

typedef enum suav_precision {
    SUAV_PRECISION_F32 = 0,
    SUAV_PRECISION_F16 = 1 /* f16 storage, f32 accumulation; GPU with SHADER_F16 only */
} suav_precision;

typedef struct suav_config {
    uint32_t height, width, batch; /* height and width multiples of 8 */
    suav_backend backend;
    suav_precision precision;
} suav_config;

/* Loads and validates a model file (safetensors, see weights/README.md) and builds an engine. */
suav_status suav_engine_create(const char *model_path, const suav_config *config, suav_engine **out);

/* The same from a model file held in memory (len bytes). */
suav_status suav_engine_create_from_memory(const uint8_t *data, size_t len, const suav_config *config, suav_engine **out);

/* ---- GPU kernel tuning (see docs/DESIGN.md, "Kernel choice and tuning"); the CPU backends ignore it ---- */
typedef enum suav_tuning_mode {
    SUAV_TUNING_CACHED = 0, /* cached per-layer choices where the cache has them, defaults elsewhere; never written (flight builds) */
    SUAV_TUNING_OFF = 1,    /* no cache: each layer runs the adapter kind's default kernel (cache_path must be NULL) */
    SUAV_TUNING_TUNE = 2    /* layers the cache lacks are timed at build, within budget_ms in all, and written back */
} suav_tuning_mode;

typedef struct suav_tuning {
    suav_tuning_mode mode;
    const char *cache_path; /* NULL: SAFEUAV_TUNING_CACHE, else $XDG_CACHE_HOME or ~/.cache /safeuav/tuning.json */
    uint32_t budget_ms;     /* SUAV_TUNING_TUNE: 1..3600000 */
} suav_tuning;

/* As suav_engine_create, with the kernel tuning given (NULL: as suav_engine_create, i.e. the default
 * cache, read only). A corrupt, stale or missing cache is not an error: a warning (below). */
suav_status suav_engine_create_tuned(const char *model_path, const suav_config *config, const suav_tuning *tuning, suav_engine **out);

/* What the engine's build warned of (a corrupt or stale tuning cache, a kernel candidate the adapter
 * could not run): how many, and each as a string owned by the engine (valid until
 * suav_engine_destroy; NULL past the last one or for a pointer that is not a live engine). */
size_t suav_engine_warning_count(const suav_engine *e);
const char *suav_engine_warning(const suav_engine *e, size_t i);

/* One output frame: height, width and channels (1 = depth, 3 = HVO logits). */
suav_status suav_engine_output_shape(const suav_engine *e, uint32_t *height, uint32_t *width, uint32_t *channels);

/* What the engine runs on and, for SUAV_BACKEND_AUTO, why (e.g. "cpu fast (avx512 kernels, 2 threads);
 * not a GPU: the best GPU adapter, llvmpipe ..., is a software rasteriser ..."). Owned by the engine,
 * valid until suav_engine_destroy; NULL for a pointer that is not a live engine. */
const char *suav_engine_device(const suav_engine *e);

/* batch RGB8 frames, each `height` rows of row_stride_bytes (>= width * 3), frames back to back;
 * normalised as the model file declares. out: [batch, H, W, Cout] float32, out_len elements. */
suav_status suav_engine_run_rgb8(suav_engine *e, const uint8_t *rgb, size_t row_stride_bytes, float *out, size_t out_len);

/* As suav_engine_run_rgb8, writing each pixel's class (argmax; 0 = H, 1 = V, 2 = O for HVO models,
 * 255 = unknown where a logit was not finite): classes: [batch, H, W] bytes, classes_len elements. */
#define SUAV_CLASS_UNKNOWN 255
suav_status suav_engine_run_rgb8_classes(suav_engine *e, const uint8_t *rgb, size_t row_stride_bytes, uint8_t *classes, size_t classes_len);

/* Normalised input [batch, H, W, Cin] float32 (in_len elements, all finite) to [batch, H, W, Cout] (out_len). */
suav_status suav_engine_run_f32(suav_engine *e, const float *nhwc, size_t in_len, float *out, size_t out_len);

/* The out-of-domain guard's verdict on image `image` of the last run: score (a Mahalanobis distance
 * of pooled activations), the threshold, and in_domain 1 / 0 (0 also for a featureless frame: its grey
 * level varies by less than 1 of 255; for a colour model's frame without colour: mean chroma below 1
 * of 255; and for one the guard's outlier head refuses, whatever the score). SUAV_ERR_INVALID_ARGUMENT when the
 * model has no calibrated guard (`safeuav calibrate`), the last run failed, or image is beyond the batch. */
suav_status suav_engine_domain(suav_engine *e, uint32_t image, float *score, float *threshold, int32_t *in_domain);

/* The message of the last failed call on this thread ("" after a success). */
const char *suav_last_error(void);

/* Frees an engine; NULL, and a pointer that is not a live engine (e.g. destroyed already), are ignored. */
void suav_engine_destroy(suav_engine *e);

/* ---- Landing sites: from HVO probabilities (and optionally depth) to ranked sites ----------------
 * A lander finds sites on maps of one size, allocating nothing per frame. Units: pixels of the map
 * (centre of pixel (i, j) at (i + 0.5, j + 0.5)), metres, radians for bearings, degrees for slope and
 * pose. Unknown values are NaN. A failed call writes n_sites = 0 and SUAV_NO_SITE: never a site. */
typedef struct suav_lander suav_lander;

typedef struct suav_landing_params {
    uint32_t struct_size;  /* sizeof(suav_landing_params): set by suav_landing_params_default; a struct of
                              another size (built against another safeuav.h) is refused */
    float radius_m;        /* clearance the vehicle needs, metres [1.5] */
    float radius_px;       /* clearance in pixels when nothing metric is known [8] */
    uint32_t top;          /* most sites per frame, 1..64 [5] */
    float min_p_h;         /* least P(H) of a safe pixel [0.5] */
    float max_slope_deg;   /* steepest slope of a site's fitted plane, depth only [10] */
    float max_roughness_m; /* largest RMS distance from the site's plane, depth only [0.25] */
    uint32_t confirm_frames; /* consecutive frames to confirm a site (suav_lander_update) [3] */
    float decay;           /* log-odds decay per frame, [0, 1) [0.7] */
    float flat_ground_margin; /* without depth, sites must clear radius_m x (1 + margin), [0, 1] [0.1] */
    float min_radius_px;   /* least clearance in pixels of a site measured in metres: fewer pixels are no
                              evidence, however many metres they span, [0, 64] [3] */
    float max_pixel_slope_deg; /* steepest local slope of a safe pixel, depth only; the site's plane over
                                  its disc is held to max_slope_deg [30] */
    float max_no_land;     /* largest P(no-land) of a safe pixel, when a no-land map is given [0.5] */
    float min_confidence;  /* least confidence of a site (the estimated probability that it is truly
                              safe): a candidate below it is not offered, [0, 1] [0.1] */
    float min_disc_px;     /* least radius in pixels of the vehicle's disc (radius_m) where a site is
                              centred, with metres: no site on coarser ground, [0, 16] [1.5] */
} suav_landing_params;

/* fx, fy, cx, cy all NaN: no intrinsics (no bearings, no metres). altitude NaN: no pose (metres then
 * need depth). position all NaN: no position (SUAV_MOTION_POSES needs it). Tilt from straight down,
 * heading anticlockwise from the world's x axis, world z up; roll_deg about the optical axis
 * (right' = cos r right + sin r down; NaN reads as 0). Refused (SUAV_ERR_INVALID_ARGUMENT), never
 * silently dropped: intrinsics or a position only partly given or not finite, fx or fy outside
 * [0.01, 1e7] pixels, |cx| or |cy| above 1e7, altitude outside (0, 1e5] m, tilt outside [0, 90)
 * degrees, |roll| above 180 degrees. */
typedef struct suav_camera {
    float fx, fy, cx, cy;
    float altitude_m, tilt_deg, heading_deg;
    float position_m[3];
    float roll_deg;
} suav_camera;

typedef struct suav_site {
    uint32_t rank;          /* 0 = best */
    uint32_t track;         /* track id (suav_lander_update), UINT32_MAX without */
    uint32_t frames;        /* consecutive frames its track was seen */
    float x, y;             /* centre, pixels */
    float radius_px, radius_m; /* clearance to the nearest unsafe pixel (and the frame's edge) */
    float confidence;       /* the estimated probability that the site is truly safe (docs/DESIGN.md, "Landing") */
    float mean_p_h, min_p_h;
    float dist_v_px, dist_v_m; /* to the nearest V pixel */
    float slope_deg, roughness_m; /* of the plane fitted to the disc (depth only) */
    float angle_x, angle_y; /* MAVLink LANDING_TARGET angle_x / angle_y, radians */
    float distance_m;       /* LANDING_TARGET distance */
    float position_m[3];    /* LANDING_TARGET x, y, z in the camera frame (x right, y down, z forward) */
    float score;
} suav_site;

/* Ego-motion, passed as an int: any other value is SUAV_ERR_INVALID_ARGUMENT. */
typedef enum suav_motion {
    SUAV_MOTION_UNKNOWN = 0,    /* hover / slow descent: a changed view resets the fusion */
    SUAV_MOTION_HOMOGRAPHY = 1, /* 9 doubles, row-major: previous frame's pixels to this frame's */
    SUAV_MOTION_POSES = 2       /* from both frames' suav_camera poses with positions */
} suav_motion;

typedef enum suav_frame_status {
    SUAV_NO_SITE = 0,  /* nowhere in view is known to be safe: suav_lander_reason says why */
    SUAV_CANDIDATE = 1,
    SUAV_CONFIRMED = 2, /* the first site was found in confirm_frames consecutive frames */
    SUAV_OUT_OF_DOMAIN = 3 /* the frame is outside the model's domain: no site, none kept through it */
} suav_frame_status;

/* Why a frame had no site (suav_lander_reason_code). */
typedef enum suav_no_site_reason {
    SUAV_REASON_NONE = 0,             /* the frame had sites (or none has run) */
    SUAV_REASON_OUT_OF_DOMAIN = 1,
    SUAV_REASON_UNKNOWN = 2,          /* probabilities not finite */
    SUAV_REASON_HORIZON = 3,          /* every pixel above the horizon */
    SUAV_REASON_LOW_P_H = 4,          /* no pixel with P(H) >= min_p_h */
    SUAV_REASON_NOT_H = 5,            /* pixels with P(H) enough are not H (argmax) in this frame */
    SUAV_REASON_NO_LAND = 6,          /* a no-land map covers what was left */
    SUAV_REASON_SLOPE = 7,            /* depth: every pixel steep or without depth */
    SUAV_REASON_CLEARANCE_METRES = 8, /* safe pixels, but no area clears the radius in metres */
    SUAV_REASON_CLEARANCE_PIXELS = 9, /* safe pixels, but no area spans enough pixels */
    SUAV_REASON_DISC_SLOPE = 10,      /* wide areas, but their fitted planes too steep (depth) */
    SUAV_REASON_DISC_ROUGHNESS = 11,  /* wide areas, but too rough (depth) */
    SUAV_REASON_OVERFLOW = 12,        /* metres overflowed (absurd depth or intrinsics) */
    SUAV_REASON_LOW_CONFIDENCE = 13,  /* wide areas, but none likely enough to be safe (min_confidence) */
    SUAV_REASON_COARSE = 14           /* wide areas only on ground too coarse to judge (min_disc_px) */
} suav_no_site_reason;

void suav_landing_params_default(suav_landing_params *p);
/* params NULL: defaults. A lander must be used from one thread at a time: a call on a lander that
 * another thread's call is using is refused (SUAV_ERR_INVALID_ARGUMENT), never raced. */
suav_status suav_lander_create(uint32_t height, uint32_t width, const suav_landing_params *params, suav_lander **out);
/* One frame alone. probs: softmax probabilities [H, W, 3] (H, V, O), probs_len floats: each in [0, 1],
 * each pixel's three summing to 1 within 0.01 (logits are refused: use suav_softmax, or
 * suav_lander_run_rgb8); a pixel whose values are not finite is unknown, never safe. A pixel is safe
 * only when its class is H and its P(H) >= min_p_h. depth: NULL or [H, W] metres along the optical
 * axis (needs intrinsics). no_land: NULL or [H, W] P(no-land) in [0, 1] (a hazard model's 1 - P(other),
 * or the caller's own semantic net or mask): a pixel above max_no_land is unsafe as a V pixel is.
 * camera: NULL or the frame's. Up to sites_cap (>= 1) sites, best first. */
suav_status suav_lander_extract(suav_lander *l, const float *probs, size_t probs_len, const float *depth, size_t depth_len,
                                const float *no_land, size_t no_land_len, const suav_camera *camera, suav_site *sites,
                                size_t sites_cap, size_t *n_sites, suav_frame_status *status);
/* One frame of a sequence, fused with the previous ones (per-pixel log-odds, site tracks); the
 * frame's own map rules pixels out at once, whatever the fusion says. motion: a suav_motion value. */
suav_status suav_lander_update(suav_lander *l, const float *probs, size_t probs_len, const float *depth, size_t depth_len,
                               const float *no_land, size_t no_land_len, const suav_camera *camera, uint32_t motion,
                               const double *homography, suav_site *sites, size_t sites_cap, size_t *n_sites,
                               suav_frame_status *status);
/* The whole per-frame job: runs the HVO engine e (built at the lander's size, batch 1) on one RGB8
 * frame (height rows of row_stride_bytes), turns its output into probabilities (at the model's
 * calibrated temperature) and updates the lander's sequence with them, as suav_lander_update. A
 * frame the model's out-of-domain guard refuses gives SUAV_OUT_OF_DOMAIN, no site, and ends the
 * tracks. */
suav_status suav_lander_run_rgb8(suav_lander *l, suav_engine *e, const uint8_t *rgb, size_t row_stride_bytes, const float *depth,
                                 size_t depth_len, const suav_camera *camera, uint32_t motion, const double *homography,
                                 suav_site *sites, size_t sites_cap, size_t *n_sites, suav_frame_status *status);
/* Why the lander's last frame had no site: a suav_no_site_reason (-1: not a live lander). */
int32_t suav_lander_reason_code(const suav_lander *l);
/* The same as one line with its numbers (e.g. "clearance-metres: 36 safe pixel(s), but no area clears
 * 1.65 m: widest safe area 0.95 m (2.5 px)"), "" when it had sites; written NUL-terminated into buf
 * (cap bytes, cut to fit). Returns the line's full length. */
size_t suav_lander_reason(const suav_lander *l, char *buf, size_t cap);
/* Softmax in place over each pixel's `channels` values (1..64; len a multiple, at most 4096 x 4096 x
 * 64): engine HVO logits to probabilities. */
suav_status suav_softmax(float *values, size_t len, size_t channels);
/* NULL and pointers that are not live landers are ignored. */
void suav_lander_destroy(suav_lander *l);

/* The landing pipeline, as `safeuav land` runs it: the HVO model (its calibrated softmax and
 * out-of-domain guard), optionally a depth model (sites measured on its metres) and a hazard model
 * (its P(no-land) = 1 - P(other) rules out water, roads, vehicles, people above max_no_land), a
 * user's no-land mask, and the tracker. One RGB8 frame in, sites out; everything is allocated at
 * create. A pipeline must be used from one thread at a time (a second call is refused, never raced). */
typedef struct suav_pipeline suav_pipeline;
/* hvo_path required; depth_path and hazard_path NULL for none. config: size and backend (batch 1);
 * params NULL for the defaults. */
suav_status suav_pipeline_create(const char *hvo_path, const char *depth_path, const char *hazard_path, const suav_config *config,
                                 const suav_landing_params *params, suav_pipeline **out);
/* One frame: rgb holds height rows of row_stride_bytes (>= width * 3). A frame a model's guard
 * refuses gives SUAV_OUT_OF_DOMAIN, no site, and ends the tracks. Outputs as suav_lander_update. */
suav_status suav_pipeline_run_rgb8(suav_pipeline *p, const uint8_t *rgb, size_t row_stride_bytes, const suav_camera *camera,
                                   uint32_t motion, const double *homography, suav_site *sites, size_t sites_cap, size_t *n_sites,
                                   suav_frame_status *status);
/* Areas where no site may be: height * width values in [0, 1] (1 forbidden) in the frame's pixels,
 * fixed in the image; NULL clears it. */
suav_status suav_pipeline_set_no_land_mask(suav_pipeline *p, const float *mask, size_t len);
/* The last frame's out-of-domain verdict (the worst of its models' guards); SUAV_ERR_INVALID_ARGUMENT
 * when no model carries a guard or no frame has run. */
suav_status suav_pipeline_domain(suav_pipeline *p, float *score, float *threshold, int32_t *in_domain);
/* NULL and pointers that are not live pipelines are ignored. */
void suav_pipeline_destroy(suav_pipeline *p);

/* MAVLink LANDING_TARGET (docs/MAVLINK.md): the fields of the message for a site, for PX4
 * (MAV_FRAME_LOCAL_NED, position_valid 1, x/y/z the target's absolute local-NED position from the
 * vehicle's LOCAL_POSITION_NED and ATTITUDE and the camera's mount) or ArduPilot (MAV_FRAME_BODY_FRD:
 * angle_x = atan2(y, z), angle_y = atan2(-x, z) of the body-FRD direction from the camera, and x/y/z
 * with distance = their length when the site is metric). The geometry of `safeuav land --mavlink`,
 * for a caller with its own MAVLink stack. */
typedef enum suav_autopilot {
    SUAV_AUTOPILOT_PX4 = 0,
    SUAV_AUTOPILOT_ARDUPILOT = 1
} suav_autopilot;

/* Why no fields were made. */
typedef enum suav_target_refusal {
    SUAV_TARGET_OK = 0,
    SUAV_TARGET_NO_BEARING = 1,    /* the site has no angle_x / angle_y (no intrinsics) */
    SUAV_TARGET_NO_DISTANCE = 2,   /* PX4: the site has no metric position */
    SUAV_TARGET_NO_ATTITUDE = 3,   /* PX4: roll, pitch, yaw unknown */
    SUAV_TARGET_NO_POSITION = 4,   /* PX4: position_ned_m unknown */
    SUAV_TARGET_NO_HEIGHT = 5,
    SUAV_TARGET_NOT_BELOW = 6,     /* the target is not below the camera */
    SUAV_TARGET_ABOVE_HORIZON = 7,
    SUAV_TARGET_ABSURD = 8         /* non-finite results, or an attitude no vehicle has */
} suav_target_refusal;

/* The vehicle at the frame's capture time. NaN = unknown; a triple is all known or all NaN. */
typedef struct suav_vehicle_state {
    uint64_t time_usec;      /* copied to the fields' time_usec (the sender's clock, see the docs) */
    float roll, pitch, yaw;  /* ATTITUDE, radians: body FRD to local NED */
    float position_ned_m[3]; /* LOCAL_POSITION_NED x, y, z */
    float height_m;          /* above the ground */
} suav_vehicle_state;

/* The camera in body FRD: roll, pitch, yaw degrees (z-y-x, from looking forward with image right
 * along body y); {0, -90, 0} looks straight down with the image top to the nose. offset_m: the
 * camera from the vehicle's origin (x forward, y right, z down), metres. */
typedef struct suav_mount {
    float roll_deg, pitch_deg, yaw_deg;
    float offset_m[3];
} suav_mount;

/* The message's fields (LANDING_TARGET, id 149, with its MAVLink 2 extensions). */
typedef struct suav_landing_target_fields {
    uint64_t time_usec;
    float angle_x, angle_y; /* radians */
    float distance;         /* metres from the camera; 0: unknown */
    float size_x, size_y;   /* the clearance disc's angular diameter, radians; 0: unknown */
    float x, y, z;          /* metres; NaN with position_valid 0 */
    float q[4];             /* w, x, y, z: identity */
    uint8_t target_num;     /* the site's track id modulo 256 */
    uint8_t frame;          /* MAV_FRAME: 1 LOCAL_NED (PX4), 12 BODY_FRD (ArduPilot) */
    uint8_t type;           /* LANDING_TARGET_TYPE: 3 VISION_OTHER */
    uint8_t position_valid;
} suav_landing_target_fields;

/* Fills *out for site (a suav_site from the lander) given state and mount (NULL: straight down) for
 * autopilot (a suav_autopilot). When no true fields can be made: SUAV_ERR_INVALID_ARGUMENT with a
 * message, *refusal (when not NULL) a suav_target_refusal, *out zeroed. Send nothing then. */
suav_status suav_landing_target(const suav_site *site, const suav_vehicle_state *state, const suav_mount *mount,
                                uint32_t autopilot, suav_landing_target_fields *out, int32_t *refusal);

#ifdef __cplusplus
}
#endif

#endif /* SAFEUAV_H */
