/* Loads a model, runs one synthetic RGB frame and prints output statistics.
 *
 *   cargo build --release
 *   cc -O2 -Iinclude examples/c/main.c target/release/libsafeuav.a -lm -ldl -lpthread -o target/suav_example
 *   target/suav_example MODEL.safetensors [cpu|gpu|auto] [HEIGHT WIDTH]
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "safeuav.h"

static int fail(const char *what, suav_status s) {
    fprintf(stderr, "%s failed (status %d): %s\n", what, (int)s, suav_last_error());
    return 1;
}

int main(int argc, char **argv) {
    if (argc < 2) {
        fprintf(stderr, "usage: %s MODEL.safetensors [auto|gpu|cpu|reference] [HEIGHT WIDTH]\n", argv[0]);
        return 2;
    }
    suav_config config = {240, 320, 1, SUAV_BACKEND_AUTO, SUAV_PRECISION_F32};
    if (argc > 2 && strcmp(argv[2], "cpu") == 0) config.backend = SUAV_BACKEND_CPU;
    if (argc > 2 && strcmp(argv[2], "gpu") == 0) config.backend = SUAV_BACKEND_GPU;
    if (argc > 2 && strcmp(argv[2], "reference") == 0) config.backend = SUAV_BACKEND_REFERENCE;
    if (argc > 4) {
        config.height = (uint32_t)atoi(argv[3]);
        config.width = (uint32_t)atoi(argv[4]);
    }

    suav_engine *engine = NULL;
    suav_status s = suav_engine_create(argv[1], &config, &engine);
    if (s != SUAV_OK) return fail("suav_engine_create", s);

    printf("device: %s\n", suav_engine_device(engine));

    uint32_t h, w, c;
    suav_engine_output_shape(engine, &h, &w, &c);
    size_t stride = (size_t)w * 3, pixels = (size_t)h * w;
    uint8_t *rgb = malloc(stride * h);
    float *out = malloc(pixels * c * sizeof(float));
    /* A deterministic frame the Rust test rebuilds: a gradient with a bright square. */
    for (size_t y = 0; y < h; y++)
        for (size_t x = 0; x < w; x++) {
            int square = y > h / 4 && y < h / 2 && x > w / 4 && x < w / 2;
            rgb[y * stride + x * 3 + 0] = (uint8_t)((x * 255) / w);
            rgb[y * stride + x * 3 + 1] = (uint8_t)((y * 255) / h);
            rgb[y * stride + x * 3 + 2] = square ? 250 : 40;
        }

    s = suav_engine_run_rgb8(engine, rgb, stride, out, pixels * c);
    if (s != SUAV_OK) return fail("suav_engine_run_rgb8", s);

    /* A wrong length is an error with a message, not a crash. */
    s = suav_engine_run_rgb8(engine, rgb, stride, out, 7);
    printf("wrong length -> status %d: %s\n", (int)s, suav_last_error());

    printf("output %ux%ux%u\n", h, w, c);
    for (uint32_t ch = 0; ch < c; ch++) {
        double sum = 0, lo = 1e30, hi = -1e30;
        for (size_t p = 0; p < pixels; p++) {
            double v = out[p * c + ch];
            sum += v;
            lo = v < lo ? v : lo;
            hi = v > hi ? v : hi;
        }
        printf("channel %u: min %.6e max %.6e mean %.6e\n", ch, lo, hi, sum / pixels);
    }
    if (c == 3) {
        uint8_t *classes = malloc(pixels);
        s = suav_engine_run_rgb8_classes(engine, rgb, stride, classes, pixels);
        if (s != SUAV_OK) return fail("suav_engine_run_rgb8_classes", s);
        /* 255 (SUAV_CLASS_UNKNOWN) marks a pixel the engine could not classify: never count it as H. */
        size_t count[3] = {0, 0, 0}, unknown = 0;
        for (size_t p = 0; p < pixels; p++) {
            if (classes[p] < 3)
                count[classes[p]]++;
            else
                unknown++;
        }
        printf("classes: H %zu V %zu O %zu unknown %zu\n", count[0], count[1], count[2], unknown);
        free(classes);
    }
    free(rgb);
    free(out);
    suav_engine_destroy(engine);
    return 0;
}
