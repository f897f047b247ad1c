/*
 * bench MODEL JOINT ROTATIONS [BATCH]
 *
 * Speed of the C API on one joint: the cost of one jointsom_correct call
 * on one quaternion (ns per call, the median of repeated timings; rows of
 * the take, mostly valid, and random rows, mostly corrected), and
 * the batch rates (quaternions per second) of jointsom_is_valid,
 * jointsom_correct and jointsom_signed_distance on BATCH rotations
 * (default 100000): the joint's take, repeated to BATCH rows, and BATCH
 * uniform random rotations (seeded). ROTATIONS is a text file of four
 * numbers x y z w a line, as check_take reads. The batch calls use the
 * library's worker threads (one per core; RAYON_NUM_THREADS=1 for one).
 * A benchmark, not a test: the numbers depend on the machine.
 */
#define _POSIX_C_SOURCE 199309L
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "jointsom.h"

static double now(void) {
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return t.tv_sec + 1e-9 * t.tv_nsec;
}

static int cmp(const void *a, const void *b) {
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

static double median(double *v, int n) {
    qsort(v, n, sizeof *v, cmp);
    return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

/* xorshift64* uniform in (0, 1). */
static double uniform(uint64_t *s) {
    *s ^= *s >> 12;
    *s ^= *s << 25;
    *s ^= *s >> 27;
    return ((*s * 2685821657736338717ull) >> 11) * (1.0 / 9007199254740992.0) + 1e-300;
}

/* Uniform random rotations: normalised 4-D Gaussians (Box-Muller). */
static void random_rotations(double *q, size_t n, uint64_t seed) {
    uint64_t s = seed;
    for (size_t i = 0; i < n; i++) {
        double *r = q + 4 * i, norm = 0;
        for (int k = 0; k < 4; k += 2) {
            double a = sqrt(-2 * log(uniform(&s))), b = 6.283185307179586 * uniform(&s);
            r[k] = a * cos(b);
            r[k + 1] = a * sin(b);
        }
        for (int k = 0; k < 4; k++) norm += r[k] * r[k];
        for (int k = 0; k < 4; k++) r[k] /= sqrt(norm);
    }
}

static double *read_rotations(const char *path, size_t *n) {
    FILE *f = fopen(path, "r");
    if (!f) return NULL;
    size_t cap = 1024, len = 0;
    double *q = malloc(sizeof(double) * 4 * cap);
    char line[512];
    while (q && fgets(line, sizeof line, f)) {
        double v[4];
        if (sscanf(line, "%lf%*[ ,]%lf%*[ ,]%lf%*[ ,]%lf", &v[0], &v[1], &v[2], &v[3]) != 4) continue;
        if (len == cap) {
            cap *= 2;
            double *grown = realloc(q, sizeof(double) * 4 * cap);
            if (!grown) free(q);
            q = grown;
            if (!q) break;
        }
        memcpy(q + 4 * len++, v, sizeof v);
    }
    fclose(f);
    *n = len;
    return q;
}

enum { ROUNDS = 31, REPEATS = 5 };

/* Median quaternions per second of one batch call over REPEATS runs. */
static double rate(jointsom_skeleton *s, int32_t joint, int op, const double *q, size_t n, void *out) {
    double t[REPEATS];
    for (int r = 0; r < REPEATS; r++) {
        double t0 = now();
        int code = op == 0   ? jointsom_is_valid(s, joint, q, n, out)
                   : op == 1 ? jointsom_correct(s, joint, q, n, out)
                             : jointsom_signed_distance(s, joint, q, n, out);
        t[r] = now() - t0;
        if (code != JOINTSOM_OK) {
            fprintf(stderr, "bench: %s\n", jointsom_last_error());
            exit(2);
        }
    }
    return n / median(t, REPEATS);
}

int main(int argc, char **argv) {
    if (argc != 4 && argc != 5) {
        fprintf(stderr, "usage: bench MODEL JOINT ROTATIONS [BATCH]\n");
        return 1;
    }
    size_t batch = argc == 5 ? strtoul(argv[4], NULL, 10) : 100000;
    double t0 = now();
    jointsom_skeleton *s = jointsom_skeleton_load(argv[1]);
    double load = now() - t0;
    if (!s) {
        fprintf(stderr, "bench: %s\n", jointsom_last_error());
        return 2;
    }
    int32_t joint = jointsom_joint_index(s, argv[2]);
    size_t n_take;
    double *take = read_rotations(argv[3], &n_take);
    if (joint < 0 || !take || n_take == 0 || batch == 0) {
        fprintf(stderr, "bench: %s\n", joint < 0 ? jointsom_last_error() : "no rotations read");
        return 1;
    }
    double *recorded = malloc(sizeof(double) * 4 * batch), *random = malloc(sizeof(double) * 4 * batch);
    double *out = malloc(sizeof(double) * 4 * batch);
    if (!recorded || !random || !out) return 1;
    for (size_t i = 0; i < batch; i++) memcpy(recorded + 4 * i, take + 4 * (i % n_take), 4 * sizeof(double));
    random_rotations(random, batch, 0x9e3779b97f4a7c15ull);

    printf("model %s: loaded in %.0f ms; joint %s (%zu take rotations)\n", argv[1], 1e3 * load, argv[2], n_take);
    /* One quaternion per call: each round corrects the same 1000 rows one
     * by one; ns per call, the median of the rounds. */
    const int calls = 1000;
    const char *sets[] = {"the take", "random"};
    const double *data[] = {recorded, random};
    double per_call[ROUNDS], fixed[4];
    for (int d = 0; d < 2; d++) {
        for (int r = 0; r < ROUNDS; r++) {
            double t1 = now();
            for (int i = 0; i < calls; i++) {
                const double *q = data[d] + 4 * ((size_t)i * 37 % batch);
                if (jointsom_correct(s, joint, q, 1, fixed) != JOINTSOM_OK) return 2;
            }
            per_call[r] = (now() - t1) / calls * 1e9;
        }
        printf("correct, one quaternion per call, rows of %-8s %8.0f ns per call (median of %d rounds of %d calls)\n",
               sets[d], median(per_call, ROUNDS), ROUNDS, calls);
    }
    const char *names[] = {"is_valid", "correct", "signed_distance"};
    for (int d = 0; d < 2; d++)
        for (int op = 0; op < 3; op++)
            printf("%-16s %zu rotations of %-8s %12.0f quaternions/s\n", names[op], batch, sets[d],
                   rate(s, joint, op, data[d], batch, out));
    free(take);
    free(recorded);
    free(random);
    free(out);
    jointsom_skeleton_free(s);
    return 0;
}
