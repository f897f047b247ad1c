/*
 * answer_queries MODEL REQUESTS ANSWERS
 *
 * Answers the queries in REQUESTS through the C API, into ANSWERS, for
 * tests/unit/test_ffi.py to compare byte for byte with Python's answers.
 *
 * REQUESTS: records of  int32 joint, uint32 n, n * 4 doubles (x, y, z, w).
 * ANSWERS:  per record, for jointsom_is_valid, jointsom_signed_distance and
 *           jointsom_correct in turn: int32 code, then on success
 *           the output (n bytes, 4 * n doubles, n doubles), on failure
 *           uint32 length and the message of jointsom_last_error.
 * Little-endian, as this machine writes them. Odd records are corrected in
 * place (q_out == q), even ones into a separate buffer.
 */
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "jointsom.h"

static void put(FILE *f, const void *p, size_t size) {
    if (size && fwrite(p, 1, size, f) != size) {
        perror("answer_queries: write");
        exit(1);
    }
}

static void put_code(FILE *f, int code, const void *out, size_t size) {
    int32_t c = code;
    put(f, &c, sizeof c);
    if (code == JOINTSOM_OK) {
        put(f, out, size);
    } else {
        const char *msg = jointsom_last_error();
        uint32_t len = msg ? (uint32_t)strlen(msg) : 0;
        put(f, &len, sizeof len);
        put(f, msg, len);
    }
}

int main(int argc, char **argv) {
    if (argc != 4) {
        fprintf(stderr, "usage: answer_queries MODEL REQUESTS ANSWERS\n");
        return 1;
    }
    jointsom_skeleton *s = jointsom_skeleton_load(argv[1]);
    if (!s) {
        fprintf(stderr, "answer_queries: %s\n", jointsom_last_error());
        return 2;
    }
    FILE *in = fopen(argv[2], "rb");
    FILE *out = fopen(argv[3], "wb");
    if (!in || !out) {
        perror("answer_queries");
        return 1;
    }
    for (long record = 0;; record++) {
        int32_t joint;
        uint32_t n;
        if (fread(&joint, sizeof joint, 1, in) != 1) break;
        if (fread(&n, sizeof n, 1, in) != 1) {
            fprintf(stderr, "answer_queries: truncated record %ld\n", record);
            return 1;
        }
        double *q = malloc(sizeof(double) * 4 * (n ? n : 1));
        double *fixed = malloc(sizeof(double) * 4 * (n ? n : 1));
        double *deg = malloc(sizeof(double) * (n ? n : 1));
        uint8_t *valid = malloc(n ? n : 1);
        if (!q || !fixed || !deg || !valid) {
            fprintf(stderr, "answer_queries: out of memory\n");
            return 1;
        }
        if (fread(q, sizeof(double), 4 * (size_t)n, in) != 4 * (size_t)n) {
            fprintf(stderr, "answer_queries: truncated record %ld\n", record);
            return 1;
        }
        put_code(out, jointsom_is_valid(s, joint, q, n, valid), valid, n);
        put_code(out, jointsom_signed_distance(s, joint, q, n, deg), deg, sizeof(double) * n);
        if (record % 2) {
            put_code(out, jointsom_correct(s, joint, q, n, q), q, sizeof(double) * 4 * n);
        } else {
            put_code(out, jointsom_correct(s, joint, q, n, fixed), fixed, sizeof(double) * 4 * n);
        }
        free(q);
        free(fixed);
        free(deg);
        free(valid);
    }
    fclose(in);
    if (fclose(out) != 0) {
        perror("answer_queries: close");
        return 1;
    }
    jointsom_skeleton_free(s);
    return 0;
}
