/* surface.c: the solids' triangles, and keeping fluid out of them.
 *
 * The boundary force (Nie et al. eq. (9)) holds fluid under pressure. A
 * splash particle has too few neighbours to be compressed, so the corrected
 * kernel (Nie et al. eqs. (10)-(11)) gives it no pressure and no boundary
 * force stops it: a lone particle touching a sampled plane reads only about
 * rho0. After each step, for every boundary model, a particle that crossed
 * a solid's surface is put back on the side it came from, and one whose
 * centre ended inside, or closer than a tenth of its radius to the surface,
 * is put just outside that, losing its velocity into the solid: the solids'
 * counterpart of the container's clamp (pcisph.c). It stands in only where the boundary
 * force cannot: fluid at rest lies r from the surface, so a particle closer
 * than r but not within a tenth of r is left to the boundary force
 * (docs/method.md says what the alternatives did). The test uses the
 * solids' triangles, not their boundary particles, so it holds at every
 * edge and for every sampling.
 *
 * The triangles are binned into the cells of the simulation grid (cell size
 * h) that their bounding box, grown by 2r, overlaps: a point within 2r of a
 * triangle, and a step shorter than h/2 that crosses it, find it in the
 * cells of the step's end points. Only particles with boundary neighbours
 * (within h of a solid's boundary particles, which lie within 1.5 r of
 * every point of its surface) are tested.
 *
 * Closest point on a triangle: Ericson, "Real-Time Collision Detection",
 * Morgan Kaufmann 2005, section 5.1.5; inside or outside by the
 * angle-weighted pseudo-normal of the face, edge or corner it lies on
 * (Baerentzen, Aanaes, "Signed distance computation using the angle
 * weighted pseudonormal", IEEE Transactions on Visualization and Computer
 * Graphics 11(3), 2005, pp. 243-253). Segment against triangle: Moller,
 * Trumbore, "Fast, minimum storage ray-triangle intersection", Journal of
 * Graphics Tools 2(1), 1997, pp. 21-28.
 */
#include <math.h>
#include <stdlib.h>
#include <string.h>
#include <omp.h>

#include "internal.h"

#define WEIR_SURFACE_GAP 0.1  /* particle radii a centre keeps from a solid's surface */

static inline void sub3(const float *a, const float *b, float *c)
{
    c[0] = a[0] - b[0];
    c[1] = a[1] - b[1];
    c[2] = a[2] - b[2];
}

static inline float dot3(const float *a, const float *b)
{
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
}

static inline void cross3(const float *a, const float *b, float *c)
{
    c[0] = a[1] * b[2] - a[2] * b[1];
    c[1] = a[2] * b[0] - a[0] * b[2];
    c[2] = a[0] * b[1] - a[1] * b[0];
}

/* q = a + t d */
static void along3(const float *a, float t, const float *d, float *q)
{
    for (int k = 0; k < 3; k++)
        q[k] = a[k] + t * d[k];
}

/* The point of triangle (a, b, c) closest to p, into q; returns where it
 * lies: 0 inside, 1-3 at corner a, b, c, 4-6 on edge ab, bc, ca. */
static int closest_on_triangle(const float *p, const float *a, const float *b, const float *c,
                               float *q)
{
    float ab[3], ac[3], ap[3], bp[3], cp[3];
    sub3(b, a, ab);
    sub3(c, a, ac);
    sub3(p, a, ap);
    float d1 = dot3(ab, ap), d2 = dot3(ac, ap);
    if (d1 <= 0.0f && d2 <= 0.0f) {
        memcpy(q, a, 3 * sizeof(float));
        return 1;
    }
    sub3(p, b, bp);
    float d3 = dot3(ab, bp), d4 = dot3(ac, bp);
    if (d3 >= 0.0f && d4 <= d3) {
        memcpy(q, b, 3 * sizeof(float));
        return 2;
    }
    float vc = d1 * d4 - d3 * d2;
    if (vc <= 0.0f && d1 >= 0.0f && d3 <= 0.0f) {
        along3(a, d1 / (d1 - d3), ab, q);
        return 4;
    }
    sub3(p, c, cp);
    float d5 = dot3(ab, cp), d6 = dot3(ac, cp);
    if (d6 >= 0.0f && d5 <= d6) {
        memcpy(q, c, 3 * sizeof(float));
        return 3;
    }
    float vb = d5 * d2 - d1 * d6;
    if (vb <= 0.0f && d2 >= 0.0f && d6 <= 0.0f) {
        along3(a, d2 / (d2 - d6), ac, q);
        return 6;
    }
    float va = d3 * d6 - d5 * d4;
    if (va <= 0.0f && (d4 - d3) >= 0.0f && (d5 - d6) >= 0.0f) {
        float bc[3];
        sub3(c, b, bc);
        along3(b, (d4 - d3) / ((d4 - d3) + (d5 - d6)), bc, q);
        return 5;
    }
    float denom = 1.0f / (va + vb + vc), v = vb * denom, w = vc * denom;
    for (int k = 0; k < 3; k++)
        q[k] = a[k] + ab[k] * v + ac[k] * w;
    return 0;
}

/* Where segment p0 -> p1 enters triangle (a, b, c), as a fraction of it in
 * [0, 1], or -1 if it does not. */
static float segment_hit(const float *p0, const float *p1, const float *a, const float *b,
                         const float *c)
{
    float d[3], e1[3], e2[3], h[3], s[3], q[3];
    sub3(p1, p0, d);
    sub3(b, a, e1);
    sub3(c, a, e2);
    cross3(d, e2, h);
    float det = dot3(e1, h);
    if (fabsf(det) < 1e-20f)
        return -1.0f;
    float inv = 1.0f / det;
    sub3(p0, a, s);
    float u = dot3(s, h) * inv;
    if (u < 0.0f || u > 1.0f)
        return -1.0f;
    cross3(s, e1, q);
    float v = dot3(d, q) * inv;
    if (v < 0.0f || u + v > 1.0f)
        return -1.0f;
    float t = dot3(e2, q) * inv;
    return t >= 0.0f && t <= 1.0f ? t : -1.0f;
}

static inline int64_t cell_of(const grid_t *g, const float *x)
{
    return cell_linear(g, cell_coord(g, x[0], 0), cell_coord(g, x[1], 1), cell_coord(g, x[2], 2));
}

/* Bin triangle t's grown bounding box into the cells: count (fill == NULL)
 * or write its index at the cursors. */
static void bin_triangle(const weir_sim *s, const float *tri, int64_t t, int64_t *count,
                         int32_t *fill)
{
    const grid_t *g = &s->grid;
    const float grow = (float)(2.0 * s->prm.particle_radius);
    int32_t a[3], b[3];
    for (int k = 0; k < 3; k++) {
        const float *v = tri + 9 * t + k;
        a[k] = cell_coord(g, fminf(v[0], fminf(v[3], v[6])) - grow, k);
        b[k] = cell_coord(g, fmaxf(v[0], fmaxf(v[3], v[6])) + grow, k);
    }
    for (int32_t z = a[2]; z <= b[2]; z++)
        for (int32_t y = a[1]; y <= b[1]; y++)
            for (int32_t x = a[0]; x <= b[0]; x++) {
                int64_t c = cell_linear(g, x, y, z);
                if (fill)
                    fill[count[c]++] = (int32_t)t;
                else
                    count[c + 1]++;
            }
}

int surface_set(weir_sim *s, const weir_boundary *b)
{
    if (b->ntri == 0) {
        free(s->tri_start);
        s->tri_start = NULL;
        return 0;
    }
    if (b->ntri < 0 || b->ntri > INT32_MAX || !b->tri || !b->tri_normal || !b->tri_side) {
        weir_set_error("boundary: %lld triangles or NULL arrays", (long long)b->ntri);
        return 1;
    }
    const int64_t cells = s->grid.ncells;
    if (!s->tri_cursor) {
        s->tri_cursor = malloc(sizeof(int64_t) * (size_t)(cells + 1));
        if (!s->tri_cursor) {
            weir_set_error("out of memory for the solids' triangles");
            return 1;
        }
    }
    /* count into the cursors, then lay the runs out in tri_start */
    int64_t *count = s->tri_cursor;
    memset(count, 0, sizeof(int64_t) * (size_t)(cells + 1));
    for (int64_t t = 0; t < b->ntri; t++)
        bin_triangle(s, b->tri, t, count, NULL);
    for (int64_t c = 0; c < cells; c++)
        count[c + 1] += count[c];
    if (count[cells] > s->tri_cap || !s->tri_cells) {
        /* grown by a quarter: a turning solid's entries vary a little from step to step */
        int64_t cap = count[cells] + count[cells] / 4 + 64;
        int32_t *entries = realloc(s->tri_cells, sizeof(int32_t) * (size_t)cap);
        if (!entries) {
            weir_set_error("out of memory for the solids' triangles (%lld cell entries)",
                           (long long)count[cells]);
            return 1;
        }
        s->tri_cells = entries;
        s->tri_cap = cap;
    }
    if (!s->tri_start) {
        s->tri_start = malloc(sizeof(int64_t) * (size_t)(cells + 1));
        if (!s->tri_start) {
            weir_set_error("out of memory for the solids' triangles");
            return 1;
        }
    }
    memcpy(s->tri_start, count, sizeof(int64_t) * (size_t)(cells + 1));
    for (int64_t t = 0; t < b->ntri; t++)
        bin_triangle(s, b->tri, t, count, s->tri_cells);
    return 0;
}

/* Add to u triangle t's own velocity (a deforming solid's, tri_vel) at the
 * point of it nearest p: its corners' velocities, weighted by that point's
 * barycentric coordinates. */
static inline void tri_own_velocity(const weir_sim *s, int64_t t, const float *p, float *u)
{
    const float *a = s->bnd.tri + 9 * t, *va = s->bnd.tri_vel + 9 * t;
    float q[3], e1[3], e2[3], d[3];
    closest_on_triangle(p, a, a + 3, a + 6, q);
    sub3(a + 3, a, e1);
    sub3(a + 6, a, e2);
    sub3(q, a, d);
    float d11 = dot3(e1, e1), d12 = dot3(e1, e2), d22 = dot3(e2, e2);
    float det = d11 * d22 - d12 * d12;
    if (!(det > 0.0f))
        return;
    float wb = (d22 * dot3(d, e1) - d12 * dot3(d, e2)) / det;
    float wc = (d11 * dot3(d, e2) - d12 * dot3(d, e1)) / det, wa = 1.0f - wb - wc;
    for (int c = 0; c < 3; c++)
        u[c] += wa * va[c] + wb * va[3 + c] + wc * va[6 + c];
}

/* Where particle i's step began as triangle t's solid carried it: x0
 * itself for a static solid. */
static inline void start_for(const weir_sim *s, int64_t t, const float *x0, float *y)
{
    int32_t k = tri_mover(s, t);
    if (k >= 0)
        body_carry(s, k, x0, y);
    else
        memcpy(y, x0, 3 * sizeof(float));
    if (k >= 0 && s->bnd.tri_vel) {  /* a deforming solid: x0 moved as the triangle did */
        const float *va = s->bnd.tri_vel + 9 * t, dt = (float)s->prm.time_step / 3.0f;
        for (int c = 0; c < 3; c++)
            y[c] += (va[c] + va[3 + c] + va[6 + c]) * dt;
    }
}

/* The first triangle the step x0 -> x of particle i crosses, among those of
 * the cells of its ends (relative to each triangle's solid, which may have
 * moved: its start carried by that solid): its index, and the fraction of
 * the step at the crossing in *at; -1 if none. */
static int64_t first_crossing(const weir_sim *s, const float *x0, const float *x, float *at)
{
    const float *tri = s->bnd.tri;
    const int64_t cells[2] = {cell_of(&s->grid, x0), cell_of(&s->grid, x)};
    int64_t best = -1;
    float first = 2.0f;
    for (int e = 0; e < 2 && !(e == 1 && cells[1] == cells[0]); e++)
        for (int64_t k = s->tri_start[cells[e]]; k < s->tri_start[cells[e] + 1]; k++) {
            int64_t t = s->tri_cells[k];
            float y0[3];
            start_for(s, t, x0, y0);
            float f = segment_hit(y0, x, tri + 9 * t, tri + 9 * t + 3, tri + 9 * t + 6);
            if (f >= 0.0f && f < first) {
                first = f;
                best = t;
            }
        }
    *at = first;
    return best;
}

/* The surface point nearest to x within the triangles of its cell: into q,
 * its pseudo-normal (the face's, the edge's or the corner's, which tells
 * inside from outside also beside edges and corners) into nq; returns its
 * triangle's index (-1 if none within 2r). */
static int64_t nearest_surface(const weir_sim *s, const float *x, float *q, float *nq)
{
    const float *tri = s->bnd.tri;
    const int64_t c = cell_of(&s->grid, x);
    const float reach = (float)(2.0 * s->prm.particle_radius);
    float best = reach * reach;
    int64_t found = -1;
    for (int64_t k = s->tri_start[c]; k < s->tri_start[c + 1]; k++) {
        int64_t t = s->tri_cells[k];
        float p[3], d[3];
        int where = closest_on_triangle(x, tri + 9 * t, tri + 9 * t + 3, tri + 9 * t + 6, p);
        sub3(x, p, d);
        float d2 = dot3(d, d);
        if (d2 < best) {
            best = d2;
            found = t;
            memcpy(q, p, 3 * sizeof(float));
            memcpy(nq, s->bnd.tri_normal + 21 * t + 3 * where, 3 * sizeof(float));
        }
    }
    return found;
}

/* Remove the velocity of particle i (v: (3, n)) along -n relative to
 * triangle t's solid, whose point q moves with it; a moving solid takes
 * the reaction, -m dv / dt at q, into acc (its brick's rows). */
static inline void stop_into(const weir_sim *s, int64_t t, const float *q, float *v, int64_t n,
                             int64_t i, const float *nrm, double *acc)
{
    float u[3] = {0.0f, 0.0f, 0.0f};
    int32_t k = tri_mover(s, t);
    if (k >= 0)
        body_velocity(s, k, q, u);
    if (k >= 0 && s->bnd.tri_vel)
        tri_own_velocity(s, t, q, u);
    float vn = (v[i] - u[0]) * nrm[0] + (v[n + i] - u[1]) * nrm[1] + (v[2 * n + i] - u[2]) * nrm[2];
    if (vn >= 0.0f)
        return;
    for (int c = 0; c < 3; c++)
        v[c * n + i] -= vn * nrm[c];
    if (k >= 0) {
        double f = s->prm.mass / s->prm.time_step * vn;
        add_force(acc + 6 * k, q[0], q[1], q[2], f * nrm[0], f * nrm[1], f * nrm[2]);
    }
}

/* Keep particle i (positions x, velocities v, (3, n); it started at x0)
 * outside the solids, its centre WEIR_SURFACE_GAP r from them; 1 if it was
 * moved. */
static int keep_out_one(const weir_sim *s, const float *x0s, float *xs, float *v, int64_t n,
                        int64_t i, double *acc)
{
    const float r = (float)(WEIR_SURFACE_GAP * s->prm.particle_radius), out = 1.02f * r;
    const float *nrms = s->bnd.tri_normal;
    const int32_t *two_sided = s->bnd.tri_side;
    float x0[3] = {x0s[i], x0s[n + i], x0s[2 * n + i]}, x[3] = {xs[i], xs[n + i], xs[2 * n + i]};
    int moved = 0;
    float at;
    int64_t t = first_crossing(s, x0, x, &at);
    if (t >= 0) {  /* crossed: back on the side it came from */
        float nrm[3] = {nrms[21 * t], nrms[21 * t + 1], nrms[21 * t + 2]}, d[3], y0[3];
        start_for(s, t, x0, y0);
        sub3(y0, x, d);
        if (dot3(d, nrm) < 0.0f)
            for (int c = 0; c < 3; c++)
                nrm[c] = -nrm[c];
        for (int c = 0; c < 3; c++)
            x[c] = y0[c] + at * (x[c] - y0[c]) + out * nrm[c];
        stop_into(s, t, x, v, n, i, nrm, acc);
        moved = 1;
    }
    float q[3] = {0.0f, 0.0f, 0.0f}, nrm[3];
    t = nearest_surface(s, x, q, nrm);
    if (t >= 0) {
        float d[3];
        sub3(x, q, d);
        if (two_sided[t]) {  /* an open sheet: the side the particle came from */
            float d0[3], y0[3];
            start_for(s, t, x0, y0);
            sub3(y0, q, d0);
            if (dot3(d0, nrm) < 0.0f)
                for (int c = 0; c < 3; c++)
                    nrm[c] = -nrm[c];
        }
        float dist = sqrtf(dot3(d, d)), side = dot3(d, nrm);
        /* an open border's pseudo-normal is zero: beside it there is no inside */
        const int rim = nrm[0] == 0.0f && nrm[1] == 0.0f && nrm[2] == 0.0f;
        if (side < 0.0f || dist < r) {  /* inside, or overlapping the surface */
            float dir[3];
            for (int c = 0; c < 3; c++)
                dir[c] = ((side > 0.0f || rim) && dist > 1e-6f * r) ? d[c] / dist : nrm[c];
            for (int c = 0; c < 3; c++)
                x[c] = q[c] + out * dir[c];
            stop_into(s, t, q, v, n, i, dir, acc);
            moved = 1;
        }
    }
    if (moved) {
        for (int c = 0; c < 3; c++)
            xs[c * n + i] = x[c];
        walls_keep_in(s, xs, v, n, i);
    }
    return moved;
}

int64_t surface_keep_out(const weir_sim *s, const weir_particles *p, const float *x0)
{
    if (!s->tri_start)
        return 0;
    const int64_t n = p->n;
    const int32_t *boff = s->bnl.offsets, *first = s->grid.act_first;
    int64_t moved = 0;
    /* by brick, so that the moving solids' reactions add up in brick order */
#pragma omp parallel for num_threads(s->threads) schedule(dynamic, 1) reduction(+ : moved)
    for (int64_t a = 0; a < s->grid.nact; a++) {
        double *acc = s->moving ? s->body_acc_kept + 6 * (int64_t)s->bnd.nbody * a : NULL;
        for (int64_t i = first[a]; i < first[a + 1]; i++)
            if (boff[i + 1] > boff[i])
                moved += keep_out_one(s, x0, p->pos, p->vel, n, i, acc);
    }
    return moved;
}
