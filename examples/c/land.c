/* Landing sites from C: a painted map (an H square in O) and, with a model, an engine run whose
 * logits become probabilities for a sequence. tests/it/capi.rs compares what this prints with the
 * Rust API.   usage: suav_land [MODEL backend] */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include "safeuav.h"

#define H 64
#define W 96

static void print_site(const char *what, const suav_site *s, size_t n, suav_frame_status st) {
    printf("%s: status %d, %zu site(s)", what, (int)st, n);
    if (n > 0) printf("; first at (%.1f, %.1f) radius %.2f px, dist_v %.2f px, angle_x %.6f", s->x, s->y, s->radius_px, s->dist_v_px, s->angle_x);
    printf("\n");
}

int main(int argc, char **argv) {
    static float probs[H * W * 3];
    for (int y = 0; y < H; y++)
        for (int x = 0; x < W; x++) {
            int inside = x >= 30 && x < 61 && y >= 10 && y < 41;
            float *p = &probs[(y * W + x) * 3];
            /* A square the net is sure of: at P(H) 0.9 a disc of 30 cells would be about
             * 0.9^30 = 0.04 likely to be safe, under the default min_confidence (0.1). */
            p[0] = inside ? 0.98f : 0.05f;
            p[1] = inside ? 0.01f : 0.9f;
            p[2] = inside ? 0.01f : 0.05f;
        }
    suav_landing_params params;
    suav_landing_params_default(&params);
    suav_lander *l = NULL;
    if (suav_lander_create(H, W, &params, &l) != SUAV_OK) { fprintf(stderr, "%s\n", suav_last_error()); return 1; }
    suav_camera cam = {200.0f, 200.0f, W / 2.0f, H / 2.0f, NAN, 0, 0, {NAN, NAN, NAN}};
    suav_site sites[8];
    size_t n = 0;
    suav_frame_status st;
    if (suav_lander_extract(l, probs, H * W * 3, NULL, 0, NULL, 0, &cam, sites, 8, &n, &st) != SUAV_OK) { fprintf(stderr, "%s\n", suav_last_error()); return 1; }
    print_site("painted", sites, n, st);
    for (int f = 0; f < 3; f++) {
        if (suav_lander_update(l, probs, H * W * 3, NULL, 0, NULL, 0, &cam, SUAV_MOTION_UNKNOWN, NULL, sites, 8, &n, &st) != SUAV_OK) return 1;
    }
    print_site("after 3 frames", sites, n, st);
    /* An all-O map: no site, and the lander says why. */
    static float none[H * W * 3];
    for (int i = 0; i < H * W; i++) { none[i * 3] = 0.1f; none[i * 3 + 1] = 0.1f; none[i * 3 + 2] = 0.8f; }
    if (suav_lander_extract(l, none, H * W * 3, NULL, 0, NULL, 0, &cam, sites, 8, &n, &st) != SUAV_OK) return 1;
    char why[256];
    suav_lander_reason(l, why, sizeof why);
    printf("all O: status %d, %zu site(s), reason %d: %s\n", (int)st, n, (int)suav_lander_reason_code(l), why);
    /* The same square at P(H) 0.6: wide enough, but not likely enough to be safe. */
    static float unsure[H * W * 3];
    for (int i = 0; i < H * W * 3; i++) unsure[i] = probs[i];
    for (int i = 0; i < H * W; i++)
        if (probs[i * 3] > 0.5f) { unsure[i * 3] = 0.6f; unsure[i * 3 + 1] = 0.3f; unsure[i * 3 + 2] = 0.1f; }
    if (suav_lander_extract(l, unsure, H * W * 3, NULL, 0, NULL, 0, &cam, sites, 8, &n, &st) != SUAV_OK) return 1;
    suav_lander_reason(l, why, sizeof why);
    printf("unsure: status %d, %zu site(s), reason %d: %s\n", (int)st, n, (int)suav_lander_reason_code(l), why);
    /* The painted square seen straight down from 600 m: 93 m wide, but each pixel spans 3 m, so the
     * vehicle's 1.5 m disc is half a pixel: too coarse to judge (min_disc_px), and it says so. */
    suav_camera far = {200.0f, 200.0f, W / 2.0f, H / 2.0f, 600.0f, 0.0f, 0.0f, {NAN, NAN, NAN}, 0.0f};
    if (suav_lander_extract(l, probs, H * W * 3, NULL, 0, NULL, 0, &far, sites, 8, &n, &st) != SUAV_OK) return 1;
    suav_lander_reason(l, why, sizeof why);
    printf("far: status %d, %zu site(s), reason %d: %s\n", (int)st, n, (int)suav_lander_reason_code(l), why);
    /* Logits are not probabilities: refused, with the call to make instead. */
    static float logits[H * W * 3];
    for (int i = 0; i < H * W * 3; i++) logits[i] = (float)(i % 3) * 4.0f;
    suav_status refused = suav_lander_extract(l, logits, H * W * 3, NULL, 0, NULL, 0, &cam, sites, 8, &n, &st);
    printf("logits -> status %d, %zu site(s)\n", (int)refused, n);
    /* Misuse is an error value, and reports no site. */
    suav_status bad = suav_lander_extract(l, probs, 5, NULL, 0, NULL, 0, NULL, sites, 8, &n, &st);
    printf("wrong length -> status %d, %zu site(s), status %d\n", (int)bad, n, (int)st);
    if (argc > 2) {
        suav_config cfg = {H, W, 1, SUAV_BACKEND_CPU, SUAV_PRECISION_F32};
        cfg.backend = argv[2][0] == 'a' ? SUAV_BACKEND_AUTO : SUAV_BACKEND_CPU;
        suav_engine *e = NULL;
        if (suav_engine_create(argv[1], &cfg, &e) != SUAV_OK) { fprintf(stderr, "%s\n", suav_last_error()); return 1; }
        static uint8_t rgb[H * W * 3];
        for (int i = 0; i < H * W * 3; i++) rgb[i] = (uint8_t)(90 + (i * 7) % 60);
        /* The engine, its softmax and the lander's sequence in one call per frame. */
        if (suav_lander_run_rgb8(l, e, rgb, W * 3, NULL, 0, NULL, SUAV_MOTION_UNKNOWN, NULL, sites, 8, &n, &st) != SUAV_OK) {
            fprintf(stderr, "%s\n", suav_last_error());
            return 1;
        }
        print_site("model", sites, n, st);
        if (n == 0) {
            suav_lander_reason(l, why, sizeof why);
            printf("model: no site: %s\n", why);
        }
        suav_engine_destroy(e);
    }
    /* MAVLink LANDING_TARGET fields for a confirmed site (suav_landing_target), for a caller with its
     * own MAVLink stack: the camera 30 m above flat ground, straight down (the nadir mount, image top
     * to the nose), on a level vehicle heading east (yaw 90 degrees) at local NED (10, -5, -30). */
    suav_camera posed = {200.0f, 200.0f, W / 2.0f, H / 2.0f, 30.0f, 0, 0, {NAN, NAN, NAN}, 0};
    suav_lander *t = NULL;
    if (suav_lander_create(H, W, &params, &t) != SUAV_OK) return 1;
    for (int f = 0; f < 3; f++)
        if (suav_lander_update(t, probs, H * W * 3, NULL, 0, NULL, 0, &posed, SUAV_MOTION_UNKNOWN, NULL, sites, 8, &n, &st) != SUAV_OK) return 1;
    print_site("metric, after 3 frames", sites, n, st);
    suav_vehicle_state vs = {123456789ULL, 0.0f, 0.0f, 1.5707963f, {10.0f, -5.0f, -30.0f}, 30.0f};
    suav_mount nadir = {0.0f, -90.0f, 0.0f, {0.0f, 0.0f, 0.0f}};
    suav_landing_target_fields lt;
    int32_t refusal = -1;
    for (uint32_t ap = SUAV_AUTOPILOT_PX4; ap <= SUAV_AUTOPILOT_ARDUPILOT; ap++) {
        if (n == 0 || suav_landing_target(&sites[0], &vs, &nadir, ap, &lt, &refusal) != SUAV_OK) {
            fprintf(stderr, "landing target: %s\n", suav_last_error());
            return 1;
        }
        printf("landing target %s: time %llu frame %u valid %u type %u num %u x %.4f y %.4f z %.4f angle_x %.6f angle_y %.6f distance %.4f size %.6f\n",
               ap == SUAV_AUTOPILOT_PX4 ? "px4" : "ardupilot", (unsigned long long)lt.time_usec, lt.frame, lt.position_valid, lt.type, lt.target_num,
               lt.x, lt.y, lt.z, lt.angle_x, lt.angle_y, lt.distance, lt.size_x);
    }
    /* Without a local position PX4 gets nothing true: a status, the reason, zeroed fields. */
    vs.position_ned_m[0] = vs.position_ned_m[1] = vs.position_ned_m[2] = NAN;
    suav_status none_sent = suav_landing_target(&sites[0], &vs, &nadir, SUAV_AUTOPILOT_PX4, &lt, &refusal);
    printf("no local position -> status %d, refusal %d, frame %u: %s\n", (int)none_sent, (int)refusal, lt.frame, suav_last_error());
    suav_lander_destroy(t);
    suav_lander_destroy(l);
    suav_lander_destroy(l); /* harmless */
    return 0;
}
