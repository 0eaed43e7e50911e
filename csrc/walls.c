/* walls.c: the container's walls by the wall weight function of Harada,
 * Koshizuka, Kawaguchi, "Smoothed particle hydrodynamics on GPUs",
 * Proceedings of Computer Graphics International 2007, pp. 63-70, which
 * Nie et al. use for the container (section 5.1).
 *
 * Each wall is the half-space beyond a face of the box, filled with samples
 * on the fluid's own rest lattice (spacing d = 2r, first layer r behind the
 * face, the mirror of a fluid block that starts r inside it). Over the
 * distance z of a fluid particle to the face we tabulate once:
 *   rho_w(z) = m sum_w W(x_i - x_w)            (added to the density)
 *   g_w(z)   = m |sum_w grad W(x_i - x_w)|     (along the face normal)
 * for a particle on the lattice's own lines (no lateral offset to it), so
 * that a fluid at rest on the lattice reads rho0 next to a wall; averaged
 * over the offsets instead, they read denser than the lattice there, and
 * PCISPH's stiffness turns that into a kick along the walls. A particle
 * near a wall then sees the density of a full neighbourhood and needs no
 * boundary particles. The pressure force treats
 * the wall samples as fluid at the wall pressure p_w (pcisph.c: the Shepard
 * average of the neighbours' pressures mirrored across the face, sums.c),
 * a_i += (p_i + p_w) / rho0^2 g_w(z) n, n the face normal pointing into the
 * box.
 *
 * Near an edge two half-spaces overlap: the samples beyond both faces would
 * count twice, so a 2D table of the quarter-space is subtracted
 * (inclusion-exclusion). The octant beyond three faces is then counted
 * zero times instead of once; it is small and left out (docs/method.md).
 *
 * One pressure for all of a wall's samples carries no pressure gradient, so
 * a particle next to a side wall would get only its fluid neighbours' share
 * of the vertical pressure gradient and sink, and a resting tank would keep
 * a convection roll. As Adami, Hu, Adams, "A generalized wall boundary
 * condition for smoothed particle hydrodynamics", Journal of Computational
 * Physics 231(21), 2012, pp. 7057-7075 do (their eq. (27)), each sample's
 * pressure also gets the hydrostatic part rho0 g.(x_w - x_i); the extra
 * force is linear in g, a_i += -(1/rho0) M g with the tabulated tensor
 * M(z) = m sum_w |g(r)| (x_i - x_w)(x_i - x_w)^T = M_nn n n^T + M_tt (I - n n^T).
 * It is applied once per step (walls_support, pcisph.c scales it by the
 * particle's pressure so a splash particle meets no adhesion-like support);
 * its edge overlap is subtracted like the density's.
 */
#include "internal.h"

typedef struct {
    double rho, grad;   /* m sum W, m sum |g| dz (dz along the normal of face a) */
    double mnn, mtt;    /* m sum |g| dz^2; tangential: mean of both free axes, or the edge axis */
    double mab;         /* m sum |g| dz dy (two faces only) */
} lattice_sums;

/* Sums over the samples beyond one face (zb < 0) or beyond two faces, for a
 * particle at distances za, zb from them, on the lattice continued from the
 * particle's own place (no lateral offset: a fluid at rest on the lattice
 * then reads rho0 exactly next to a wall). */
static lattice_sums lattice_sum(const weir_sim *s, double za, double zb)
{
    double r = s->prm.particle_radius, d = 2.0 * r, h = 4.0 * r, m = s->prm.mass;
    int two = zb >= 0.0;
    lattice_sums t = {0, 0, 0, 0, 0};
    for (int a = -3; a <= 3; a++)
        for (int b = two ? 0 : -3; b <= 3; b++)
            for (int k = 0; k < 3; k++) {
                double dx = a * d, dz = za + r + k * d;
                double dy = two ? zb + r + b * d : b * d;
                double dist = sqrt(dx * dx + dy * dy + dz * dz);
                if (dist >= h)
                    continue;
                double g = -kernel_grad_scale(&s->ker, (float)dist);
                t.rho += m * kernel_w(&s->ker, (float)dist);
                t.grad += m * g * dz;
                t.mnn += m * g * dz * dz;
                t.mtt += m * g * (two ? dx * dx : 0.5 * (dx * dx + dy * dy));
                t.mab += m * g * dz * dy;
            }
    return t;
}

void walls_init(weir_sim *s)
{
    double h = 4.0 * s->prm.particle_radius;
    s->wall_step = h / WEIR_WALL_SAMPLES;
    for (int t = 0; t <= WEIR_WALL_SAMPLES; t++) {
        lattice_sums w = lattice_sum(s, t * s->wall_step, -1.0);
        s->wall_rho[t] = (float)w.rho;
        s->wall_grad[t] = (float)w.grad;
        s->wall_mnn[t] = (float)w.mnn;
        s->wall_mtt[t] = (float)w.mtt;
    }
    s->edge_step = h / WEIR_EDGE_SAMPLES;
    for (int a = 0; a <= WEIR_EDGE_SAMPLES; a++)
        for (int b = 0; b <= WEIR_EDGE_SAMPLES; b++) {
            lattice_sums e = lattice_sum(s, a * s->edge_step, b * s->edge_step);
            s->edge_rho[a][b] = (float)e.rho;
            s->edge_grad[a][b] = (float)e.grad;
            s->edge_mnn[a][b] = (float)e.mnn;
            s->edge_mtt[a][b] = (float)e.mtt;
            s->edge_mab[a][b] = (float)e.mab;
        }
}

/* Linear interpolation in a wall table; distances beyond h give 0, distances
 * behind the face (a predicted position outside the box) clamp to the face. */
static inline float lookup(const weir_sim *s, const float *table, float dist)
{
    float t = dist / (float)s->wall_step;
    if (t <= 0.0f)
        return table[0];
    if (t >= (float)WEIR_WALL_SAMPLES)
        return 0.0f;
    int k = (int)t;
    float f = t - (float)k;
    return table[k] + f * (table[k + 1] - table[k]);
}

/* Bilinear interpolation in an edge table at distances (da, db), both < h. */
static inline float lookup2(const weir_sim *s, const float (*table)[WEIR_EDGE_SAMPLES + 1],
                            float da, float db)
{
    float ta = da > 0.0f ? da / (float)s->edge_step : 0.0f;
    float tb = db > 0.0f ? db / (float)s->edge_step : 0.0f;
    int ka = (int)ta, kb = (int)tb;
    ka = ka >= WEIR_EDGE_SAMPLES ? WEIR_EDGE_SAMPLES - 1 : ka;
    kb = kb >= WEIR_EDGE_SAMPLES ? WEIR_EDGE_SAMPLES - 1 : kb;
    float fa = ta - (float)ka, fb = tb - (float)kb;
    float lo = table[ka][kb] + fb * (table[ka][kb + 1] - table[ka][kb]);
    float hi = table[ka + 1][kb] + fb * (table[ka + 1][kb + 1] - table[ka + 1][kb]);
    return lo + fa * (hi - lo);
}

/* Distances to the six faces: dist[axis][0] to min, dist[axis][1] to max. */
static inline void face_distances(const weir_sim *s, const float x[3], float dist[3][2])
{
    for (int k = 0; k < 3; k++) {
        dist[k][0] = x[k] - (float)s->prm.box_min[k];
        dist[k][1] = (float)s->prm.box_max[k] - x[k];
    }
}

float walls_density(const weir_sim *s, float x, float y, float z)
{
    const float p[3] = {x, y, z}, h = s->ker.h;
    float dist[3][2], rho = 0.0f;
    face_distances(s, p, dist);
    for (int a = 0; a < 3; a++)
        for (int sa = 0; sa < 2; sa++) {
            if (dist[a][sa] >= h)
                continue;
            rho += lookup(s, s->wall_rho, dist[a][sa]);
            for (int b = a + 1; b < 3; b++)
                for (int sb = 0; sb < 2; sb++)
                    if (dist[b][sb] < h)
                        rho -= lookup2(s, s->edge_rho, dist[a][sa], dist[b][sb]);
        }
    return rho;
}

/* Sum over the walls of g_w n (minus the edges' overlap), n pointing into the box. */
void walls_gradient(const weir_sim *s, float x, float y, float z, float g[3])
{
    const float p[3] = {x, y, z}, h = s->ker.h;
    float dist[3][2];
    face_distances(s, p, dist);
    for (int a = 0; a < 3; a++) {
        g[a] = 0.0f;
        for (int sa = 0; sa < 2; sa++) {
            if (dist[a][sa] >= h)
                continue;
            float ga = lookup(s, s->wall_grad, dist[a][sa]);
            for (int b = 0; b < 3; b++)
                for (int sb = 0; b != a && sb < 2; sb++)
                    if (dist[b][sb] < h)
                        ga -= lookup2(s, s->edge_grad, dist[a][sa], dist[b][sb]);
            g[a] += sa == 0 ? ga : -ga;
        }
    }
}

/* -(1/rho0) M g summed over the walls, minus the edges' overlap: the
 * hydrostatic part of the wall pressure force (Adami et al. 2012). */
void walls_support(const weir_sim *s, float x, float y, float z, float a[3])
{
    const float p[3] = {x, y, z}, h = s->ker.h, inv_rho0 = 1.0f / (float)s->prm.rest_density;
    float dist[3][2], g[3], mg[3] = {0.0f, 0.0f, 0.0f};
    face_distances(s, p, dist);
    for (int k = 0; k < 3; k++)
        g[k] = (float)s->prm.gravity[k];
    for (int ax = 0; ax < 3; ax++)
        for (int sa = 0; sa < 2; sa++) {
            float da = dist[ax][sa];
            if (da >= h)
                continue;
            float mnn = lookup(s, s->wall_mnn, da), mtt = lookup(s, s->wall_mtt, da);
            for (int k = 0; k < 3; k++)
                mg[k] += (k == ax ? mnn : mtt) * g[k];
            for (int b = ax + 1; b < 3; b++)
                for (int sb = 0; sb < 2; sb++) {
                    float db = dist[b][sb];
                    if (db >= h)
                        continue;
                    int t = 3 - ax - b;
                    float sign = (sa == sb) ? 1.0f : -1.0f;  /* n_a . e_a times n_b . e_b */
                    float eab = sign * lookup2(s, s->edge_mab, da, db);
                    mg[ax] -= lookup2(s, s->edge_mnn, da, db) * g[ax] + eab * g[b];
                    mg[b] -= lookup2(s, s->edge_mnn, db, da) * g[b] + eab * g[ax];
                    mg[t] -= lookup2(s, s->edge_mtt, da, db) * g[t];
                }
        }
    for (int k = 0; k < 3; k++)
        a[k] = -inv_rho0 * mg[k];
}

void walls_keep_in(const weir_sim *s, float *x, float *v, int64_t n, int64_t i)
{
    for (int k = 0; k < 3; k++)
        box_clamp(x + k * n + i, v + k * n + i, (float)s->prm.box_min[k],
                  (float)s->prm.box_max[k]);
}
