/*
 * check_take MODEL JOINT ROTATIONS [CORRECTED]
 *
 * Checks one joint's rotations against a skeleton model through the C
 * API, corrects the invalid ones and prints the counts.
 *
 *   MODEL      a skeleton model (jointsom fit-skeleton ... -o MODEL)
 *   JOINT      a joint's name in the model's rig
 *   ROTATIONS  a text file of the joint's local rotations, one a line:
 *              four numbers x y z w (scalar-last), separated by spaces or
 *              commas; blank lines, lines starting with '#' and a header
 *              line starting with qx (qx,qy,qz,qw) are skipped
 *   CORRECTED  optional: the corrected rotations are written here, one a
 *              line (x y z w, 17 significant digits)
 *
 * Exit status: 0 when done, 1 for a usage or file error, 2 for an error of
 * the library (its message is printed).
 */
#include <ctype.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "jointsom.h"

static const char *STATUS[] = {"learned", "static", "root", "skipped", "excluded"};

/* The rotations in `path` (4 * *n doubles, malloc'ed), or NULL. */
static double *read_rotations(const char *path, size_t *n) {
    FILE *f = fopen(path, "r");
    if (!f) {
        perror(path);
        return NULL;
    }
    size_t cap = 1024, len = 0;
    double *q = malloc(sizeof(double) * 4 * cap);
    char line[512];
    long lineno = 0;
    while (q && fgets(line, sizeof line, f)) {
        lineno++;
        char *p = line;
        while (isspace((unsigned char)*p)) p++;
        if (*p == '\0' || *p == '#' || strncmp(p, "qx", 2) == 0) continue;
        double v[4];
        for (int i = 0; i < 4; i++) {
            char *end;
            v[i] = strtod(p, &end);
            if (end == p) {
                fprintf(stderr, "%s:%ld: expected four numbers x y z w\n", path, lineno);
                free(q);
                fclose(f);
                return NULL;
            }
            p = end;
            while (isspace((unsigned char)*p) || *p == ',') p++;
        }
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
    if (!q) fprintf(stderr, "out of memory\n");
    *n = len;
    return q;
}

static int fail(const char *what) {
    fprintf(stderr, "check_take: %s: %s\n", what, jointsom_last_error());
    return 2;
}

int main(int argc, char **argv) {
    if (argc != 4 && argc != 5) {
        fprintf(stderr, "usage: check_take MODEL JOINT ROTATIONS [CORRECTED]\n");
        return 1;
    }
    jointsom_skeleton *s = jointsom_skeleton_load(argv[1]);
    if (!s) return fail("loading the model");
    int32_t joint = jointsom_joint_index(s, argv[2]);
    if (joint < 0) return fail("finding the joint");
    size_t n;
    double *q = read_rotations(argv[3], &n);
    if (!q) return 1;
    uint8_t *valid = malloc(n ? n : 1);
    double *deg = malloc(sizeof(double) * (n ? n : 1));
    if (!valid || !deg) {
        fprintf(stderr, "out of memory\n");
        return 1;
    }

    if (jointsom_is_valid(s, joint, q, n, valid) != JOINTSOM_OK) return fail("checking");
    if (jointsom_signed_distance(s, joint, q, n, deg) != JOINTSOM_OK) return fail("measuring");
    size_t invalid = 0, worst = 0;
    for (size_t i = 0; i < n; i++) {
        invalid += !valid[i];
        if (!valid[i] && (valid[worst] || deg[i] > deg[worst])) worst = i;
    }
    /* Corrected in place: q_out may be q. */
    if (jointsom_correct(s, joint, q, n, q) != JOINTSOM_OK) return fail("correcting");
    if (jointsom_is_valid(s, joint, q, n, valid) != JOINTSOM_OK) return fail("checking the corrected rotations");
    size_t still = 0;
    for (size_t i = 0; i < n; i++) still += !valid[i];

    int32_t status = jointsom_joint_status(s, joint);
    printf("joint %s (%s): %zu rotations, %zu invalid", argv[2], STATUS[status], n, invalid);
    if (invalid) printf(", the worst %.6g degrees outside (row %zu)", deg[worst], worst);
    printf("; after correction %zu invalid\n", still);

    if (argc == 5) {
        FILE *f = fopen(argv[4], "w");
        if (!f) {
            perror(argv[4]);
            return 1;
        }
        fprintf(f, "qx,qy,qz,qw\n");
        for (size_t i = 0; i < n; i++)
            fprintf(f, "%.17g,%.17g,%.17g,%.17g\n", q[4 * i], q[4 * i + 1], q[4 * i + 2], q[4 * i + 3]);
        if (fclose(f) != 0) {
            perror(argv[4]);
            return 1;
        }
    }
    free(q);
    free(valid);
    free(deg);
    jointsom_skeleton_free(s);
    return 0;
}
