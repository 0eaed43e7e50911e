/* halo.c: the halo of each brick that holds fluid, as runs of source
 * particles, and the copies of it the solve reads.
 *
 * A neighbour is stored as its 16-bit place in the halo of its particle's
 * brick (neighbors.c): the brick's own particles, then those of the cells
 * around it within one cell. The solve copies a brick's halo once per loop
 * (halo_copy), about 3.5 particles per particle of the brick, and its sums
 * then read only that copy, which stays in a core's cache where the whole
 * fluid's positions and pressures would not (docs/method.md). The 16-bit
 * indices also halve the lists' memory.
 */
#include <stdlib.h>
#include <string.h>
#include <omp.h>

#include "internal.h"

/* The halo of brick b in a source set sorted by cell (cell ranges in
 * start): the brick's own particles first (one range: its cells have
 * consecutive ranks), then those of the cells around it within one cell, in
 * z, y, x order. Fills hoff[WEIR_HALO_SPAN^3] unless NULL: the halo index of each
 * cell's first particle (cells outside the grid are left unset), and the
 * runs of consecutive source particles into lo, len unless NULL. Returns the
 * halo size; *nruns the number of runs. */
int64_t halo_layout(const grid_t *g, const int32_t *start, int64_t b, int32_t *hoff,
                    int32_t *lo, int32_t *len, int32_t *nruns)
{
    const int32_t *bl = g->brick_lo + 3 * b;
    const int32_t own0 = start[g->brick_rank[b]], own1 = start[g->brick_rank[b + 1]];
    int64_t size = own1 - own0;
    int32_t nr = 0, end = own1;
    if (size > 0) {
        if (lo) {
            lo[0] = own0;
            len[0] = own1 - own0;
        }
        nr = 1;
    }
    for (int lz = 0; lz < WEIR_HALO_SPAN; lz++)
        for (int ly = 0; ly < WEIR_HALO_SPAN; ly++)
            for (int lx = 0; lx < WEIR_HALO_SPAN; lx++) {
                int32_t ix = bl[0] - 1 + lx, iy = bl[1] - 1 + ly, iz = bl[2] - 1 + lz;
                if (ix < 0 || iy < 0 || iz < 0 || ix >= g->dims[0] || iy >= g->dims[1]
                    || iz >= g->dims[2])
                    continue;
                int32_t r = cell_rank(g, ix, iy, iz), j0 = start[r], m = start[r + 1] - j0;
                int slot = (lz * WEIR_HALO_SPAN + ly) * WEIR_HALO_SPAN + lx;
                if (lx >= 1 && lx <= WEIR_BRICK && ly >= 1 && ly <= WEIR_BRICK && lz >= 1
                    && lz <= WEIR_BRICK) {
                    if (hoff)
                        hoff[slot] = j0 - own0;
                    continue;
                }
                if (hoff)
                    hoff[slot] = (int32_t)(size < INT32_MAX ? size : INT32_MAX);
                if (m == 0)
                    continue;
                if (nr > 0 && end == j0) {
                    if (lo)
                        len[nr - 1] += m;
                } else {
                    if (lo) {
                        lo[nr] = j0;
                        len[nr] = m;
                    }
                    nr++;
                }
                end = j0 + m;
                size += m;
            }
    *nruns = nr;
    return size;
}

/* The halo runs of every active brick in a source set (cell ranges in
 * start; the boundary particles if boundary), and each thread's halo copy
 * grown to the largest halo. Returns 1 (error set) if a halo is larger than
 * WEIR_HALO_MAX or memory runs out. */
int halo_plan(weir_sim *s, nlist_t *nl, const int32_t *start, int boundary)
{
    const grid_t *g = &s->grid;
    const int64_t nact = g->nact;
    int64_t big = 0, worst = -1;
#pragma omp parallel for num_threads(s->threads) schedule(static) reduction(max : big)
    for (int64_t a = 0; a < nact; a++) {
        int32_t nr;
        int64_t size = halo_layout(g, start, g->act[a], NULL, NULL, NULL, &nr);
        nl->run_at[a + 1] = nr;
        big = size > big ? size : big;
    }
    if (big > WEIR_HALO_MAX) {
        for (int64_t a = 0; a < nact && worst < 0; a++) {
            int32_t nr;
            if (halo_layout(g, start, g->act[a], NULL, NULL, NULL, &nr) == big)
                worst = g->act[a];
        }
        const int32_t *bl = g->brick_lo + 3 * worst;
        double h = 1.0 / g->inv_cell;
        weir_set_error("%lld %s particles within one cell of the %d^3 cells from (%.4g, "
                       "%.4g, %.4g) m, more than %d: %s", (long long)big,
                       boundary ? "boundary" : "fluid", WEIR_BRICK,
                       g->origin[0] + h * bl[0], g->origin[1] + h * bl[1],
                       g->origin[2] + h * bl[2],
                       WEIR_HALO_MAX,
                       boundary ? "the obstacles there are sampled far too finely; raise "
                                  "their [[obstacle]] spacing"
                                : "the fluid is far too compressed (the simulation blew up, "
                                  "or particles were placed on top of each other); lower "
                                  "time_step or space the particles 2 particle_radius apart");
        return 1;
    }
    nl->run_at[0] = 0;
    for (int64_t a = 0; a < nact; a++)
        nl->run_at[a + 1] += nl->run_at[a];
    if (nl->run_at[nact] > nl->run_cap) {
        int64_t cap = nl->run_at[nact] + nl->run_at[nact] / 4 + 64;
        int32_t *lo = realloc(nl->run_lo, sizeof(int32_t) * cap);
        int32_t *len = lo ? realloc(nl->run_len, sizeof(int32_t) * cap) : NULL;
        if (lo)
            nl->run_lo = lo;
        if (len)
            nl->run_len = len;
        if (!lo || !len) {
            weir_set_error("out of memory for the halos of %lld bricks", (long long)nact);
            return 1;
        }
        nl->run_cap = cap;
    }
#pragma omp parallel for num_threads(s->threads) schedule(static)
    for (int64_t a = 0; a < nact; a++) {
        int32_t nr, q = nl->run_at[a];
        halo_layout(g, start, g->act[a], NULL, nl->run_lo + q, nl->run_len + q, &nr);
    }
    if (big > nl->buf_cap) {
        int64_t cap = big + big / 4 + 64;
        cap = cap < WEIR_HALO_MAX ? cap : WEIR_HALO_MAX;
        for (int t = 0; t < s->threads; t++) {
            float *f = realloc(nl->buf[t], sizeof(float) * WEIR_HALO_ROWS * cap);
            if (!f) {
                weir_set_error("out of memory for the halo copies");
                return 1;
            }
            nl->buf[t] = f;
        }
        nl->buf_cap = cap;
    }
    return 0;
}

/* Copy rows [0, rows) of src (rows stride apart) in active brick a's halo
 * to dst (rows nl->buf_cap apart). */
void halo_copy(const nlist_t *nl, int64_t a, const float *src, int64_t stride, int rows,
               float *dst)
{
    for (int r = 0; r < rows; r++) {
        const float *from = src + r * stride;
        float *to = dst + r * nl->buf_cap;
        for (int32_t q = nl->run_at[a]; q < nl->run_at[a + 1]; q++) {
            memcpy(to, from + nl->run_lo[q], sizeof(float) * nl->run_len[q]);
            to += nl->run_len[q];
        }
    }
}

/* The source index of each place in active brick a's halo. */
void halo_index(const nlist_t *nl, int64_t a, int32_t *global)
{
    for (int32_t q = nl->run_at[a]; q < nl->run_at[a + 1]; q++)
        for (int32_t k = 0; k < nl->run_len[q]; k++)
            *global++ = nl->run_lo[q] + k;
}

int32_t halo_source(const nlist_t *nl, int64_t a, int32_t j)
{
    for (int32_t q = nl->run_at[a]; q < nl->run_at[a + 1]; q++) {
        if (j < nl->run_len[q])
            return nl->run_lo[q] + j;
        j -= nl->run_len[q];
    }
    return -1;
}
