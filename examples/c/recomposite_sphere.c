/*
 * recomposite_sphere.c: the smallest real C program that uses shapecomp.
 *
 * It renders an analytic sphere in memory (camera-space normals, diffuse shading from a
 * known light, beauty = diffuse), edits the normals inside a square (a tilt, as a bump
 * would), reconstructs the sphere's lighting, recomposites the edit into its own buffer
 * stored bottom-up (negative row stride, as OpenFX hosts do), and checks that
 *   - every pixel outside the edit equals the beauty bit for bit, and
 *   - edited pixels follow the known light for the edited normals, less the share of it
 *     that comes from below the sphere's own surface (bump shadowing: the edited normal is
 *     a shading normal, and the geometry is where it was).
 * Then it decomposes a MatCap (the image of a lit sphere: a red lobe and a white highlight),
 * prepares it as a material and renders it back on the MatCap's own sphere normals, unrotated
 * (which must give the MatCap back within a few percent) and with the lighting rotated.
 * Returns 0 on success, 1 on any failure.
 *
 * Build (after `cargo build`; tests/abi/c_example.rs does this):
 *   cc -std=c99 -Wall -Wextra -Werror -pedantic -Iinclude examples/c/recomposite_sphere.c \
 *      -Ltarget/debug -lshapecomp -Wl,-rpath,target/debug -lm -o recomposite_sphere
 */
#include "shapecomp.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

enum { W = 64, H = 48 };

/* Diffuse light linear in the normal: ambient plus a directional term that never clips,
 * so the order-2 SH reconstruction can represent it exactly. */
static const float LIGHT[3] = {0.48f, 0.6f, 0.64f};

static void shade(const float n[3], float rgb[3]) {
    float d = n[0] * LIGHT[0] + n[1] * LIGHT[1] + n[2] * LIGHT[2];
    rgb[0] = 0.6f + 0.35f * d;
    rgb[1] = 0.5f + 0.30f * d;
    rgb[2] = 0.4f + 0.25f * d;
}

static int in_edit(int x, int y) { return x >= 24 && x < 36 && y >= 16 && y < 28; }

/* The share of a uniform environment's light on the edited normal m that comes from above
 * the surface of normal n: (1 + n.m)/2, written as 1 - |m - n|^2/4 (the library's bump
 * shadowing, on by default). */
static float bump_shadowing(const float n[3], const float m[3]) {
    float dx = m[0] - n[0], dy = m[1] - n[1], dz = m[2] - n[2];
    return 1.0f - 0.25f * (dx * dx + dy * dy + dz * dz);
}

/* A tightly packed, top-down image descriptor. */
static ShapecompImage image(const float *data, uint32_t channels) {
    ShapecompImage img;
    img.data = data;
    img.width = W;
    img.height = H;
    img.row_stride_bytes = (int64_t)(W * channels * sizeof(float));
    img.channels = channels;
    img.format = SHAPECOMP_FORMAT_F32;
    return img;
}

/* Prints the status and the library's message for a failed call. */
static int report_failure(const char *call, ShapecompStatus status) {
    char message[512];
    shapecomp_last_error(message, sizeof message, NULL); /* truncates if longer */
    fprintf(stderr, "%s failed: %s: %s\n", call, shapecomp_status_name(status), message);
    return 1;
}

enum { M = 64 }; /* MatCap side, pixels */

/* The MatCap: a red diffuse lobe plus a white highlight (a Gaussian of std 0.1 rad about
 * the mirror direction of the light), on the sphere whose pixel (x, y) has the normal
 * (u, v, sqrt(1 - u^2 - v^2)), u = 2(x + 0.5)/M - 1, v = 1 - 2(y + 0.5)/M. */
static void red_plastic(const float n[3], float rgb[3]) {
    const float len = sqrtf(0.16f + 0.25f + 0.5929f);
    const float l[3] = {-0.4f / len, 0.5f / len, 0.77f / len};
    float r[3], d = n[0] * l[0] + n[1] * l[1] + n[2] * l[2], c, g, h;
    r[0] = 2.0f * n[2] * n[0], r[1] = 2.0f * n[2] * n[1], r[2] = 2.0f * n[2] * n[2] - 1.0f;
    c = r[0] * l[0] + r[1] * l[1] + r[2] * l[2];
    g = acosf(c > 1.0f ? 1.0f : (c < -1.0f ? -1.0f : c));
    h = 0.9f * expf(-g * g / (2.0f * 0.1f * 0.1f));
    d = d > 0.0f ? d : 0.0f;
    rgb[0] = 0.8f * d + 0.03f + h;
    rgb[1] = 0.15f * d + 0.03f + h;
    rgb[2] = 0.1f * d + 0.03f + h;
}

static ShapecompImage square(const float *data, uint32_t side, uint32_t channels) {
    ShapecompImage img;
    img.data = data;
    img.width = side;
    img.height = side;
    img.row_stride_bytes = (int64_t)(side * channels * sizeof(float));
    img.channels = channels;
    img.format = SHAPECOMP_FORMAT_F32;
    return img;
}

/* Decomposes the MatCap, renders it back (unrotated and rotated) and checks it; returns 1
 * when the checks pass. */
static int matcap_round_trip(void) {
    float *matcap = calloc((size_t)M * M * 3, sizeof(float));
    float *normals = calloc((size_t)M * M * 3, sizeof(float)); /* zero = background, skipped */
    float *shaded = calloc((size_t)M * M * 3, sizeof(float));
    float *rotated = calloc((size_t)M * M * 3, sizeof(float));
    ShapecompMatcap *decomposed = NULL;
    ShapecompMatcapMaterial *material = NULL;
    ShapecompMatcapInfo info;
    ShapecompMatcapRenderParams params;
    ShapecompMatcapRenderReport report;
    ShapecompMatcapBinding binding;
    ShapecompImage matcap_img, normals_img;
    ShapecompMutImage out;
    ShapecompStatus status;
    float worst = 0.0f, peak = 0.0f, moved = 0.0f;
    int x, y, c, ok = 0;
    if (!matcap || !normals || !shaded || !rotated) {
        fprintf(stderr, "out of memory\n");
        goto done;
    }
    for (y = 0; y < M; y++) {
        for (x = 0; x < M; x++) {
            float u = 2.0f * ((float)x + 0.5f) / M - 1.0f, v = 1.0f - 2.0f * ((float)y + 0.5f) / M;
            float *n = normals + 3 * ((size_t)y * M + x);
            if (u * u + v * v < 1.0f) {
                n[0] = u, n[1] = v, n[2] = sqrtf(1.0f - u * u - v * v);
                red_plastic(n, matcap + 3 * ((size_t)y * M + x));
            }
        }
    }
    matcap_img = square(matcap, M, 3);
    normals_img = square(normals, M, 3);

    /* Decompose with the default options (NULL), then prepare both components unedited. */
    status = shapecomp_matcap_decompose(&matcap_img, NULL, &decomposed);
    if (status != SHAPECOMP_STATUS_OK) {
        report_failure("shapecomp_matcap_decompose", status);
        goto done;
    }
    shapecomp_matcap_info(decomposed, &info);
    status = shapecomp_matcap_prepare(decomposed, NULL, decomposed, NULL, &material);
    if (status != SHAPECOMP_STATUS_OK) {
        report_failure("shapecomp_matcap_prepare", status);
        goto done;
    }

    /* Render on the MatCap's own sphere: one material, no ids, default parameters. */
    binding.material = material;
    binding.id = 0.0f;
    shapecomp_matcap_render_params_default(&params);
    out.data = shaded;
    out.width = M;
    out.height = M;
    out.row_stride_bytes = (int64_t)(M * 3 * sizeof(float));
    out.channels = 3;
    out.format = SHAPECOMP_FORMAT_F32;
    status = shapecomp_matcap_render(&binding, 1, &normals_img, NULL, &params, &out, &report);
    if (status != SHAPECOMP_STATUS_OK) {
        report_failure("shapecomp_matcap_render", status);
        goto done;
    }
    /* The lighting turned by 30 degrees about y: the quaternion {0, sin 15deg, 0, cos 15deg}. */
    params.rotation[1] = sinf(0.2618f);
    params.rotation[3] = cosf(0.2618f);
    out.data = rotated;
    status = shapecomp_matcap_render(&binding, 1, &normals_img, NULL, &params, &out, NULL);
    if (status != SHAPECOMP_STATUS_OK) {
        report_failure("shapecomp_matcap_render (rotated)", status);
        goto done;
    }

    /* Compare within 80 degrees of the view (n_z > cos 80deg). */
    for (y = 0; y < M; y++) {
        for (x = 0; x < M; x++) {
            size_t i = 3 * ((size_t)y * M + x);
            if (normals[i + 2] <= 0.1736f) continue;
            for (c = 0; c < 3; c++) {
                float e = fabsf(shaded[i + c] - matcap[i + c]), m = fabsf(rotated[i + c] - shaded[i + c]);
                if (e > worst) worst = e;
                if (m > moved) moved = m;
                if (matcap[i + c] > peak) peak = matcap[i + c];
            }
        }
    }
    ok = worst < 0.05f * peak && moved > 0.2f * peak && info.high.slope > 0.95f &&
         info.low.base_color[0] > 2.0f * info.low.base_color[1];
    printf("matcap: low colour %.3f %.3f %.3f, high slope %.4f, high variance %.5f rad^2\n",
           info.low.base_color[0], info.low.base_color[1], info.low.base_color[2], info.high.slope,
           info.high.variance);
    printf("matcap round trip: largest error %.4f of peak %.4f over %llu shaded pixels; "
           "rotated lighting moves it by up to %.4f\n",
           worst, peak, (unsigned long long)report.shaded, moved);

done:
    shapecomp_matcap_material_free(material);
    shapecomp_matcap_free(decomposed);
    free(rotated);
    free(shaded);
    free(normals);
    free(matcap);
    return ok;
}

int main(void) {
    float *beauty = calloc((size_t)W * H * 4, sizeof(float));   /* RGBA; also the diffuse pass */
    float *normal = calloc((size_t)W * H * 3, sizeof(float));   /* zero = background */
    float *modified = calloc((size_t)W * H * 3, sizeof(float));
    const size_t row_floats = (size_t)W * 4 + 3;                /* padded output rows */
    float *out_mem = malloc(row_floats * H * sizeof(float));
    ShapecompEnvironments *envs = NULL;
    ShapecompStatus status;
    int differing = 0, ok, x, y;
    if (!beauty || !normal || !modified || !out_mem) {
        fprintf(stderr, "out of memory\n");
        return 1;
    }

    /* 1. The frame: a sphere of radius 20 pixels, y up, z toward the viewer. */
    for (y = 0; y < H; y++) {
        for (x = 0; x < W; x++) {
            size_t i = (size_t)y * W + x;
            float u = ((float)x + 0.5f - W / 2.0f) / 20.0f;
            float v = -((float)y + 0.5f - H / 2.0f) / 20.0f;
            float *b = beauty + 4 * i, *n = normal + 3 * i, *m = modified + 3 * i;
            b[0] = 0.05f, b[1] = 0.1f, b[2] = 0.2f, b[3] = 1.0f; /* background */
            if (u * u + v * v < 1.0f) {
                n[0] = u, n[1] = v, n[2] = sqrtf(1.0f - u * u - v * v);
                shade(n, b);
            }
            memcpy(m, n, 3 * sizeof(float));
            if (in_edit(x, y)) { /* the edit: tilt the normals right and down */
                float t[3], len;
                t[0] = n[0] + 0.3f, t[1] = n[1] - 0.2f, t[2] = n[2];
                len = sqrtf(t[0] * t[0] + t[1] * t[1] + t[2] * t[2]);
                m[0] = t[0] / len, m[1] = t[1] / len, m[2] = t[2] / len;
            }
        }
    }
    ShapecompFrame frame;
    shapecomp_frame_default(&frame); /* every optional buffer absent, no camera */
    frame.beauty = image(beauty, 4);
    frame.diffuse = image(beauty, 4); /* beauty = diffuse: inputs may share memory */
    frame.normal = image(normal, 3);
    ShapecompImage modified_normal = image(modified, 3);

    /* 2. Reconstruct the lighting of the edited object(s). */
    status = shapecomp_reconstruct(&frame, &modified_normal, NULL, &envs);
    if (status != SHAPECOMP_STATUS_OK) return report_failure("shapecomp_reconstruct", status);
    size_t objects = 0;
    float sh[27];
    size_t needed = 0;
    shapecomp_environments_count(envs, &objects);
    status = shapecomp_environments_diffuse_sh(envs, 0, sh, 27, &needed);
    if (status != SHAPECOMP_STATUS_OK) return report_failure("shapecomp_environments_diffuse_sh", status);

    /* 3. Recomposite into a bottom-up buffer: row 0 (the top) is the last row in memory. */
    ShapecompMutImage out;
    out.data = out_mem + (size_t)(H - 1) * row_floats;
    out.width = W;
    out.height = H;
    out.row_stride_bytes = -(int64_t)(row_floats * sizeof(float));
    out.channels = 4;
    out.format = SHAPECOMP_FORMAT_F32;
    ShapecompRecompositeReport report;
    status = shapecomp_recomposite(envs, &frame, &modified_normal, NULL, &out, &report);
    if (status != SHAPECOMP_STATUS_OK) return report_failure("shapecomp_recomposite", status);

    /* 4. Check. */
    float max_error = 0.0f;
    for (y = 0; y < H; y++) {
        for (x = 0; x < W; x++) {
            size_t i = (size_t)y * W + x;
            const float *o = out_mem + (size_t)(H - 1 - y) * row_floats + 4 * (size_t)x;
            if (!in_edit(x, y)) {
                if (memcmp(o, beauty + 4 * i, 4 * sizeof(float)) != 0) differing++;
            } else {
                float want[3];
                int c;
                float kept = bump_shadowing(normal + 3 * i, modified + 3 * i);
                shade(modified + 3 * i, want);
                for (c = 0; c < 3; c++) {
                    float e = fabsf(o[c] - kept * want[c]);
                    if (e > max_error) max_error = e;
                }
            }
        }
    }

    /* 5. A deliberate mistake, to show the error path: recompositing in place. */
    ShapecompMutImage in_place = out;
    in_place.data = beauty;
    in_place.row_stride_bytes = (int64_t)(W * 4 * sizeof(float));
    status = shapecomp_recomposite(envs, &frame, &modified_normal, NULL, &in_place, NULL);
    char message[256];
    shapecomp_last_error(message, sizeof message, NULL);
    ok = differing == 0 && max_error <= 1e-3f && status == SHAPECOMP_STATUS_ALIASED_BUFFER;

    printf("shapecomp %s (ABI %u)\n", shapecomp_version(), (unsigned)shapecomp_abi_version());
    printf("objects reconstructed: %zu, SH coefficients per object: %zu\n", objects, needed);
    printf("SH band 0 (RGB): %.4f %.4f %.4f\n", sh[0], sh[1], sh[2]);
    printf("pixels recomposited: %llu, reshaded: %llu\n", (unsigned long long)report.recomposited,
           (unsigned long long)report.reshaded);
    printf("untouched pixels differing from the beauty: %d\n", differing);
    printf("largest error of reshaded pixels against the known light: %.2e\n", max_error);
    printf("in-place call refused as expected: %s: %s\n", shapecomp_status_name(status), message);

    /* 6. MatCaps. */
    ok = matcap_round_trip() && ok;
    printf("%s\n", ok ? "OK" : "FAILED");

    shapecomp_environments_free(envs);
    free(out_mem);
    free(modified);
    free(normal);
    free(beauty);
    return ok ? 0 : 1;
}
