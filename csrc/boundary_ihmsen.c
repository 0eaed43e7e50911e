/* boundary_ihmsen.c: the paper's baseline, Ihmsen, Akinci, Gissler, Teschner,
 * "Boundary Handling and Adaptive Time-stepping for PCISPH" (VRIPHYS 2010),
 * as Nie et al. describe it (sections 2 and 5.2).
 *
 * Boundary particles are frozen fluid particles, all of one mass (no
 * weighting), in the density and the pressure force alike; non-penetration
 * comes from direct forcing inside the correction loop. Where the
 * description leaves it open we chose:
 * the mass is m (s_b / d)^2 for a sampling of nominal spacing s_b, i.e. the
 * mass per area of a frozen fluid layer at the fluid spacing d (with the
 * plain fluid mass, a sampling at s_b = 0.75 d reads 12 % too dense next to
 * the wall and the baseline blew up on the CBD scene);
 * a fluid particle whose distance to the nearest boundary particle, along
 * that particle's normal, is below r (its own radius) is moved back out to r
 * along the normal; its velocity loses the component into the solid and the
 * share `friction` of its tangential part. This runs on the predicted
 * positions after each prediction and on the final state after integration.
 * Boundary particles with a zero normal take no part in it (the caller marks
 * so the faces that rest against the container, which fluid cannot reach).
 */
#include <math.h>
#include <omp.h>

#include "internal.h"

/* m (s_b / d)^2, s_b each particle's sampling spacing */
static void ihmsen_masses(weir_sim *s)
{
    const double d = 2.0 * s->prm.particle_radius, m = s->prm.mass;
    const float *spacing = s->bnd.spacing;
    float *mass = s->bnd.mass;
#pragma omp parallel for num_threads(s->threads) schedule(static)
    for (int64_t i = 0; i < s->bnd.n; i++)
        mass[i] = (float)(m * ((double)spacing[i] / d) * ((double)spacing[i] / d));
}

/* Direct forcing of fluid particle i (x, v: (3, n); v may be NULL) by the
 * nearest of its m boundary neighbours nb, places in the halo copies bx
 * and bn (rows hc apart): pushed out to r along that particle's normal,
 * its inward normal velocity removed and its tangential one scaled by keep. */
static void correct_one(float *x, float *v, int64_t n, int64_t i, const float *bx,
                        const float *bn, int64_t hc, const uint16_t *nb, int32_t m, float r,
                        float keep)
{
    float best = INFINITY;
    int32_t kb = -1;
    for (int32_t k = 0; k < m; k++) {
        int32_t j = nb[k];
        float nn = bn[j] * bn[j] + bn[hc + j] * bn[hc + j] + bn[2 * hc + j] * bn[2 * hc + j];
        float dx = x[i] - bx[j], dy = x[n + i] - bx[hc + j], dz = x[2 * n + i] - bx[2 * hc + j];
        float d2 = dx * dx + dy * dy + dz * dz;
        if (nn > 0.5f && d2 < best) {
            best = d2;
            kb = j;
        }
    }
    if (kb < 0)
        return;
    float nrm[3] = {bn[kb], bn[hc + kb], bn[2 * hc + kb]};
    float dist = 0.0f;
    for (int c = 0; c < 3; c++)
        dist += (x[c * n + i] - bx[c * hc + kb]) * nrm[c];
    if (dist >= r)
        return;
    for (int c = 0; c < 3; c++)
        x[c * n + i] += (r - dist) * nrm[c];
    if (!v)
        return;
    float vn = v[i] * nrm[0] + v[n + i] * nrm[1] + v[2 * n + i] * nrm[2];
    float vin = vn < 0.0f ? vn : 0.0f;
    for (int c = 0; c < 3; c++) {
        float tangential = v[c * n + i] - vn * nrm[c];
        v[c * n + i] = keep * tangential + (vn - vin) * nrm[c];
    }
}

/* Ihmsen 2010 direct forcing (see the header): positions x (3, n), and
 * velocities v (3, n) unless NULL, brick by brick. */
static void ihmsen_correct(const weir_sim *s, const weir_particles *p, float *x, float *v)
{
    const int64_t n = p->n, nbd = s->bnd.n, hc = s->bnl.buf_cap;
    const int32_t *off = s->bnl.offsets;
    const uint16_t *idx = s->bnl.indices;
    const float r = (float)s->prm.particle_radius, keep = 1.0f - (float)s->prm.friction;
    const grid_t *g = &s->grid;
#pragma omp parallel num_threads(s->threads)
    {
        /* the halo's boundary positions and normals, rows x, y, z, nx, ny, nz */
        float *bx = s->bnl.buf[omp_get_thread_num()], *bn = bx + 3 * hc;
#pragma omp for schedule(dynamic, 1)
        for (int64_t a = 0; a < g->nact; a++) {
            if (off[g->act_first[a]] == off[g->act_first[a + 1]])
                continue;
            halo_copy(&s->bnl, a, s->bnd.pos, nbd, 3, bx);
            halo_copy(&s->bnl, a, s->bnd.normal, nbd, 3, bn);
            for (int64_t i = g->act_first[a]; i < g->act_first[a + 1]; i++)
                correct_one(x, v, n, i, bx, bn, hc, idx + off[i], off[i + 1] - off[i], r, keep);
        }
    }
}

const boundary_model boundary_ihmsen = {"ihmsen", ihmsen_masses, ihmsen_correct};
