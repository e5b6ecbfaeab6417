/* Landing sites from C: a painted map (an H square in O) and, with a model, an engine run whose
 * logits become probabilities for a sequence. tests/capi.rs compares what this prints with the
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
            p[0] = inside ? 0.9f : 0.05f;
            p[1] = inside ? 0.05f : 0.9f;
            p[2] = 0.05f;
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
    suav_lander_destroy(l);
    suav_lander_destroy(l); /* harmless */
    return 0;
}
