/* boundary.c: solids of any shape as one layer of boundary particles, and
 * the table of boundary models behind one interface (internal.h).
 *
 * Every model shares the sums of pcisph.c: boundary particle k adds
 * m_k W(x*_i - x_k) to the fluid density (Nie et al. eq. (7)) and acts in
 * the pressure force as fluid at the wall pressure p_w (Nie et al. eq. (9)
 * in the symmetric form, pcisph.c). A model decides the masses m_k (set-up,
 * or where solids move) and may correct positions and velocities after the
 * prediction and after the integration (direct forcing). The step picks
 * the model once, never inside a loop.
 *
 * After each step, for every model, surface.c keeps fluid out of the
 * solids' triangles.
 *
 *   boundary_nie.c     the paper's weighted masses, Nie et al. eqs. (5)-(6)
 *   boundary_ihmsen.c  the baseline: frozen fluid particles and direct
 *                      forcing (Ihmsen, Akinci, Gissler, Teschner, VRIPHYS
 *                      2010; the full reference is in that file)
 */
#include <math.h>
#include <string.h>
#include <omp.h>

#include "internal.h"

/* In the order of weir_method (weir.h). */
static const boundary_model *const models[WEIR_METHOD_COUNT] = {
    [WEIR_METHOD_NIE] = &boundary_nie,
    [WEIR_METHOD_IHMSEN] = &boundary_ihmsen,
};

const boundary_model *boundary_model_of(int32_t method)
{
    return method >= 0 && method < WEIR_METHOD_COUNT ? models[method] : NULL;
}

/* mu = m S(d) / I(d): the mass per area of a sampled sheet that reads, at
 * the rest distance d, what the missing layer of the rest lattice reads,
 * S(d) = sum over that layer of W (the lattice continued, no lateral
 * offset, as walls.c's tables), I(d) = the integral of W over the sheet:
 * 2 pi int_0^sqrt(h^2 - d^2) W(sqrt(rho^2 + d^2)) rho drho (midpoint rule).
 * About rho0 d: the lattice and the integral differ (docs/method.md). */
double boundary_sheet_mass(const weir_sim *s)
{
    const double d = 2.0 * s->prm.particle_radius, h = s->ker.h;
    const double top = sqrt(h * h - d * d), dr = top / 4096.0;
    double lattice = 0.0, sheet = 0.0;
    for (int a = -2; a <= 2; a++)
        for (int b = -2; b <= 2; b++)
            lattice += kernel_w(&s->ker, (float)(d * sqrt(a * a + b * b + 1.0)));
    for (int k = 0; k < 4096; k++) {
        double rho = (k + 0.5) * dr;
        sheet += kernel_w(&s->ker, (float)sqrt(rho * rho + d * d)) * rho * dr;
    }
    return s->prm.mass * lattice / (2.0 * WEIR_PI * sheet);
}

float boundary_face_share(const weir_sim *s, int64_t i)
{
    const float on = (float)(WEIR_ON_FACE * s->prm.particle_radius);
    float f = 1.0f;
    for (int k = 0; k < 3; k++) {
        float x = s->bnd.pos[k * s->bnd.n + i];
        if (x - (float)s->prm.box_min[k] < on || (float)s->prm.box_max[k] - x < on)
            f *= 0.5f;
    }
    return f;
}

int boundary_set(weir_sim *s, weir_boundary *b)
{
    if (b->n < 0 || b->n > INT32_MAX - 1
        || (b->n > 0 && (!b->pos || !b->normal || !b->area || !b->mass))) {
        weir_set_error("boundary: %lld particles or NULL arrays", (long long)b->n);
        return 1;
    }
    int64_t before = s->bnd.n;
    s->bnd = *b;
    if (b->n == 0) {
        /* the offsets start zeroed (calloc, pages not yet resident): clear
         * them only if an earlier boundary filled them */
        if (before > 0)
            memset(s->bnl.offsets, 0, sizeof(int32_t) * (s->capacity + 1));
        return 0;
    }
    for (int64_t i = 0; i < b->n; i++)
        if (!(b->area[i] > 0.0f)) {
            weir_set_error("boundary: particle %lld has area %g, must be > 0", (long long)i,
                           (double)b->area[i]);
            return 1;
        }
    if (bodies_set(s, b))
        return 1;
    if (grid_sort_boundary(s, &s->bnd, 0) || surface_set(s, &s->bnd))
        return 1;
    s->model->masses(s);
    return 0;
}

int32_t boundary_facing(const float *x0, int64_t n, int64_t i, const float *bx, const float *bn,
                        int64_t hc, const uint16_t *nb, int32_t m, float r)
{
    float nearest = 9.0f * r * r;  /* farther than 3r: not against a solid */
    for (int32_t k = 0; k < m; k++) {
        int32_t j = nb[k];
        float dx = x0[i] - bx[j], dy = x0[n + i] - bx[hc + j], dz = x0[2 * n + i] - bx[2 * hc + j];
        float d2 = dx * dx + dy * dy + dz * dz;
        if (dx * bn[j] + dy * bn[hc + j] + dz * bn[2 * hc + j] > 0.0f && d2 < nearest)
            nearest = d2;
    }
    if (nearest == 9.0f * r * r)
        return -1;
    const float reach = (sqrtf(nearest) + r) * (sqrtf(nearest) + r);
    float most = 0.0f;
    for (int32_t k = 0; k < m; k++) {
        int32_t j = nb[k];
        float dx = x0[i] - bx[j], dy = x0[n + i] - bx[hc + j], dz = x0[2 * n + i] - bx[2 * hc + j];
        float ahead = dx * bn[j] + dy * bn[hc + j] + dz * bn[2 * hc + j];
        if (dx * dx + dy * dy + dz * dz <= reach && ahead > most)
            most = ahead;
    }
    /* of those as far in front (within r / 20), the nearest */
    float best = INFINITY;
    int32_t kb = -1;
    for (int32_t k = 0; k < m; k++) {
        int32_t j = nb[k];
        float dx = x0[i] - bx[j], dy = x0[n + i] - bx[hc + j], dz = x0[2 * n + i] - bx[2 * hc + j];
        float ahead = dx * bn[j] + dy * bn[hc + j] + dz * bn[2 * hc + j];
        float d2 = dx * dx + dy * dy + dz * dz;
        if (ahead > 0.0f && ahead >= most - 0.05f * r && d2 <= reach && d2 < best) {
            best = d2;
            kb = j;
        }
    }
    return kb;
}

int64_t boundary_each(const weir_sim *s, const weir_particles *p, boundary_visit visit,
                      const void *arg)
{
    const int64_t nbd = s->bnd.n, hc = s->bnl.buf_cap;
    const int32_t *off = s->bnl.offsets;
    const uint16_t *idx = s->bnl.indices;
    const grid_t *g = &s->grid;
    int64_t count = 0;
    if (nbd == 0)
        return 0;
#pragma omp parallel num_threads(s->threads) reduction(+ : count)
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
                count += visit(s, p, arg, a, i, bx, bn, hc, idx + off[i], off[i + 1] - off[i]);
        }
    }
    return count;
}

