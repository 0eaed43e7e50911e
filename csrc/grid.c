/* grid.c: the uniform grid (cell size h), its cells ranked in z-order
 * (Morton order), the bricks, and the counting sort by cell.
 *
 * Nie et al. section 5.1, after Ihmsen, Akinci, Becker, Teschner, "A
 * Parallel SPH Implementation on Multi-Core CPUs", Computer Graphics Forum
 * 30(1), 2011, pp. 99-112: particles are sorted by the z-order index of
 * their cell every step, and the permutation is applied to every
 * per-particle array, so neighbours sit close in memory. The cells are
 * ranked by their Morton code once; each step is then a stable counting sort
 * over the ranks (count, prefix sum, fill), which also yields each cell's
 * range of particles. Each thread counts and fills its own contiguous chunk
 * of particles with its own cursors, so the sort is parallel, stable and the
 * same for every thread count. The boundary particles are sorted the same
 * way, once, when they are set.
 *
 * Bricks: aligned blocks of WEIR_BRICK^3 cells, whose cells have consecutive
 * ranks, so a brick's particles are consecutive too. The bricks that hold
 * fluid are the solve's units of work; their halos are halo.c's, the
 * neighbour lists neighbors.c's.
 */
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

/* Sort the boundary particles by z-order (positions, normals, areas and, if
 * masses, masses, in place), record each cell's range in s->bstart and, for
 * moving solids, each sorted particle's place as given in s->bsrc. The
 * scratch is kept: moving solids sort every step, from the order given, so
 * that the order depends on where they are, not on the steps before. */
int grid_sort_boundary(weir_sim *s, weir_boundary *b, int masses)
{
    grid_t *g = &s->grid;
    int64_t n = b->n;
    if (n > s->bsort_cap || !s->bstart) {
        free(s->bkey);
        free(s->bperm);
        free(s->btmp);
        s->bkey = malloc(sizeof(int32_t) * (n + 1));
        s->bperm = malloc(sizeof(int32_t) * (n + 1));
        s->btmp = malloc(sizeof(float) * (n + 1));
        if (!s->bstart)
            s->bstart = malloc(sizeof(int32_t) * (g->ncells + 1));
        s->bsort_cap = n;
        if (!s->bkey || !s->bperm || !s->btmp || !s->bstart) {
            s->bsort_cap = 0;
            weir_set_error("out of memory for %lld boundary particles", (long long)n);
            return 1;
        }
    }
    int32_t *key = s->bkey, *perm = s->bperm;
    float *tmp = s->btmp;
    const int nt = boundary_threads(s);  /* the same order on any number */
    cell_keys(g, b->pos, b->pos + n, b->pos + 2 * n, n, key, nt);
    counting_sort(g, key, n, perm, s->bstart, nt);
    for (int k = 0; k < 3; k++) {
        permute_f(perm, b->pos + k * n, tmp, n, nt);
        permute_f(perm, b->normal + k * n, tmp, n, nt);
    }
    permute_f(perm, b->area, tmp, n, nt);
    if (masses)
        permute_f(perm, b->mass, tmp, n, nt);
    if (s->bsrc)  /* moving solids: each sorted particle's place as given */
        memcpy(s->bsrc, perm, sizeof(int32_t) * (size_t)n);
    return 0;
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

/* The bricks that hold fluid this step, in z-order, and their first particles. */
void grid_active_bricks(grid_t *g, int64_t n)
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
