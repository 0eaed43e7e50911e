/* grid.c: uniform grid with cell size h, z-order (Morton) sort, neighbour lists.
 *
 * Paper section 5.1 (after Ihmsen et al. 2011): particles are sorted by the
 * z-order index of their cell every step, and the permutation is applied to
 * every per-particle array, so neighbours sit close in memory. The cells are
 * ranked by their Morton code once; each step is then a stable counting sort
 * over the ranks (count, prefix sum, fill), which also yields each cell's
 * range of particles. Each thread counts and fills its own contiguous chunk
 * of particles with its own cursors, so the sort is parallel, stable and the
 * same for every thread count. The neighbour list (CSR, self excluded) is built from
 * the positions at the start of the step and reused by all PCISPH iterations,
 * as the paper does (section 4.1). It is built in one pass: the particles of
 * a cell share one gathered copy of the candidates in the 27 cells around
 * it, tested in a vectorised loop, and each thread writes its chunk's lists
 * into its own segment of the index array; the segments are then closed up.
 *
 * Bricks: aligned blocks of 4 x 4 x 4 cells, whose cells have consecutive
 * ranks, so a brick's particles are consecutive too. A neighbour is stored
 * as its 16-bit place in the halo of its particle's brick (the brick's
 * particles, then those of the cells around it). The solve copies a brick's
 * halo once per loop, about 3.5 particles per particle of the brick, and
 * its sums then read only that copy: at 1M particles the positions and
 * pressures (16 MB) no longer fit in a core's cache, and gathers from the
 * copy cost what gathers at 50K do. The lists take half the memory.
 */
#include <math.h>
#include <stdlib.h>
#include <string.h>
#include <omp.h>

#include "internal.h"

/* Spread the low 21 bits of v so that two zero bits separate each. */
static uint64_t spread3(uint64_t v)
{
    v &= 0x1fffff;
    v = (v | v << 32) & 0x1f00000000ffffULL;
    v = (v | v << 16) & 0x1f0000ff0000ffULL;
    v = (v | v << 8) & 0x100f00f00f00f00fULL;
    v = (v | v << 4) & 0x10c30c30c30c30c3ULL;
    v = (v | v << 2) & 0x1249249249249249ULL;
    return v;
}

typedef struct {
    uint64_t code;
    int64_t cell;
} cell_code;

static int cmp_code(const void *a, const void *b)
{
    uint64_t x = ((const cell_code *)a)->code, y = ((const cell_code *)b)->code;
    return (x > y) - (x < y);
}

/* The cell coordinates of linear cell index c. */
static inline void cell_xyz(const grid_t *g, int64_t c, int32_t xyz[3])
{
    xyz[0] = (int32_t)(c % g->dims[0]);
    xyz[1] = (int32_t)((c / g->dims[0]) % g->dims[1]);
    xyz[2] = (int32_t)(c / ((int64_t)g->dims[0] * g->dims[1]));
}

int grid_init(weir_sim *s)
{
    grid_t *g = &s->grid;
    double h = 4.0 * s->prm.particle_radius;
    g->ncells = 1;
    for (int k = 0; k < 3; k++) {
        double ext = s->prm.box_max[k] - s->prm.box_min[k];
        g->dims[k] = (int32_t)(ext / h) + 1;
        g->origin[k] = (float)s->prm.box_min[k];
        g->ncells *= g->dims[k];
    }
    g->inv_cell = (float)(1.0 / h);
    if (g->ncells > INT32_MAX - 1 || g->dims[0] > (1 << 21) || g->dims[1] > (1 << 21)
        || g->dims[2] > (1 << 21)) {
        weir_set_error("container of %d x %d x %d cells is too large for particle radius %g",
                       g->dims[0], g->dims[1], g->dims[2], s->prm.particle_radius);
        return 1;
    }
    int64_t n = s->capacity > 0 ? s->capacity : 1;
    g->rank = malloc(sizeof(int32_t) * g->ncells);
    g->count = malloc(sizeof(int32_t) * g->ncells * s->threads);
    g->start = malloc(sizeof(int32_t) * (g->ncells + 1));
    g->key = malloc(sizeof(int32_t) * n);
    g->perm = malloc(sizeof(int32_t) * n);
    cell_code *cc = malloc(sizeof(cell_code) * g->ncells);
    if (!g->rank || !g->count || !g->start || !g->key || !g->perm || !cc) {
        free(cc);
        weir_set_error("out of memory for a grid of %lld cells and %lld particles",
                       (long long)g->ncells, (long long)n);
        return 1;
    }
    for (int64_t c = 0; c < g->ncells; c++) {
        int32_t i[3];
        cell_xyz(g, c, i);
        cc[c].code = spread3(i[0]) | spread3(i[1]) << 1 | spread3(i[2]) << 2;
        cc[c].cell = c;
    }
    qsort(cc, g->ncells, sizeof(cell_code), cmp_code);
    for (int64_t r = 0; r < g->ncells; r++)
        g->rank[cc[r].cell] = (int32_t)r;
    /* a brick's cells share the code's high bits: consecutive ranks */
    const int shift = 3 * __builtin_ctz(WEIR_BRICK);
    g->nbricks = 0;
    for (int64_t r = 0; r < g->ncells; r++)
        g->nbricks += r == 0 || cc[r].code >> shift != cc[r - 1].code >> shift;
    g->brick_rank = malloc(sizeof(int32_t) * (g->nbricks + 1));
    g->brick_lo = malloc(sizeof(int32_t) * 3 * g->nbricks);
    g->act = malloc(sizeof(int32_t) * g->nbricks);
    g->act_first = malloc(sizeof(int32_t) * (g->nbricks + 1));
    if (!g->brick_rank || !g->brick_lo || !g->act || !g->act_first) {
        free(cc);
        weir_set_error("out of memory for a grid of %lld cells", (long long)g->ncells);
        return 1;
    }
    for (int64_t r = 0, b = 0; r < g->ncells; r++) {
        if (r > 0 && cc[r].code >> shift == cc[r - 1].code >> shift)
            continue;
        int32_t *lo = g->brick_lo + 3 * b;
        cell_xyz(g, cc[r].cell, lo);
        for (int k = 0; k < 3; k++)
            lo[k] &= ~(WEIR_BRICK - 1);
        g->brick_rank[b++] = (int32_t)r;
    }
    g->brick_rank[g->nbricks] = (int32_t)g->ncells;
    free(cc);
    return 0;
}

void grid_free(grid_t *g)
{
    free(g->rank);
    free(g->count);
    free(g->start);
    free(g->key);
    free(g->perm);
    free(g->brick_rank);
    free(g->brick_lo);
    free(g->act);
    free(g->act_first);
}

/* Gather src[perm[k]] into tmp, then copy back: applies the sort to one row. */
static void permute_f(const int32_t *perm, float *a, float *tmp, int64_t n, int threads)
{
#pragma omp parallel for num_threads(threads) schedule(static)
    for (int64_t k = 0; k < n; k++)
        tmp[k] = a[perm[k]];
    memcpy(a, tmp, sizeof(float) * n);
}

/* Stable counting sort of key[0..n) into perm; start[c] = first slot of
 * rank c. Thread t owns particles [n t / T, n (t + 1) / T) and the cursor
 * row count[t]: rank c's slots go to thread 0's particles first, then 1's. */
static void counting_sort(grid_t *g, const int32_t *key, int64_t n, int32_t *perm,
                          int32_t *start, int threads)
{
    const int64_t nc = g->ncells;
#pragma omp parallel num_threads(threads)
    {
        int t = omp_get_thread_num(), T = omp_get_num_threads();
        int32_t *cnt = g->count + t * nc;
        int64_t lo = n * t / T, hi = n * (t + 1) / T;
        memset(cnt, 0, sizeof(int32_t) * nc);
        for (int64_t i = lo; i < hi; i++)
            cnt[key[i]]++;
#pragma omp barrier
#pragma omp single
        {
            int32_t run = 0;
            for (int64_t c = 0; c < nc; c++) {
                start[c] = run;
                for (int u = 0; u < T; u++) {
                    int32_t k = g->count[u * nc + c];
                    g->count[u * nc + c] = run;
                    run += k;
                }
            }
            start[nc] = run;
        }
        for (int64_t i = lo; i < hi; i++)
            perm[cnt[key[i]]++] = (int32_t)i;
    }
}

static void cell_keys(const grid_t *g, const float *x, const float *y, const float *z,
                      int64_t n, int32_t *key, int threads)
{
#pragma omp parallel for num_threads(threads) schedule(static)
    for (int64_t i = 0; i < n; i++)
        key[i] = g->rank[cell_linear(g, cell_coord(g, x[i], 0), cell_coord(g, y[i], 1),
                                     cell_coord(g, z[i], 2))];
}

void grid_sort(weir_sim *s, weir_particles *p)
{
    grid_t *g = &s->grid;
    int64_t n = p->n;
    const float *x = p->pos, *y = p->pos + n, *z = p->pos + 2 * n;
    cell_keys(g, x, y, z, n, g->key, s->threads);
    counting_sort(g, g->key, n, g->perm, g->start, s->threads);

    /* Apply the permutation to every row in one gather and one copy back,
     * through the scratch rows (pred, acc_ext, acc_p: rewritten later in the
     * step) and the keys (done with): two parallel loops, not one per row. */
    const int32_t *perm = g->perm;
    float *pos = p->pos, *vel = p->vel, *rho = p->density, *pr = p->pressure;
    float *tpos = p->pred, *tvel = p->acc_ext, *trho = p->acc_p, *tpr = p->acc_p + n;
    int32_t *id = p->id, *tid = g->key;
#pragma omp parallel num_threads(s->threads)
    {
#pragma omp for schedule(static)
        for (int64_t k = 0; k < n; k++) {
            int64_t j = perm[k];
            for (int c = 0; c < 3; c++) {
                tpos[c * n + k] = pos[c * n + j];
                tvel[c * n + k] = vel[c * n + j];
            }
            trho[k] = rho[j];
            tpr[k] = pr[j];
            tid[k] = id[j];
        }
#pragma omp for schedule(static)
        for (int64_t k = 0; k < n; k++) {
            for (int c = 0; c < 3; c++) {
                pos[c * n + k] = tpos[c * n + k];
                vel[c * n + k] = tvel[c * n + k];
            }
            rho[k] = trho[k];
            pr[k] = tpr[k];
            id[k] = tid[k];
        }
    }
}

static inline int32_t cell_rank(const grid_t *g, int32_t ix, int32_t iy, int32_t iz)
{
    return g->rank[cell_linear(g, ix, iy, iz)];
}

#define HALO (WEIR_BRICK + 2)   /* cells per axis of a brick's halo */

/* The halo of brick b in a source set sorted by cell (cell ranges in
 * start): the brick's own particles first (one range: its cells have
 * consecutive ranks), then those of the cells around it within one cell, in
 * z, y, x order. Fills hoff[HALO^3] unless NULL: the halo index of each
 * cell's first particle (cells outside the grid are left unset), and the
 * runs of consecutive source particles into lo, len unless NULL. Returns the
 * halo size; *nruns the number of runs. */
static int64_t halo_layout(const grid_t *g, const int32_t *start, int64_t b, int32_t *hoff,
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
    for (int lz = 0; lz < HALO; lz++)
        for (int ly = 0; ly < HALO; ly++)
            for (int lx = 0; lx < HALO; lx++) {
                int32_t ix = bl[0] - 1 + lx, iy = bl[1] - 1 + ly, iz = bl[2] - 1 + lz;
                if (ix < 0 || iy < 0 || iz < 0 || ix >= g->dims[0] || iy >= g->dims[1]
                    || iz >= g->dims[2])
                    continue;
                int32_t r = cell_rank(g, ix, iy, iz), j0 = start[r], m = start[r + 1] - j0;
                int slot = (lz * HALO + ly) * HALO + lx;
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

/* The bricks that hold fluid this step, in z-order, and their first particles. */
static void active_bricks(grid_t *g, int64_t n)
{
    int64_t a = 0;
    for (int64_t b = 0; b < g->nbricks; b++) {
        int32_t first = g->start[g->brick_rank[b]];
        if (g->start[g->brick_rank[b + 1]] > first) {
            g->act[a] = (int32_t)b;
            g->act_first[a++] = first;
        }
    }
    g->act_first[a] = (int32_t)n;
    g->nact = a;
}

/* The halo runs of every active brick in a source set (cell ranges in
 * start; the boundary particles if boundary), and each thread's halo copy
 * grown to the largest halo. Returns 1 (error set) if a halo is larger than
 * WEIR_HALO_MAX or memory runs out. */
static int plan_halos(weir_sim *s, nlist_t *nl, const int32_t *start, int boundary)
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

/* Gather into c the particles of src (sorted by cell, cell ranges in start)
 * in the 3 x 3 x 3 cells around cell (cx, cy, cz), in z, y, x order of the
 * cells: the candidates shared by all the particles of that cell, with
 * their places in the halo of the brick whose lowest cell is bc (the halo
 * starts one cell lower; hoff: its cells' first places). Returns their
 * number, or -1 if the buffer could not grow. */
static int64_t gather_cells(const grid_t *g, const int32_t *start, const float *sx,
                            const float *sy, const float *sz, int32_t cx, int32_t cy,
                            int32_t cz, const int32_t *bc, const int32_t *hoff, cand_t *c)
{
    int32_t x0 = cx > 0 ? cx - 1 : 0, x1 = cx + 1 < g->dims[0] ? cx + 1 : cx;
    int32_t y0 = cy > 0 ? cy - 1 : 0, y1 = cy + 1 < g->dims[1] ? cy + 1 : cy;
    int32_t z0 = cz > 0 ? cz - 1 : 0, z1 = cz + 1 < g->dims[2] ? cz + 1 : cz;
    int32_t lo[27], hi[27], at[27];
    int nr = 0;
    int64_t m = 0;
    for (int32_t iz = z0; iz <= z1; iz++)
        for (int32_t iy = y0; iy <= y1; iy++)
            for (int32_t ix = x0; ix <= x1; ix++) {
                int32_t r = cell_rank(g, ix, iy, iz);
                lo[nr] = start[r];
                hi[nr] = start[r + 1];
                at[nr] = hoff[((iz - bc[2] + 1) * HALO + iy - bc[1] + 1) * HALO + ix - bc[0] + 1];
                m += hi[nr] - lo[nr];
                nr++;
            }
    if (m > c->cap) {
        int64_t cap = m + m / 2 + 256;
        float *f = realloc(c->x, sizeof(float) * 3 * cap);
        int32_t *j = f ? realloc(c->j, sizeof(int32_t) * 2 * cap) : NULL;
        if (f)
            c->x = f;
        if (j)
            c->j = j;
        if (!f || !j)
            return -1;
        c->cap = cap;
    }
    float *x = c->x, *y = x + c->cap, *z = y + c->cap;
    int32_t *idx = c->j;
    int64_t k = 0;
    for (int q = 0; q < nr; q++)
        for (int32_t j = lo[q]; j < hi[q]; j++, k++) {
            x[k] = sx[j];
            y[k] = sy[j];
            z[k] = sz[j];
            idx[k] = at[q] + (j - lo[q]);
        }
    return m;
}

/* Write the candidates j != skip of c (m of them) with |x - x_j| < h to
 * out[0..room); returns their count. Distances go to a hit mask in a loop
 * the compiler vectorises; if all m fit in the room the mask is compacted
 * branch-free (every candidate stored, the cursor moves on a hit), else hits
 * past the room are counted, not stored, and *over is set. */
static inline int64_t select_near(const cand_t *c, int64_t m, float xi, float yi, float zi,
                                  int32_t skip, float h2, uint16_t *out, int64_t room, int *over)
{
    const float *restrict x = c->x, *restrict y = x + c->cap, *restrict z = y + c->cap;
    const int32_t *restrict idx = c->j;
    int32_t *restrict hit = c->j + c->cap;
    for (int64_t k = 0; k < m; k++) {
        float dx = xi - x[k], dy = yi - y[k], dz = zi - z[k];
        hit[k] = (dx * dx + dy * dy + dz * dz < h2) & (idx[k] != skip);
    }
    int64_t count = 0;
    if (m <= room) {
        for (int64_t k = 0; k < m; k++) {
            out[count] = (uint16_t)idx[k];
            count += hit[k];
        }
        return count;
    }
    for (int64_t k = 0; k < m; k++)
        if (hit[k]) {
            if (count < room)
                out[count] = (uint16_t)idx[k];
            else
                *over = 1;
            count++;
        }
    return count;
}

/* The source particles (sorted by cell, ranges in start) in the 27 cells
 * around point x: up to 27 ranges [lo[k], hi[k]); returns their number. */
int grid_cell_ranges(const grid_t *g, const int32_t *start, const float x[3], int32_t lo[27],
                     int32_t hi[27])
{
    int32_t cx = cell_coord(g, x[0], 0), cy = cell_coord(g, x[1], 1), cz = cell_coord(g, x[2], 2);
    int m = 0;
    for (int32_t iz = cz - 1; iz <= cz + 1; iz++)
        for (int32_t iy = cy - 1; iy <= cy + 1; iy++)
            for (int32_t ix = cx - 1; ix <= cx + 1; ix++) {
                if (ix < 0 || iy < 0 || iz < 0 || ix >= g->dims[0] || iy >= g->dims[1]
                    || iz >= g->dims[2])
                    continue;
                int32_t r = cell_rank(g, ix, iy, iz);
                if (start[r + 1] > start[r]) {
                    lo[m] = start[r];
                    hi[m++] = start[r + 1];
                }
            }
    return m;
}

/* The active brick holding fluid particle i. */
static int64_t brick_of(const grid_t *g, int64_t i)
{
    int64_t a = 0, b = g->nact;     /* act_first[a] <= i < act_first[b] */
    while (b - a > 1) {
        int64_t m = (a + b) / 2;
        if (g->act_first[m] <= i)
            a = m;
        else
            b = m;
    }
    return a;
}

/* One pass over the fluid: thread t scans its chunk of particles
 * [n t / T, n (t + 1) / T) and writes their lists one after the other into
 * its own segment of the index array, [base[t], base[t] + room[t]), with
 * off[i + 1] the end of particle i's list there. The particles of one cell
 * (consecutive, as sorted) share one gathered set of candidates; their
 * neighbours are written as places in their brick's halo. Fills used[t]
 * (the pairs of chunk t, also when they did not fit) and returns 1 if any
 * did not fit, -1 when out of memory. */
static int fill_pass(weir_sim *s, const weir_particles *p, nlist_t *nl, const int32_t *start,
                     const float *src, int64_t nsrc, int self, int T)
{
    const grid_t *g = &s->grid;
    const int64_t n = p->n;
    const float *x = p->pos, *y = p->pos + n, *z = p->pos + 2 * n;
    const float *sx = src, *sy = src + nsrc, *sz = src + 2 * nsrc;
    const float h2 = s->ker.h2;
    const int32_t *fstart = g->start;
    int32_t *off = nl->offsets;
    uint16_t *idx = nl->indices;
    int over_any = 0, oom = 0;
#pragma omp parallel num_threads(T) reduction(| : over_any, oom)
    {
        int t = omp_get_thread_num();
        cand_t *c = &s->cand[t];
        int64_t lo = n * t / T, hi = n * (t + 1) / T;
        int64_t pos = nl->base[t], end = nl->base[t] + nl->room[t];
        int64_t a = lo < hi ? brick_of(g, lo) : 0;
        int32_t hoff[HALO * HALO * HALO], nr;
        int over = 0;
        for (int64_t i = lo; i < hi && !oom; a++) {
            const int64_t b = g->act[a];
            const int32_t *bc = g->brick_lo + 3 * b;
            halo_layout(g, start, b, hoff, NULL, NULL, &nr);
            const int64_t first = g->act_first[a], last = g->act_first[a + 1];
            while (i < hi && i < last) {
                /* the run of particles that share i's cell */
                int32_t cx = cell_coord(g, x[i], 0), cy = cell_coord(g, y[i], 1),
                        cz = cell_coord(g, z[i], 2);
                int64_t run_end = fstart[cell_rank(g, cx, cy, cz) + 1];
                run_end = run_end < hi ? run_end : hi;
                int64_t m = gather_cells(g, start, sx, sy, sz, cx, cy, cz, bc, hoff, c);
                if (m < 0) {
                    oom = 1;
                    break;
                }
                for (; i < run_end; i++) {
                    int64_t room = end - pos > 0 ? end - pos : 0;
                    pos += select_near(c, m, x[i], y[i], z[i], self ? (int32_t)(i - first) : -1,
                                       h2, idx + (room > 0 ? pos : 0), room, &over);
                    off[i + 1] = (int32_t)(pos < INT32_MAX ? pos : INT32_MAX);
                }
            }
        }
        nl->used[t] = pos - nl->base[t];
        over_any |= over;
    }
    if (oom) {
        weir_set_error("out of memory for the neighbour search's candidate buffers");
        return -1;
    }
    return over_any;
}

/* One segment of the index array per thread: each starts where its chunk's
 * lists ended up at the last build plus 1/32 of head room, so closing the
 * segments up moves little and touches few pages beyond the lists; the last
 * thread gets the rest of the array. Equal shares before the first build. */
static void split_segments(nlist_t *nl, int T)
{
    int64_t total = 0, base = 0;
    for (int t = 0; t < T; t++)
        total += nl->used[t];
    for (int t = 0; t < T; t++) {
        int64_t room = total > 0 ? nl->used[t] + nl->used[t] / 32 + 1024 : nl->cap / T;
        nl->base[t] = base;
        nl->room[t] = t == T - 1 || base + room > nl->cap ? nl->cap - base : room;
        base += nl->room[t];
    }
}

/* Move thread segment indices[dst + d, dst + d + len) down to [dst, dst + len)
 * and shift the offsets of its particles [lo, hi) to match, with T threads.
 * Thread u writes the part [a_u, a_(u+1)) of the destination and reads d
 * further on; what it reads from a later part (which that part's thread
 * may overwrite) it copies to its own scratch first, and after a barrier
 * each part is moved within itself. Serial, this move took about 1 % of a
 * 2-thread step at 50K particles. With serial set (the first build, whose
 * equal shares leave shifts of several bytes per particle) it is moved by
 * one thread, once, without scratch. Returns 1 when out of memory. */
static int shift_left(nlist_t *nl, int64_t dst, int64_t len, int64_t d, int64_t lo, int64_t hi,
                      int T, int serial)
{
    int64_t part = (len + T - 1) / T, keep_n = part < d ? part : d;
    int64_t need = serial ? 0 : (T - 1) * keep_n;  /* the last part reads no later one */
    if (need > nl->spill_cap) {
        uint16_t *sp = realloc(nl->spill, sizeof(uint16_t) * need);
        if (!sp) {
            weir_set_error("out of memory closing up the neighbour lists");
            return 1;
        }
        nl->spill = sp;
        nl->spill_cap = need;
    }
    uint16_t *a = nl->indices + dst;
    int32_t *off = nl->offsets;
    const int64_t span = serial ? 0 : len;   /* what the parts below move */
#pragma omp parallel num_threads(T)
    {
        int u = omp_get_thread_num();
        if (serial) {
#pragma omp single
            memmove(a, a + d, sizeof(uint16_t) * len);
        }
        int64_t a0 = u * part < span ? u * part : span, a1 = a0 + part < span ? a0 + part : span;
        /* reads at [a0 + d, a1 + d); those in [a1, span) are later parts' */
        int64_t s0 = a0 + d > a1 ? a0 + d : a1, s1 = a1 + d < span ? a1 + d : span;
        uint16_t *keep = nl->spill ? nl->spill + u * keep_n : NULL;
        if (s1 > s0)
            memcpy(keep, a + s0, sizeof(uint16_t) * (s1 - s0));
#pragma omp barrier
        if (a1 - d > a0)
            memmove(a + a0, a + a0 + d, sizeof(uint16_t) * (a1 - d - a0));
        if (s1 > s0)
            memcpy(a + s0 - d, keep, sizeof(uint16_t) * (s1 - s0));
        int64_t r0 = s1 > a0 + d ? s1 : a0 + d;     /* reads beyond span: no one writes there */
        if (a1 + d > r0)
            memcpy(a + r0 - d, a + r0, sizeof(uint16_t) * (a1 + d - r0));
#pragma omp for schedule(static)
        for (int64_t i = lo; i < hi; i++)
            off[i + 1] -= (int32_t)d;
    }
    return 0;
}

/* Build the CSR list of the neighbours in src (nsrc particles, cell ranges
 * in start) of each fluid particle; self excluded when src is the fluid.
 * One scan per particle: each thread fills its own segment (fill_pass), then
 * the segments are moved together and the offsets shifted to match. A
 * segment too small for its chunk (the fluid got denser than at the last
 * step) makes the array grow and the pass run again. The lists are the same
 * for every thread count. */
static int build_list(weir_sim *s, const weir_particles *p, nlist_t *nl, const int32_t *start,
                      const float *src, int64_t nsrc, int self)
{
    const int64_t n = p->n;
    const int T = s->threads;
    int32_t *off = nl->offsets;
    off[0] = 0;
    int64_t before = 0;
    for (int t = 0; t < T; t++)
        before += nl->used[t];
    const int first = before == 0;   /* equal shares: long shifts, moved serially */
    split_segments(nl, T);
    int status = fill_pass(s, p, nl, start, src, nsrc, self, T);
    if (status < 0)
        return 1;
    if (status) {
        int64_t total = 0;
        for (int t = 0; t < T; t++)
            total += nl->used[t];
        if (total > INT32_MAX) {
            weir_set_error("more than 2^31 neighbour pairs (%lld particles): the fluid is "
                           "far too compressed or too large", (long long)n);
            return 1;
        }
        if (total + total / 32 + 1024 * T > nl->cap) {  /* what split_segments gives out */
            int64_t cap = total + total / 4 + 1024 * T;
            cap = cap < INT32_MAX ? cap : INT32_MAX;
            uint16_t *idx = realloc(nl->indices, sizeof(uint16_t) * (cap + 8));
            if (!idx) {
                weir_set_error("out of memory for %lld neighbour pairs", (long long)total);
                return 1;
            }
            nl->indices = idx;
            nl->cap = cap;
        }
        split_segments(nl, T);
        status = fill_pass(s, p, nl, start, src, nsrc, self, T);
        if (status) {
            if (status > 0)
                weir_set_error("neighbour lists changed between two passes over the same state");
            return 1;
        }
    }
    int64_t total = 0;
    for (int t = 0; t < T; t++) {
        int64_t shift = nl->base[t] - total;
        if (shift > 0
            && shift_left(nl, total, nl->used[t], shift, n * t / T, n * (t + 1) / T, T, first))
            return 1;
        total += nl->used[t];
    }
    return 0;
}

/* Fluid-fluid and fluid-boundary lists of the (sorted) fluid positions,
 * with the halos they index. */
int grid_neighbors(weir_sim *s, const weir_particles *p)
{
    active_bricks(&s->grid, p->n);
    if (plan_halos(s, &s->nl, s->grid.start, 0)
        || build_list(s, p, &s->nl, s->grid.start, p->pos, p->n, 1))
        return 1;
    if (s->bnd.n > 0)
        return plan_halos(s, &s->bnl, s->bstart, 1)
               || build_list(s, p, &s->bnl, s->bstart, s->bnd.pos, s->bnd.n, 0);
    return 0;
}

/* Sort the boundary particles by z-order once (positions, normals and
 * areas, in place) and record each cell's range in s->bstart. */
int grid_sort_boundary(weir_sim *s, weir_boundary *b)
{
    grid_t *g = &s->grid;
    int64_t n = b->n;
    int32_t *key = malloc(sizeof(int32_t) * (n + 1)), *perm = malloc(sizeof(int32_t) * (n + 1));
    float *tmp = malloc(sizeof(float) * (n + 1));
    if (!s->bstart)
        s->bstart = malloc(sizeof(int32_t) * (g->ncells + 1));
    if (!key || !perm || !tmp || !s->bstart) {
        free(key);
        free(perm);
        free(tmp);
        weir_set_error("out of memory for %lld boundary particles", (long long)n);
        return 1;
    }
    cell_keys(g, b->pos, b->pos + n, b->pos + 2 * n, n, key, s->threads);
    counting_sort(g, key, n, perm, s->bstart, s->threads);
    for (int k = 0; k < 3; k++) {
        permute_f(perm, b->pos + k * n, tmp, n, s->threads);
        permute_f(perm, b->normal + k * n, tmp, n, s->threads);
    }
    permute_f(perm, b->area, tmp, n, s->threads);
    free(key);
    free(perm);
    free(tmp);
    return 0;
}
