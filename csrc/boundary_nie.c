/* boundary_nie.c: the paper's boundary masses (Nie, Chen, Zhou, Qiu,
 * "Realistic Simulation of Incompressible Fluids with Arbitrarily Shaped
 * Boundaries", section 4.1; cited as Nie et al.), scaled to stand for the
 * missing fluid.
 *
 * Each boundary particle b_i gets the number density rho_n(b_i) = sum_j
 * W(x_bi - x_bj) over its boundary neighbours, itself included (Nie et al.
 * eq. (5)), and the weighted mass m_w(b_i) = rho0 / rho_n(b_i) (Nie et al.
 * eq. (6)): densely sampled regions get light particles, sparse regions
 * heavy ones.
 *
 * Departure: Nie et al. eq. (6) taken literally over-weights one layer. A
 * plane sampled with area density sigma has rho_n = sigma A0, A0 = the
 * integral of W over a plane through its centre, so its particles carry
 * rho0 / A0 per area, while the fluid layer they stand for (the one a fluid
 * particle at the rest distance d sees, the next being h = 2d away) carries
 * rho0 d. The masses are therefore gamma rho0 / rho_n with gamma = d A0
 * (0.7 for the cubic spline at h = 2d, whatever the sampling density): a
 * fluid at the rest spacing next to a sampled plane then reads rho0, where
 * the literal masses count the missing layer 1 / gamma times. (Exactly,
 * rho0 d is the mass per area of a sheet that reads as that layer of the
 * rest lattice does, boundary.c: gamma = 0.699 for the cubic spline, 0.719
 * for Wendland C2.)
 * docs/method.md has the derivation.
 *
 * Solids that meet the container: the walls (walls.c) already stand for
 * the fluid beyond each face, and continue it symmetrically. A boundary
 * particle within h of a face therefore also counts, in Nie et al. eq. (5),
 * the mirror images across that face (and across two or three faces near
 * an edge or a corner) of the boundary particles off the face, as if its
 * surface went on into the wall: the rows of an obstacle standing on the
 * floor then weigh what the rows above them do, and the floor is not
 * counted twice.
 *
 * Static solids: computed once, when the boundary is set.
 */
#include <math.h>
#include <stddef.h>

#include "internal.h"


/* gamma = A0 mu / rho0, A0 = 2 pi int_0^h W(r) r dr (midpoint rule), mu
 * the mass per area of a sheet that stands for the missing layer (boundary.c):
 * gamma = d A0 if that sheet is rho0 d. */
static double layer_factor(const weir_sim *s)
{
    const int steps = 4096;
    const double h = s->ker.h, dr = h / steps;
    double a0 = 0.0;
    for (int k = 0; k < steps; k++) {
        double r = (k + 0.5) * dr;
        a0 += kernel_w(&s->ker, (float)r) * r * dr;
    }
    return 2.0 * WEIR_PI * a0 * boundary_sheet_mass(s) / s->prm.rest_density;
}

/* Sum of W(|x - x_bj|) over the boundary particles j within h of x, other
 * than skip, and, if face >= 0 is given as a bit set of the faces mirrored
 * (bit 2k: min of axis k, 2k + 1: max), only those off every such face. */
static float wsum(const weir_sim *s, const float x[3], int64_t skip, int faces)
{
    const float *b = s->bnd.pos;
    const int64_t n = s->bnd.n;
    const float h2 = s->ker.h2, on = (float)(WEIR_ON_FACE * s->prm.particle_radius);
    int32_t lo[27], hi[27];
    int m = grid_cell_ranges(&s->grid, s->bstart, x, lo, hi);
    float w = 0.0f;
    for (int c = 0; c < m; c++)
        for (int32_t j = lo[c]; j < hi[c]; j++) {
            float dx = x[0] - b[j], dy = x[1] - b[n + j], dz = x[2] - b[2 * n + j];
            float d2 = dx * dx + dy * dy + dz * dz;
            if (d2 >= h2 || j == skip)
                continue;
            int off = 1;
            for (int k = 0; k < 3 && off; k++) {
                float bk = b[k * n + j];
                if ((faces >> (2 * k) & 1) && bk - (float)s->prm.box_min[k] < on)
                    off = 0;
                if ((faces >> (2 * k + 1) & 1) && (float)s->prm.box_max[k] - bk < on)
                    off = 0;
            }
            if (off)
                w += kernel_w(&s->ker, sqrtf(d2));
        }
    return w;
}

/* rho_n(b_i) of Nie et al. eq. (5), with the mirror images across the container faces
 * within h (see the header). */
static float number_density(const weir_sim *s, int64_t i)
{
    const float *b = s->bnd.pos;
    const int64_t n = s->bnd.n;
    const float x[3] = {b[i], b[n + i], b[2 * n + i]}, h = s->ker.h;
    int near[3] = {-1, -1, -1};  /* per axis: the face within h (0 min, 1 max), or -1 */
    for (int k = 0; k < 3; k++) {
        if (x[k] - (float)s->prm.box_min[k] < h)
            near[k] = 0;
        else if ((float)s->prm.box_max[k] - x[k] < h)
            near[k] = 1;
    }
    float w = s->ker.w0 + wsum(s, x, i, 0);
    /* every non-empty subset of the near faces: one, two or three mirrors */
    for (int set = 1; set < 8; set++) {
        float y[3] = {x[0], x[1], x[2]};
        int faces = 0, ok = 1;
        for (int k = 0; k < 3; k++) {
            if (!(set >> k & 1))
                continue;
            if (near[k] < 0) {
                ok = 0;
                break;
            }
            float plane = (float)(near[k] ? s->prm.box_max[k] : s->prm.box_min[k]);
            y[k] = 2.0f * plane - x[k];
            faces |= 1 << (2 * k + near[k]);
        }
        if (ok)
            w += wsum(s, y, -1, faces);
    }
    return w;
}

static void nie_masses(weir_sim *s)
{
    const float scale = (float)(layer_factor(s) * s->prm.rest_density);
    float *mass = s->bnd.mass;
#pragma omp parallel for num_threads(s->threads) schedule(static)
    for (int64_t i = 0; i < s->bnd.n; i++)
        /* Nie et al. eqs. (5)-(6), times gamma */
        mass[i] = scale * boundary_face_share(s, i) / number_density(s, i);
}

const boundary_model boundary_nie = {"nie", nie_masses, NULL};
