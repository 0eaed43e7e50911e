/* boundary_ihmsen.c: the paper's baseline, Ihmsen, Akinci, Gissler, Teschner,
 * "Boundary Handling and Adaptive Time-stepping for PCISPH", Workshop on
 * Virtual Reality Interaction and Physical Simulation (VRIPHYS) 2010,
 * pp. 79-88, as Nie et al. describe it (sections 2 and 5.2).
 *
 * Boundary particles are frozen fluid particles, whose masses do not depend
 * on how densely their neighbourhood is sampled (no weighting), in the
 * density and the pressure force alike; non-penetration comes from direct
 * forcing inside the correction loop. Where the description leaves it open
 * we chose:
 * the mass is mu A_b, A_b the surface area a particle stands for (the
 * square of its obstacle's nominal spacing, or the mesh's area per vertex
 * for "vertices" sampling: weir.solids), mu the mass per area of a frozen
 * fluid layer of the rest lattice (about m / d^2: boundary.c; the plain
 * fluid mass reads too dense next to a finely sampled solid: docs/method.md);
 * a fluid particle whose distance to the nearest boundary particle, along
 * that particle's normal, is below 2r is moved back out to 2r along the
 * normal (the boundary particles lie r inside the solid's surface, so this
 * keeps the particle's own radius r outside it), but at most r / 10 beyond
 * its distance at the start of the step (a particle beside a sheet's border,
 * level with the sheet, was otherwise moved 2r in one prediction onto a
 * neighbour and blew it out of the liquid: docs/method.md); its velocity
 * loses the component into the solid and the share `friction` of its
 * tangential part.
 * This runs on the predicted positions after each prediction and on the
 * final state after integration.
 */
#include <math.h>
#include <stddef.h>
#include <string.h>

#include "internal.h"

/* mu A_b, A_b each particle's area, mu the sheet's mass per area
 * (boundary.c), times its share inside the container */
static void ihmsen_masses(weir_sim *s)
{
    const double mu = boundary_sheet_mass(s);
    const float *area = s->bnd.area;
    float *mass = s->bnd.mass;
#pragma omp parallel for num_threads(s->threads) schedule(static)
    for (int64_t i = 0; i < s->bnd.n; i++)
        mass[i] = (float)(mu * (double)area[i]) * boundary_face_share(s, i);
}

/* Deforming solids: their particles' masses follow the areas they stand for now. */
static void ihmsen_moved(weir_sim *s)
{
    const weir_boundary *b = &s->bnd;
    if (!b->deforms)
        return;
    const double mu = boundary_sheet_mass(s);
#pragma omp parallel for num_threads(boundary_threads(s)) schedule(static)
    for (int64_t i = 0; i < b->n; i++) {
        const int32_t k = b->body[s->bsrc[i]];
        if (k >= 0 && b->deforms[k])
            b->mass[i] = (float)(mu * (double)b->area[i]) * boundary_face_share(s, i);
    }
}

/* What one direct forcing pass moves: positions x, velocities v (NULL:
 * positions only) of particles that started the step at x0, all (3, n);
 * acc (NULL: none moves) the moving solids' reaction per brick. */
typedef struct {
    const float *x0;
    float *x, *v;
    double *acc;
} forcing;

/* Direct forcing of fluid particle i by the boundary particle it is against
 * (boundary_facing: the two faces of a plate thinner than 2r share one
 * plane, so the nearest may be the far face's): pushed out to 2r along that
 * particle's normal, its inward normal velocity removed and its tangential
 * one scaled by 1 - friction. */
static int correct_one(const weir_sim *s, const weir_particles *p, const void *arg, int64_t a,
                       int64_t i, const float *bx, const float *bn, int64_t hc,
                       const uint16_t *nb, int32_t m)
{
    const forcing *f = arg;
    float *x = f->x, *v = f->v;
    const int64_t n = p->n;
    const float r = (float)(2.0 * s->prm.particle_radius), keep = 1.0f - (float)s->prm.friction;
    int32_t kb = boundary_facing(f->x0, n, i, bx, bn, hc, nb, m, 0.5f * r);
    if (kb < 0)
        return 0;
    /* a moving solid: the start of the step as it carried it, and its velocity */
    float x0[3] = {f->x0[i], f->x0[n + i], f->x0[2 * n + i]}, u[3] = {0.0f, 0.0f, 0.0f};
    int32_t k = -1;
    if (s->moving) {
        int32_t j = halo_source(&s->bnl, a, kb);
        k = particle_mover(s, j);
        if (k >= 0) {
            float y0[3];
            body_carry(s, k, x0, y0);
            memcpy(x0, y0, sizeof(x0));
            for (int c = 0; c < 3; c++)
                u[c] = s->bnd.vel[c * s->bnd.n + j];
        }
    }
    float nrm[3] = {bn[kb], bn[hc + kb], bn[2 * hc + kb]};
    float dist = 0.0f, dist0 = 0.0f;
    for (int c = 0; c < 3; c++) {
        dist += (x[c * n + i] - bx[c * hc + kb]) * nrm[c];
        dist0 += (x0[c] - bx[c * hc + kb]) * nrm[c];
    }
    if (dist >= r)
        return 0;
    /* out to 2r, but at most r / 10 (here 2r / 20) past where the step began */
    float push = r - dist, back = (dist0 > dist ? dist0 - dist : 0.0f) + 0.05f * r;
    push = push < back ? push : back;
    for (int c = 0; c < 3; c++)
        x[c * n + i] += push * nrm[c];
    if (!v)
        return 1;
    /* relative to the solid: the part into it removed, the tangential part scaled */
    float w[3] = {v[i] - u[0], v[n + i] - u[1], v[2 * n + i] - u[2]};
    float vn = w[0] * nrm[0] + w[1] * nrm[1] + w[2] * nrm[2];
    float vin = vn < 0.0f ? vn : 0.0f, dv[3];
    for (int c = 0; c < 3; c++) {
        float tangential = w[c] - vn * nrm[c], was = v[c * n + i];
        v[c * n + i] = u[c] + keep * tangential + (vn - vin) * nrm[c];
        dv[c] = v[c * n + i] - was;
    }
    if (k >= 0 && f->acc) {  /* the solid takes what the particle gained, -m dv / dt */
        double scale = -s->prm.mass / s->prm.time_step;
        add_force(f->acc + 6 * ((int64_t)s->bnd.nbody * a + k), bx[kb], bx[hc + kb],
                  bx[2 * hc + kb], scale * dv[0], scale * dv[1], scale * dv[2]);
    }
    walls_keep_in(s, x, v, n, i);
    return 1;
}

/* Ihmsen 2010 direct forcing (see the header). */
static void ihmsen_correct(const weir_sim *s, const weir_particles *p, const float *x0, float *x,
                           float *v)
{
    const forcing f = {x0, x, v, v && s->moving ? s->body_acc_kept : NULL};
    boundary_each(s, p, correct_one, &f);
}

const boundary_model boundary_ihmsen = {"ihmsen", ihmsen_masses, ihmsen_moved, ihmsen_correct};
