/*
 * test_abi DATA_DIR
 *
 * The C API from C: every bad input returns its documented code and a
 * message without crashing, and static, root, skipped and excluded joints
 * behave as include/jointsom.h says. DATA_DIR holds the fixtures
 * crates/jointsom-core/tests/data/skeleton_{bvh,deepmimic}.json (joints
 * Hips root, Spine learned, Neck static, Prop skipped, LeftLeg learned,
 * LeftFoot excluded; right_knee a learned hinge, left_knee a static one).
 * Prints one line per failed check and "N passed, M failed" last; exits 1
 * when any failed.
 */
#define _POSIX_C_SOURCE 200809L
#include <math.h>
#include <pthread.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "jointsom.h"

static int passed, failed;

#define CHECK(cond, ...)                                        \
    do {                                                        \
        if (cond) {                                             \
            passed++;                                           \
        } else {                                                \
            failed++;                                           \
            printf("FAILED %s:%d: %s: ", __FILE__, __LINE__, #cond); \
            printf(__VA_ARGS__);                                \
            printf("\n");                                       \
        }                                                       \
    } while (0)

/* The last error contains `part` (and is not NULL). */
static int error_has(const char *part) {
    const char *e = jointsom_last_error();
    return e && strstr(e, part);
}

static const char *last(void) {
    const char *e = jointsom_last_error();
    return e ? e : "(NULL)";
}

static char dir[4096];

static const char *path(const char *name) {
    static char buf[8192];
    snprintf(buf, sizeof buf, "%s/%s", dir, name);
    return buf;
}

/* A temporary file holding `len` bytes of `text`; its path (static buffer). */
static const char *temp_file(const char *text, size_t len) {
    static char name[64];
    snprintf(name, sizeof name, "/tmp/jointsom-test-abi-%ld.json", (long)getpid());
    FILE *f = fopen(name, "wb");
    if (!f || fwrite(text, 1, len, f) != len || fclose(f) != 0) {
        perror(name);
        exit(1);
    }
    return name;
}

static char *read_all(const char *name, size_t *len) {
    FILE *f = fopen(name, "rb");
    if (!f) {
        perror(name);
        exit(1);
    }
    fseek(f, 0, SEEK_END);
    *len = (size_t)ftell(f);
    fseek(f, 0, SEEK_SET);
    char *buf = malloc(*len + 1);
    if (!buf || fread(buf, 1, *len, f) != *len) exit(1);
    buf[*len] = '\0';
    fclose(f);
    return buf;
}

/* Deterministic rotations: xorshift numbers, normalised. */
static void rotations(double *q, size_t n, uint64_t seed) {
    uint64_t s = seed;
    for (size_t i = 0; i < 4 * n; i++) {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        q[i] = (double)(s >> 11) / 9007199254740992.0 * 2.0 - 1.0;
    }
    for (size_t i = 0; i < n; i++) {
        double *r = q + 4 * i;
        double norm = sqrt(r[0] * r[0] + r[1] * r[1] + r[2] * r[2] + r[3] * r[3]);
        for (int k = 0; k < 4; k++) r[k] /= norm;
    }
}

static void test_loading(void) {
    CHECK(jointsom_version() && strcmp(jointsom_version(), "0.1.0") == 0, "version %s", jointsom_version());

    CHECK(jointsom_skeleton_load(NULL) == NULL && error_has("path is NULL"), "%s", last());
    CHECK(jointsom_skeleton_load("/nonexistent/skeleton.json") == NULL && error_has("/nonexistent/skeleton.json") &&
              error_has("cannot read"),
          "%s", last());

    size_t len;
    char *text = read_all(path("skeleton_bvh.json"), &len);
    /* Truncated: half the file. */
    CHECK(jointsom_skeleton_load(temp_file(text, len / 2)) == NULL && error_has("not JSON"), "%s", last());
    /* Empty. */
    CHECK(jointsom_skeleton_load(temp_file("", 0)) == NULL && error_has("not JSON"), "%s", last());
    /* Foreign files: a one-joint model, another JSON document, binary bytes. */
    const char *model = "{\"format\": \"jointsom-model\", \"schema_version\": 3}";
    CHECK(jointsom_skeleton_load(temp_file(model, strlen(model))) == NULL && error_has("one-joint model"), "%s", last());
    const char *other = "{\"Loop\": \"none\", \"Frames\": []}";
    CHECK(jointsom_skeleton_load(temp_file(other, strlen(other))) == NULL && error_has("field `format`"), "%s", last());
    const char bin[] = {'\x7f', 'E', 'L', 'F', '\0', '\x01', '\xff'};
    CHECK(jointsom_skeleton_load(temp_file(bin, sizeof bin)) == NULL && error_has("not JSON"), "%s", last());
    /* A changed file: h no longer matches the samples. */
    char *h = strstr(text, "\"h\": ");
    if (h && strchr(h, '.')) {
        char *digit = strchr(h, '.') + 3; /* the third decimal of h, changed */
        *digit = *digit == '9' ? '8' : '9';
        CHECK(jointsom_skeleton_load(temp_file(text, len)) == NULL && error_has(".limit.h") &&
                  error_has("changed after the file was written"),
              "%s", last());
    } else {
        CHECK(0, "the fixture has a learned joint");
    }
    free(text);
    unlink(temp_file("", 0));

    jointsom_skeleton *s = jointsom_skeleton_load(path("skeleton_bvh.json"));
    CHECK(s != NULL && jointsom_last_error() == NULL, "%s", last());
    jointsom_skeleton_free(s);
    jointsom_skeleton_free(NULL);
    CHECK(jointsom_last_error() == NULL, "free(NULL) is fine");
}

static void test_joints(jointsom_skeleton *s) {
    static const char *names[] = {"Hips", "Spine", "Neck", "Prop", "LeftLeg", "LeftFoot"};
    static const int32_t status[] = {JOINTSOM_STATUS_ROOT,    JOINTSOM_STATUS_LEARNED, JOINTSOM_STATUS_STATIC,
                                     JOINTSOM_STATUS_SKIPPED, JOINTSOM_STATUS_LEARNED, JOINTSOM_STATUS_EXCLUDED};
    static const int32_t kind[] = {JOINTSOM_KIND_ROOT, JOINTSOM_KIND_BALL, JOINTSOM_KIND_BALL,
                                   JOINTSOM_KIND_NONE, JOINTSOM_KIND_BALL, JOINTSOM_KIND_BALL};
    static const int32_t parent[] = {-1, 0, 1, 1, 0, 4};
    CHECK(jointsom_joint_count(s) == 6, "%d joints", jointsom_joint_count(s));
    for (int32_t j = 0; j < 6; j++) {
        CHECK(jointsom_joint_index(s, names[j]) == j, "%s", names[j]);
        CHECK(strcmp(jointsom_joint_name(s, j), names[j]) == 0, "%s", jointsom_joint_name(s, j));
        CHECK(jointsom_joint_status(s, j) == status[j], "%s: status %d", names[j], jointsom_joint_status(s, j));
        CHECK(jointsom_joint_kind(s, j) == kind[j], "%s: kind %d", names[j], jointsom_joint_kind(s, j));
        CHECK(jointsom_joint_parent(s, j) == parent[j], "%s: parent %d", names[j], jointsom_joint_parent(s, j));
    }
    CHECK(jointsom_last_error() == NULL, "successful calls leave no error");
    CHECK(jointsom_joint_index(s, "spine") == -1 && error_has("no joint named \"spine\""), "%s", last());
    CHECK(jointsom_joint_index(s, NULL) == -1 && error_has("name is NULL"), "%s", last());
    CHECK(jointsom_joint_index(NULL, "Spine") == -1 && error_has("skeleton is NULL"), "%s", last());
    CHECK(jointsom_joint_count(NULL) == -1 && error_has("skeleton is NULL"), "%s", last());
    CHECK(jointsom_joint_name(s, 6) == NULL && error_has("joint index 6 is out of range"), "%s", last());
    CHECK(jointsom_joint_name(NULL, 0) == NULL, "NULL skeleton");
    CHECK(jointsom_joint_status(s, -1) == -1 && error_has("joint index -1"), "%s", last());
    CHECK(jointsom_joint_kind(s, 99) == -1, "bad index");
    CHECK(jointsom_joint_parent(s, 6) == -2 && jointsom_joint_parent(NULL, 0) == -2, "bad index or NULL");
}

static void test_bad_arguments(jointsom_skeleton *s) {
    double q[4 * 4] = {0, 0, 0, 1, 0, 0, 0, 1, 0, 0, 0, 1, 0, 0, 0, 1}, out[4 * 4], deg[4];
    uint8_t valid[4];
    CHECK(jointsom_is_valid(NULL, 1, q, 4, valid) == JOINTSOM_ERROR_NULL && error_has("skeleton is NULL"), "%s", last());
    CHECK(jointsom_correct(NULL, 1, q, 4, out) == JOINTSOM_ERROR_NULL, "NULL skeleton");
    CHECK(jointsom_signed_distance(NULL, 1, q, 4, deg) == JOINTSOM_ERROR_NULL, "NULL skeleton");
    CHECK(jointsom_is_valid(s, 1, NULL, 4, valid) == JOINTSOM_ERROR_NULL && error_has("q is NULL with n = 4"), "%s", last());
    CHECK(jointsom_is_valid(s, 1, q, 4, NULL) == JOINTSOM_ERROR_NULL && error_has("output buffer is NULL"), "%s", last());
    CHECK(jointsom_correct(s, 1, q, 4, NULL) == JOINTSOM_ERROR_NULL, "NULL q_out");
    CHECK(jointsom_signed_distance(s, 1, NULL, 4, deg) == JOINTSOM_ERROR_NULL, "NULL q");
    /* n == 0 needs no buffers. */
    CHECK(jointsom_is_valid(s, 1, NULL, 0, NULL) == JOINTSOM_OK && jointsom_last_error() == NULL, "%s", last());
    CHECK(jointsom_correct(s, 1, NULL, 0, NULL) == JOINTSOM_OK, "n == 0");
    CHECK(jointsom_signed_distance(s, 1, NULL, 0, NULL) == JOINTSOM_OK, "n == 0");
    /* ...but a good joint. */
    CHECK(jointsom_is_valid(s, 6, NULL, 0, NULL) == JOINTSOM_ERROR_JOINT, "bad joint with n == 0");
    CHECK(jointsom_is_valid(s, -1, q, 4, valid) == JOINTSOM_ERROR_JOINT && error_has("joint index -1 is out of range"),
          "%s", last());
    CHECK(jointsom_correct(s, 6, q, 4, out) == JOINTSOM_ERROR_JOINT && error_has("6 joints"), "%s", last());
    CHECK(jointsom_signed_distance(s, INT32_MAX, q, 4, deg) == JOINTSOM_ERROR_JOINT, "INT32_MAX");
    CHECK(jointsom_is_valid(s, 1, q, SIZE_MAX, valid) == JOINTSOM_ERROR_SIZE && error_has("do not fit"), "%s", last());
    CHECK(jointsom_correct(s, 1, q, SIZE_MAX / 4 + 1, out) == JOINTSOM_ERROR_SIZE, "n * 32 overflows");

    /* NaN, infinite and zero rows, for every joint, limited or not: the
     * row is named and nothing is written. */
    for (int32_t j = 0; j < 6; j++) {
        double bad[4 * 4] = {0, 0, 0, 1, 0, 0, 0, 0, 0, 0, 0, 1, NAN, 0, 0, 1};
        memset(valid, 7, sizeof valid);
        for (int i = 0; i < 16; i++) out[i] = -7.0;
        CHECK(jointsom_is_valid(s, j, bad, 4, valid) == JOINTSOM_ERROR_QUATERNION && error_has("q row 3") &&
                  error_has("NaN or infinity"),
              "joint %d: %s", j, last());
        CHECK(valid[0] == 7 && valid[3] == 7, "joint %d: nothing written on error", j);
        bad[12] = 0.0;
        bad[13] = -INFINITY;
        CHECK(jointsom_correct(s, j, bad, 4, out) == JOINTSOM_ERROR_QUATERNION && error_has("q row 3"), "joint %d: %s", j,
              last());
        CHECK(out[0] == -7.0 && out[15] == -7.0, "joint %d: nothing written on error", j);
        bad[13] = 0.0;
        bad[15] = 1.0;
        CHECK(jointsom_signed_distance(s, j, bad, 4, deg) == JOINTSOM_ERROR_QUATERNION && error_has("q row 1 is all zeros"),
              "joint %d: %s", j, last());
        /* In place too: q keeps its rows on error. */
        CHECK(jointsom_correct(s, j, bad, 4, bad) == JOINTSOM_ERROR_QUATERNION && bad[4] == 0.0 && bad[15] == 1.0,
              "joint %d", j);
    }
    /* The error slot: cleared by the next successful call. */
    CHECK(jointsom_last_error() != NULL, "an error is kept");
    CHECK(jointsom_is_valid(s, 1, q, 4, valid) == JOINTSOM_OK && jointsom_last_error() == NULL, "%s", last());
}

static void test_joints_without_a_limit(jointsom_skeleton *s) {
    enum { N = 64 };
    double q[4 * N], out[4 * N], deg[N];
    uint8_t valid[N];
    rotations(q, N, 1);
    q[4] *= 3.0, q[5] *= 3.0, q[6] *= 3.0, q[7] *= 3.0; /* row 1: norm 3 */
    const char *names[] = {"Hips", "Prop", "LeftFoot"};
    for (int k = 0; k < 3; k++) {
        int32_t j = jointsom_joint_index(s, names[k]);
        CHECK(jointsom_is_valid(s, j, q, N, valid) == JOINTSOM_OK, "%s", last());
        int all = 1;
        for (int i = 0; i < N; i++) all &= valid[i] == 1;
        CHECK(all, "%s: every rotation valid", names[k]);
        CHECK(jointsom_signed_distance(s, j, q, N, deg) == JOINTSOM_OK, "%s", last());
        all = 1;
        for (int i = 0; i < N; i++) all &= isinf(deg[i]) && deg[i] < 0;
        CHECK(all, "%s: signed distance -inf", names[k]);
        CHECK(jointsom_correct(s, j, q, N, out) == JOINTSOM_OK, "%s", last());
        CHECK(memcmp(out, q, 4 * sizeof(double)) == 0 && memcmp(out + 8, q + 8, sizeof(double) * 4 * (N - 2)) == 0,
              "%s: unit rows come back unchanged, bit for bit", names[k]);
        double norm = sqrt(out[4] * out[4] + out[5] * out[5] + out[6] * out[6] + out[7] * out[7]);
        CHECK(fabs(norm - 1.0) < 1e-15 && fabs(out[4] - q[4] / 3.0) < 1e-15, "%s: the row of norm 3 normalised (%g)",
              names[k], norm);
    }
}

/* Learned and static joints (and the DeepMimic hinges): corrected rows
 * are valid, valid rows come back bit for bit, the signed distance is
 * positive exactly where invalid (away from the boundary), in-place
 * correction equals correction into another buffer, and single calls
 * equal batch calls. */
static void test_limited_joint(jointsom_skeleton *s, const char *name) {
    enum { N = 200 };
    double q[4 * N], out[4 * N], again[4 * N], deg[N], one[4], one_deg;
    uint8_t valid[N], fixed_valid[N], one_valid;
    int32_t j = jointsom_joint_index(s, name);
    CHECK(j >= 0, "%s: %s", name, last());
    rotations(q, N, 7 + (uint64_t)j);
    CHECK(jointsom_is_valid(s, j, q, N, valid) == JOINTSOM_OK, "%s", last());
    CHECK(jointsom_signed_distance(s, j, q, N, deg) == JOINTSOM_OK, "%s", last());
    CHECK(jointsom_correct(s, j, q, N, out) == JOINTSOM_OK, "%s", last());
    CHECK(jointsom_is_valid(s, j, out, N, fixed_valid) == JOINTSOM_OK, "%s", last());
    int invalid = 0, ok_fixed = 1, unchanged = 1, signs = 1;
    for (int i = 0; i < N; i++) {
        invalid += !valid[i];
        ok_fixed &= fixed_valid[i];
        if (valid[i]) unchanged &= memcmp(out + 4 * i, q + 4 * i, 4 * sizeof(double)) == 0;
        if (!valid[i]) signs &= deg[i] > 0;
    }
    CHECK(invalid > 0, "%s: random rotations include invalid ones", name);
    CHECK(ok_fixed, "%s: every corrected rotation is valid", name);
    CHECK(unchanged, "%s: valid rotations come back bit for bit", name);
    CHECK(signs, "%s: invalid rotations are at a positive signed distance", name);
    /* The corrected rows are valid: at most on the boundary. */
    CHECK(jointsom_signed_distance(s, j, out, N, deg) == JOINTSOM_OK, "%s", last());
    /* In place. */
    memcpy(again, q, sizeof q);
    CHECK(jointsom_correct(s, j, again, N, again) == JOINTSOM_OK && memcmp(again, out, sizeof out) == 0,
          "%s: in place gives the same rows", name);
    /* One by one. */
    int same = 1;
    for (int i = 0; i < N; i += 9) {
        same &= jointsom_correct(s, j, q + 4 * i, 1, one) == JOINTSOM_OK && memcmp(one, out + 4 * i, sizeof one) == 0;
        same &= jointsom_is_valid(s, j, q + 4 * i, 1, &one_valid) == JOINTSOM_OK && one_valid == valid[i];
    }
    CHECK(same, "%s: single calls answer as the batch", name);
    CHECK(jointsom_signed_distance(s, j, q, 1, &one_deg) == JOINTSOM_OK, "%s", last());
}

static void test_static_joint(jointsom_skeleton *s) {
    /* Neck held Rz(10) Ry(-5) Rx(3) degrees: that rotation is valid, one
     * 5 degrees away is not and is corrected onto the 1-degree ball. */
    int32_t j = jointsom_joint_index(s, "Neck");
    double h = 3.141592653589793 / 360.0;
    double z = 10 * h, y = -5 * h, x = 3 * h;
    /* Rz * Ry * Rx as a quaternion (x, y, z, w). */
    double held[4] = {
        cos(z) * cos(y) * sin(x) - sin(z) * sin(y) * cos(x),
        cos(z) * sin(y) * cos(x) + sin(z) * cos(y) * sin(x),
        sin(z) * cos(y) * cos(x) - cos(z) * sin(y) * sin(x),
        cos(z) * cos(y) * cos(x) + sin(z) * sin(y) * sin(x),
    };
    double turn[4] = {0, 0, sin(5 * h), cos(5 * h)}; /* 5 degrees about z, applied first */
    double q[8], out[8], deg[2];
    memcpy(q, held, sizeof held);
    q[4] = held[3] * turn[0] + held[0] * turn[3] + held[1] * turn[2] - held[2] * turn[1];
    q[5] = held[3] * turn[1] - held[0] * turn[2] + held[1] * turn[3] + held[2] * turn[0];
    q[6] = held[3] * turn[2] + held[0] * turn[1] - held[1] * turn[0] + held[2] * turn[3];
    q[7] = held[3] * turn[3] - held[0] * turn[0] - held[1] * turn[1] - held[2] * turn[2];
    uint8_t valid[2];
    CHECK(jointsom_is_valid(s, j, q, 2, valid) == JOINTSOM_OK && valid[0] == 1 && valid[1] == 0, "%d %d", valid[0],
          valid[1]);
    CHECK(jointsom_signed_distance(s, j, q, 2, deg) == JOINTSOM_OK && deg[0] < -0.9 && fabs(deg[1] - 4.0) < 0.1,
          "the held rotation about 1 degree inside, the turned one about 4 outside: %g %g", deg[0], deg[1]);
    CHECK(jointsom_correct(s, j, q, 2, out) == JOINTSOM_OK && memcmp(out, q, 4 * sizeof(double)) == 0, "%s", last());
    CHECK(jointsom_is_valid(s, j, out + 4, 1, valid) == JOINTSOM_OK && valid[0] == 1, "corrected onto the ball");
    CHECK(jointsom_signed_distance(s, j, out + 4, 1, deg) == JOINTSOM_OK && fabs(deg[0]) < 1e-6,
          "on its boundary: %g", deg[0]);
}

struct job {
    jointsom_skeleton *s;
    int32_t joint;
    const double *q;
    size_t n;
    double *out;
    int code;
    int error_after_success;
};

static void *worker(void *arg) {
    struct job *job = arg;
    for (int round = 0; round < 20 && job->code == JOINTSOM_OK; round++)
        job->code = jointsom_correct(job->s, job->joint, job->q, job->n, job->out);
    /* This thread's error slot is its own: empty after its successes,
     * whatever the main thread did. */
    job->error_after_success = jointsom_last_error() != NULL;
    return NULL;
}

static void test_threads(jointsom_skeleton *s) {
    enum { N = 3000, T = 4 };
    double *q = malloc(sizeof(double) * 4 * N), *want = malloc(sizeof(double) * 4 * N);
    double *got[T];
    rotations(q, N, 99);
    int32_t j = jointsom_joint_index(s, "Spine");
    CHECK(jointsom_correct(s, j, q, N, want) == JOINTSOM_OK, "%s", last());
    /* An error on the main thread stays here. */
    CHECK(jointsom_is_valid(s, 99, q, 1, NULL) == JOINTSOM_ERROR_JOINT, "bad joint");
    pthread_t th[T];
    struct job jobs[T];
    for (int t = 0; t < T; t++) {
        got[t] = malloc(sizeof(double) * 4 * N);
        jobs[t] = (struct job){s, j, q, N, got[t], JOINTSOM_OK, 0};
        pthread_create(&th[t], NULL, worker, &jobs[t]);
    }
    for (int t = 0; t < T; t++) {
        pthread_join(th[t], NULL);
        CHECK(jobs[t].code == JOINTSOM_OK && !jobs[t].error_after_success, "thread %d", t);
        CHECK(memcmp(got[t], want, sizeof(double) * 4 * N) == 0, "thread %d: the serial answers", t);
        free(got[t]);
    }
    CHECK(error_has("joint index 99"), "the main thread keeps its error: %s", last());
    free(q);
    free(want);
}

int main(int argc, char **argv) {
    if (argc != 2) {
        fprintf(stderr, "usage: test_abi DATA_DIR (crates/jointsom-core/tests/data)\n");
        return 2;
    }
    snprintf(dir, sizeof dir, "%s", argv[1]);
    test_loading();
    jointsom_skeleton *s = jointsom_skeleton_load(path("skeleton_bvh.json"));
    jointsom_skeleton *dm = jointsom_skeleton_load(path("skeleton_deepmimic.json"));
    if (!s || !dm) {
        printf("FAILED loading the fixtures: %s\n", last());
        return 1;
    }
    test_joints(s);
    test_bad_arguments(s);
    test_joints_without_a_limit(s);
    test_limited_joint(s, "Spine");
    test_limited_joint(s, "LeftLeg");
    test_limited_joint(s, "Neck");
    test_limited_joint(dm, "right_knee");
    test_limited_joint(dm, "left_knee");
    test_limited_joint(dm, "chest");
    test_static_joint(s);
    test_threads(s);
    jointsom_skeleton_free(s);
    jointsom_skeleton_free(dm);
    printf("%d passed, %d failed\n", passed, failed);
    return failed ? 1 : 0;
}
