/* bodies.c: solids that move rigidly, an animated obstacle.
 *
 * The caller gives each body's pose at the end and at the start of the
 * coming step as rigid transforms from its rest pose (where its boundary
 * particles and triangles were given). The boundary particles and
 * triangles go to the end pose, before the step's neighbour search, so the
 * predicted densities of the solve (Nie et al. eq. (7)) see the solids
 * where they will be; their masses (Nie et al. eqs. (5)-(6), set at rest)
 * move with them, and the boundary model updates them where a moving solid
 * comes near the walls or another solid (boundary_nie.c). Each particle's
 * velocity is its move over the step, so that resuming at any step gives
 * the same motion. The keep-out (surface.c)
 * and the baseline's direct forcing (boundary_ihmsen.c) take the fluid's
 * velocity relative to the solid, and a particle's start of step as the
 * solid carried it (body_carry); the velocity they take from it is the
 * solid's reaction (body_kept), as the pressure's is (pcisph.c).
 */
#include <math.h>
#include <stdlib.h>
#include <string.h>
#include <omp.h>

#include "internal.h"

void bodies_free(weir_sim *s)
{
    free(s->body_step);
    free(s->bsrc);
    free(s->bnum);
    free(s->bfit);
    free(s->body_box);
    free(s->bbody);
    free(s->body_acc);
    free(s->body_force);
    free(s->body_acc_ext);
    free(s->body_support);
    free(s->body_acc_kept);
    free(s->body_kept);
    s->body_step = NULL;
    s->bsrc = NULL;
    s->bnum = s->bfit = s->body_box = s->bbody = NULL;
    s->body_acc = s->body_force = s->body_acc_ext = s->body_support = NULL;
    s->body_acc_kept = s->body_kept = NULL;
    s->moving = 0;
}

int bodies_set(weir_sim *s, weir_boundary *b)
{
    if (b->nbody < 0 || (b->nbody > 0 && (!b->body || !b->rest || !b->vel
                                          || (b->ntri > 0 && (!b->tri_body || !b->tri_rest
                                                              || !b->tri_normal_rest))))) {
        weir_set_error("boundary: %d moving bodies or NULL arrays for them", (int)b->nbody);
        return 1;
    }
    for (int64_t i = 0; b->nbody > 0 && i < b->n; i++)
        if (b->body[i] < -1 || b->body[i] >= b->nbody) {
            weir_set_error("boundary: particle %lld moves with body %d of %d", (long long)i,
                           (int)b->body[i], (int)b->nbody);
            return 1;
        }
    for (int64_t t = 0; b->nbody > 0 && t < b->ntri; t++)
        if (b->tri_body[t] < -1 || b->tri_body[t] >= b->nbody) {
            weir_set_error("boundary: triangle %lld moves with body %d of %d", (long long)t,
                           (int)b->tri_body[t], (int)b->nbody);
            return 1;
        }
    bodies_free(s);
    if (b->nbody == 0)
        return 0;
    const size_t n = (size_t)b->n + 1, nb6 = 6 * (size_t)b->nbody;
    const size_t bricks = (size_t)s->grid.nbricks + 1;
    s->body_step = calloc((size_t)b->nbody * 12, sizeof(float));
    s->bsrc = malloc(sizeof(int32_t) * n);
    s->bfit = malloc(sizeof(float) * n);
    s->bbody = malloc(sizeof(float) * n);
    s->body_acc = calloc(bricks * nb6, sizeof(double));
    s->body_force = calloc(nb6, sizeof(double));
    s->body_acc_ext = calloc(bricks * nb6, sizeof(double));
    s->body_support = calloc(nb6, sizeof(double));
    s->body_acc_kept = calloc(bricks * nb6, sizeof(double));
    s->body_kept = calloc(nb6, sizeof(double));
    if (s->model->moved) {
        s->bnum = malloc(sizeof(float) * n);
        s->body_box = malloc(sizeof(float) * 12 * (size_t)(b->nbody + 1));
    }
    if (!s->body_step || !s->bsrc || !s->bfit || !s->bbody || !s->body_acc || !s->body_force
        || !s->body_acc_ext || !s->body_support || !s->body_acc_kept || !s->body_kept
        || (s->model->moved && (!s->bnum || !s->body_box))) {
        weir_set_error("out of memory for %d moving bodies", (int)b->nbody);
        return 1;
    }
    memset(b->vel, 0, sizeof(float) * 3 * (size_t)b->n);
    return 0;
}

/* Sum the bricks' rows of acc (nact, nbody, 6) into out (nbody, 6), in
 * brick order whatever the threads: a resume adds up alike. */
void bodies_sum(const weir_sim *s, const double *acc, double *out)
{
    const int64_t nb6 = 6 * (int64_t)s->bnd.nbody;
    memset(out, 0, sizeof(double) * (size_t)nb6);
    for (int64_t a = 0; a < s->grid.nact; a++)
        for (int64_t k = 0; k < nb6; k++)
            out[k] += acc[nb6 * a + k];
}

/* y = R x + t for a pose (R row-major, then t), in double */
static inline void apply(const double *P, const float *x, int64_t stride, double y[3])
{
    for (int i = 0; i < 3; i++)
        y[i] = P[9 + i] + P[3 * i] * x[0] + P[3 * i + 1] * x[stride]
               + P[3 * i + 2] * x[2 * stride];
}

static inline void rotate(const double *P, const float *x, int64_t stride, double y[3])
{
    for (int i = 0; i < 3; i++)
        y[i] = P[3 * i] * x[0] + P[3 * i + 1] * x[stride] + P[3 * i + 2] * x[2 * stride];
}

int bodies_move(weir_sim *s, const double *pose, const double *prev)
{
    weir_boundary *b = &s->bnd;
    const int64_t n = b->n;
    const double dt = s->prm.time_step;
    for (int k = 0; k < 12 * b->nbody; k++)
        if (!isfinite(pose[k]) || !isfinite(prev[k])) {
            weir_set_error("move_bodies: body %d's pose is not finite", k / 12);
            return 1;
        }
    /* the step's move of each body, x1 = R x0 + t: R = Rp Rq^T, t = tp - R tq */
    for (int k = 0; k < b->nbody; k++) {
        const double *P = pose + 12 * k, *Q = prev + 12 * k;
        float *M = s->body_step + 12 * k;
        double R[9];
        for (int i = 0; i < 3; i++)
            for (int j = 0; j < 3; j++) {
                R[3 * i + j] = P[3 * i] * Q[3 * j] + P[3 * i + 1] * Q[3 * j + 1]
                               + P[3 * i + 2] * Q[3 * j + 2];
                M[3 * i + j] = (float)R[3 * i + j];
            }
        for (int i = 0; i < 3; i++)
            M[9 + i] = (float)(P[9 + i] - R[3 * i] * Q[9] - R[3 * i + 1] * Q[10]
                               - R[3 * i + 2] * Q[11]);
    }
    /* the first move: the masses as set (refit included) go back to the
     * order given, from which every move starts */
    if (!s->moving)
        for (int64_t i = 0; i < n; i++)
            s->bfit[s->bsrc[i]] = b->mass[i];
    /* every particle from its rest pose, in the order given: the sort that
     * follows then gives an order that depends only on where they are */
#pragma omp parallel for num_threads(boundary_threads(s)) schedule(static)
    for (int64_t i = 0; i < n; i++) {
        int32_t k = b->body[i];
        double x[3], nr[3];
        if (k >= 0) {
            apply(pose + 12 * k, b->rest + i, n, x);
            rotate(pose + 12 * k, b->rest + 3 * n + i, n, nr);
        }
        for (int c = 0; c < 3; c++) {
            b->pos[c * n + i] = k >= 0 ? (float)x[c] : b->rest[c * n + i];
            b->normal[c * n + i] = k >= 0 ? (float)nr[c] : b->rest[(3 + c) * n + i];
        }
        b->area[i] = b->rest[6 * n + i];
        b->mass[i] = s->bfit[i];
    }
    for (int64_t t = 0; t < b->ntri; t++) {
        int32_t k = b->tri_body[t];
        if (k < 0)
            continue;
        double y[3];
        for (int c = 0; c < 3; c++) {
            apply(pose + 12 * k, b->tri_rest + 9 * t + 3 * c, 1, y);
            for (int a = 0; a < 3; a++)
                b->tri[9 * t + 3 * c + a] = (float)y[a];
        }
        for (int c = 0; c < 7; c++) {
            rotate(pose + 12 * k, b->tri_normal_rest + 21 * t + 3 * c, 1, y);
            for (int a = 0; a < 3; a++)
                b->tri_normal[21 * t + 3 * c + a] = (float)y[a];
        }
    }
    if (grid_sort_boundary(s, b, 1) || surface_set(s, b))
        return 1;
    /* velocities in the new order: the move from the start pose */
#pragma omp parallel for num_threads(boundary_threads(s)) schedule(static)
    for (int64_t i = 0; i < n; i++) {
        const int32_t o = s->bsrc[i], k = b->body[o];
        s->bbody[i] = (float)k;
        double x0[3], x1[3];
        if (k >= 0) {
            apply(prev + 12 * k, b->rest + o, n, x0);
            apply(pose + 12 * k, b->rest + o, n, x1);
        }
        for (int c = 0; c < 3; c++) {
            b->vel[c * n + i] = k >= 0 ? (float)((x1[c] - x0[c]) / dt) : 0.0f;
            if (b->own_vel)
                b->vel[c * n + i] += b->own_vel[c * n + o];
        }
    }
    if (s->model->moved)
        s->model->moved(s);
    s->moving = 1;
    return 0;
}
