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
    float *mass = s->bnd.mass, *rest = s->bnum;
#pragma omp parallel for num_threads(s->threads) schedule(static)
    for (int64_t i = 0; i < s->bnd.n; i++) {
        /* Nie et al. eqs. (5)-(6), times gamma */
        float rho_n = number_density(s, i);
        mass[i] = scale * boundary_face_share(s, i) / rho_n;
        if (rest)  /* in the order given (boundary_set sorted them first) */
            rest[s->bsrc[i]] = rho_n;
    }
}

/* Bounding boxes, grown by h, of the static boundary particles (group 0)
 * and of each body (group k + 1), now (from pos) and at rest (from rest):
 * box[12 g + 0 .. 5] now, lo then hi; [12 g + 6 .. 11] at rest. */
static void group_boxes(const weir_sim *s, float *box)
{
    const weir_boundary *b = &s->bnd;
    const int64_t n = b->n;
    const float h = s->ker.h;
    for (int g = 0; g <= b->nbody; g++)
        for (int k = 0; k < 3; k++) {
            box[12 * g + k] = box[12 * g + 6 + k] = INFINITY;
            box[12 * g + 3 + k] = box[12 * g + 9 + k] = -INFINITY;
        }
    for (int64_t i = 0; i < n; i++) {
        const int32_t o = s->bsrc[i];
        float *g = box + 12 * (b->body[o] + 1);
        for (int k = 0; k < 3; k++) {
            float x = b->pos[k * n + i], r = b->rest[k * n + o];
            g[k] = fminf(g[k], x - h);
            g[3 + k] = fmaxf(g[3 + k], x + h);
            g[6 + k] = fminf(g[6 + k], r - h);
            g[9 + k] = fmaxf(g[9 + k], r + h);
        }
    }
}

static inline int in_box(const float *lo, const float x[3])
{
    return x[0] >= lo[0] && x[0] <= lo[3] && x[1] >= lo[1] && x[1] <= lo[4] && x[2] >= lo[2]
           && x[2] <= lo[5];
}

/* Whether boundary particle i of body k may have other neighbours in eq.
 * (5) now than at rest: on a deforming body, within h of a container face,
 * or of another group's box, now or at rest. Otherwise its rho_n is as at
 * rest. */
static int may_differ(const weir_sim *s, const float *box, int64_t i, int32_t k)
{
    const weir_boundary *b = &s->bnd;
    const int64_t n = b->n;
    const int32_t o = s->bsrc[i];
    const float x[3] = {b->pos[i], b->pos[n + i], b->pos[2 * n + i]};
    const float r[3] = {b->rest[o], b->rest[n + o], b->rest[2 * n + o]};
    if ((b->deforms && b->deforms[k]) || walls_near(s, x[0], x[1], x[2])
        || walls_near(s, r[0], r[1], r[2]))
        return 1;
    for (int g = 0; g <= b->nbody; g++)
        if (g != k + 1 && (in_box(box + 12 * g, x) || in_box(box + 12 * g + 6, r)))
            return 1;
    return 0;
}

/* Moving solids: each moving particle's mass as set (the caller may have
 * fitted it, weir.refit) times rho_n at rest over rho_n now (Nie et al.
 * eqs. (5)-(6)): 1 while nothing comes within h that was not there at
 * rest; lighter beside the container's walls or another solid, which then
 * stand for the same missing fluid. Only the particles that may have other
 * neighbours than at rest (may_differ) are summed again. */
static void nie_moved(weir_sim *s)
{
    const weir_boundary *b = &s->bnd;
    float *box = s->body_box;
    group_boxes(s, box);
#pragma omp parallel for num_threads(s->threads) schedule(dynamic, WEIR_CHUNK)
    for (int64_t i = 0; i < b->n; i++) {
        const int32_t o = s->bsrc[i], k = b->body[o];
        if (k >= 0 && may_differ(s, box, i, k))  /* the others keep their mass as set */
            b->mass[i] = s->bfit[o] * s->bnum[o] / number_density(s, i);
    }
}

const boundary_model boundary_nie = {"nie", nie_masses, nie_moved, NULL};
