/* boundary_nie.c: the paper's boundary masses (Nie, Chen, Zhou, Qiu,
 * "Realistic Simulation of Incompressible Fluids with Arbitrarily Shaped
 * Boundaries", section 4.1).
 *
 * Each boundary particle b_i gets the number density rho_n(b_i) = sum_j
 * W(x_bi - x_bj) over its boundary neighbours, itself included (eq. (5)),
 * and the weighted mass m_w(b_i) = rho0 / rho_n(b_i) (eq. (6)): densely
 * sampled regions get light particles, sparse regions heavy ones. Static
 * solids: computed once, when the boundary is set.
 */
#include <math.h>
#include <stddef.h>

#include "internal.h"

/* rho_n(b_i) of eq. (5): W(0) plus W over the other boundary particles within h. */
static float number_density(const weir_sim *s, int64_t i)
{
    const float *b = s->bnd.pos;
    const int64_t n = s->bnd.n;
    const float x[3] = {b[i], b[n + i], b[2 * n + i]}, h2 = s->ker.h2;
    int32_t lo[27], hi[27];
    int m = grid_cell_ranges(&s->grid, s->bstart, x, lo, hi);
    float w = s->ker.w0;
    for (int c = 0; c < m; c++)
        for (int32_t j = lo[c]; j < hi[c]; j++) {
            float dx = x[0] - b[j], dy = x[1] - b[n + j], dz = x[2] - b[2 * n + j];
            float d2 = dx * dx + dy * dy + dz * dz;
            if (d2 < h2 && j != i)
                w += kernel_w(&s->ker, sqrtf(d2));
        }
    return w;
}

static void nie_masses(weir_sim *s)
{
    const float rho0 = (float)s->prm.rest_density;
    float *mass = s->bnd.mass;
#pragma omp parallel for num_threads(s->threads) schedule(static)
    for (int64_t i = 0; i < s->bnd.n; i++)
        mass[i] = rho0 / number_density(s, i);  /* eq. (5), (6) */
}

const boundary_model boundary_nie = {"nie", nie_masses, NULL};
