/* pcisph.c: one PCISPH time step, in the order of Nie et al.'s Algorithm 1,
 * and the pressure coefficient delta.
 *
 * Solenthaler, Pajarola, "Predictive-Corrective Incompressible SPH", ACM
 * Transactions on Graphics 28(3) (SIGGRAPH 2009), article 40: the
 * prediction-correction loop and delta. Nie, Chen, Zhou, Qiu, "Realistic
 * Simulation of Incompressible Fluids with Arbitrarily Shaped Boundaries"
 * (cited as Nie et al.): the boundary density and force inside the loop
 * and the corrected kernel. The container's walls: walls.c.
 *
 *   neighbours -> non-pressure forces, p = 0, F_p = 0 ->
 *   repeat { predict v*, x*; predict rho*, update p; pressure force }
 *   until the mean compression and its 99th percentile are below their
 *   thresholds -> integrate.
 *
 * Pressure force: Nie et al. eq. (3) with rho_i = rho_j = rho0 as in
 * Nie et al. eq. (8), keeping the symmetric sum p_i + p_j rather than that
 * equation's last line (which sets p_j = p_i and takes their mean). The
 * symmetric sum conserves momentum and is the force delta is derived for
 * (the factor 2 in beta, docs/method.md); the mean would halve the
 * correction per iteration.
 * Viscosity: Morris, Fox, Zhu 1997 (sums.c), kinematic nu [m^2/s],
 * a_i = 2 nu sum_j m_j / rho0 |g(r)| r^2 / (r^2 + eta^2) (v_j - v_i), not
 * Nie et al. eq. (4): the cubic spline's Laplacian changes sign inside the
 * support. The solids' boundary particles take part at their solids'
 * velocities (boundary_visc), the walls as fluid at rest (walls.c): no slip.
 * XSPH smoothing (the velocity average of Monaghan, "On the problem of
 * penetration in particle methods", Journal of Computational Physics
 * 82(1), 1989, pp. 1-15), an option at a rate c [1/s] rather than per step:
 * a_i = c sum_j m/rho0 (v_j - v_i) W_ij relaxes each velocity towards its
 * neighbours' average, the same at any step; it acts at the kernel's scale
 * and fades with resolution (as c 0.6 r^2 of viscosity on a smooth flow).
 * Integration: leap-frog (kick-drift): v += dt a; x += dt v.
 * The density error is the mean over particles of max(rho* - rho0, 0)/rho0:
 * free-surface particles (rho* < rho0) count as zero error, so they cannot
 * cancel compressed ones as a signed mean would. They still dilute it, so
 * the loop also runs until the 99th percentile of the compression is below
 * its own threshold (docs/method.md, "The stopping rule"). The percentile,
 * not the maximum: one particle that cannot be decompressed (held against a
 * solid by the baseline's direct forcing) would otherwise keep every step
 * at max_iterations, its pressure growing each time.
 *
 * Solids (boundary.c): boundary particles k with masses m_k add
 * m_k W(x*_i - x_k) to the density (Nie et al. eq. (7)) and the boundary
 * force -(p_i + p_w) / rho0^2 sum_k m_k grad W(x*_i - x_k) inside the loop
 * (Nie et al. eq. (9), in the symmetric form of the fluid term above: a
 * boundary particle acts as fluid at the pressure p_w); the container's
 * walls act likewise.
 * Departure: p_w is not p_i (the mirror of Nie et al. eq. (8)) but, as
 * Adami, Hu, Adams, "A generalized wall boundary condition for smoothed
 * particle hydrodynamics", Journal of Computational Physics 231(21), 2012,
 * pp. 7057-7075, set their wall pressure (their eq. (27)), a Shepard
 * average of the fluid pressures (sums.c): of the neighbours' for solids,
 * of their mirror images across the nearest face for the walls. Both give
 * the same force on fluid at a uniform pressure; p_w = p_i counts a
 * particle's own pressure against every wall twice (docs/method.md). The
 * hydrostatic part of Adami et al.'s p_w is added once per step
 * (external_forces).
 * The models differ in the masses and in the baseline's direct forcing
 * pass, chosen once per step, not in the hot loops.
 *
 * Free surface (one choice, weir_free_surface). The corrected kernel
 * (Nie et al. eqs. (10)-(11), after Bonet, Kulasegaram, "A simplified
 * approach to enhance the performance of smooth particle hydrodynamics
 * methods", Applied Mathematics and Computation 126, 2002, pp. 133-155): with
 * m_j / rho_j = m / rho0 constant, as Nie et al. section 4.3 takes them,
 * alpha(x_i) = 1 / sum_j (m/rho0) W_ij = rho0 / rho*_i and the corrected
 * density sum_j m W_ij alpha(x_i) is rho0. Applied where the kernel sum is
 * deficient (alpha > 1, the free surface) this gives rho_bar_i =
 * max(rho*_i, rho0): a particle short of neighbours is no longer read as
 * expanded, gets no negative pressure increment, and the loop does not stop
 * early on it; its pressure never falls within a step. The clamp instead
 * lets an increment be negative but keeps p >= 0. With the corrected kernel
 * the clamp never acts, so they are one option, not two. The raw rho* is
 * what the output reports.
 * Surface tension: Becker, Teschner, "Weakly compressible SPH for free
 * surface flows", ACM SIGGRAPH/Eurographics Symposium on Computer Animation
 * 2007, pp. 209-217: a_i = -kappa sum_j (x_i - x_j) W_ij (equal masses).
 *
 * The loops over neighbours go brick by brick (halo.c): a brick's particles
 * read their neighbours, fluid and boundary, from a copy of its halo, and
 * index i - first is particle i's own place there. The fluid neighbour sums
 * come from one table, chosen once per step: simd.c's, eight neighbours at
 * a time, on a CPU with AVX2; else sums.c's, one at a time (the reference).
 * (The file runs past 500 lines, a fifth of them this header: the step's
 * phases are one algorithm and share the brick loop.)
 */
#include <math.h>
#include <string.h>
#include <omp.h>

#include "internal.h"

/* delta, Solenthaler and Pajarola's pressure scaling factor: the pressure
 * per unit of density error, p_i += delta (rho*_i - rho0). Their
 * derivation linearises the density change that the pressure force makes
 * and takes the neighbour sums of a prototype particle with a filled
 * neighbourhood, here the centre of the rest lattice of spacing d = 2r:
 *   delta = -1 / (beta (-sum_j grad W_ij . sum_j grad W_ij
 *                       - sum_j grad W_ij . grad W_ij)),
 *   beta = dt^2 m^2 2 / rho0^2,
 * the factor 2 from the symmetric pressure force (docs/method.md). On the
 * full lattice the first sum is zero by symmetry; it is kept as written. */
double pcisph_delta(const weir_params *prm, const kernel_t *ker)
{
    double d = 2.0 * prm->particle_radius, sg[3] = {0, 0, 0}, sgg = 0.0;
    for (int a = -3; a <= 3; a++)
        for (int b = -3; b <= 3; b++)
            for (int c = -3; c <= 3; c++) {
                double x[3] = {a * d, b * d, c * d};
                double r = sqrt(x[0] * x[0] + x[1] * x[1] + x[2] * x[2]);
                if (r == 0.0 || r >= ker->h)
                    continue;
                double gs = kernel_grad_scale(ker, (float)r);
                for (int k = 0; k < 3; k++) {
                    sg[k] += gs * x[k];
                    sgg += gs * x[k] * gs * x[k];
                }
            }
    double dt = prm->time_step, m = prm->mass, rho0 = prm->rest_density;
    double beta = dt * dt * m * m * 2.0 / (rho0 * rho0);
    double dot = sg[0] * sg[0] + sg[1] * sg[1] + sg[2] * sg[2];
    return -1.0 / (beta * (-dot - sgg));
}

/* Active brick a's boundary halo, rows x, y, z, mass (and, once solids
 * have moved, body), into dst (rows s->bnl.buf_cap apart); nothing without
 * boundary particles. */
static void boundary_halo(const weir_sim *s, int64_t a, float *dst)
{
    if (s->bnd.n > 0) {
        halo_copy(&s->bnl, a, s->bnd.pos, s->bnd.n, 3, dst);
        halo_copy(&s->bnl, a, s->bnd.mass, s->bnd.n, 1, dst + 3 * s->bnl.buf_cap);
        if (s->moving)
            halo_copy(&s->bnl, a, s->bbody, s->bnd.n, 1, dst + 4 * s->bnl.buf_cap);
    }
}

/* The solids' boundary particles of halo copy bx (rows x, y, z, mass, body,
 * vx, vy, vz (if moved), nx, ny, nz; bc apart) as the fluid they stand for,
 * moving as the solid does: (m_k / m) (v_k - v_i) W_ik into s[0..2] (XSPH)
 * and (m_k / m) beta (v_k - v_i) |g| r^2 / (r^2 + eta^2) into s[6..8]
 * (Morris et al.'s viscosity). A boundary particle lies r behind the solid's
 * face, as the walls' first samples do (walls.c), so it takes the mirror's
 * velocity as they do: beta = 1 + r / z, z = (x_i - x_k).n_k - r the fluid
 * particle's distance to the face (at least r / 2): no slip at the face. A
 * moving body takes the reactions, -m (cx w + cv l) (v_k - v_i) at x_k
 * (cx the XSPH rate times m / rho0, cv = 2 nu m / rho0), into acc. */
static inline void boundary_visc(const weir_sim *s, const float *bx, int64_t bc,
                                 const uint16_t *nb, int32_t k0, int32_t k1, float xi, float yi,
                                 float zi, const float vi[3], float cx, float cv, double *acc,
                                 float s9[9])
{
    const float *by = bx + bc, *bz = by + bc, *bm = bz + bc, *bb = bm + bc, *bu = bb + bc;
    const float *bn = bx + 8 * bc;
    const float rad = (float)s->prm.particle_radius, inv_m = (float)(1.0 / s->prm.mass);
    const int moved = s->moving;
    for (int32_t q = k0; q < k1; q++) {
        int32_t j = nb[q];
        float dx = xi - bx[j], dy = yi - by[j], dz = zi - bz[j];
        float r = sqrtf(dx * dx + dy * dy + dz * dz), mk = bm[j] * inv_m;
        float w = kernel_w(&s->ker, r) * mk;
        /* |.|: an open sheet's fluid may lie on either side of its normal */
        float face = fabsf(dx * bn[j] + dy * bn[bc + j] + dz * bn[2 * bc + j]) - rad;
        float beta = 1.0f + rad / (face > 0.5f * rad ? face : 0.5f * rad);
        float l = kernel_visc(&s->ker, r) * mk * beta;
        float u[3] = {0.0f, 0.0f, 0.0f};
        if (moved)
            for (int e = 0; e < 3; e++)
                u[e] = bu[e * bc + j];
        for (int e = 0; e < 3; e++) {
            s9[e] += w * (u[e] - vi[e]);
            s9[6 + e] += l * (u[e] - vi[e]);
        }
        int32_t k = moved ? (int32_t)bb[j] : -1;
        if (k >= 0) {
            double f = -(double)s->prm.mass * (cx * w + cv * l);
            add_force(acc + 6 * k, bx[j], by[j], bz[j], f * (u[0] - vi[0]), f * (u[1] - vi[1]),
                      f * (u[2] - vi[2]));
        }
    }
}

/* The reaction on the moving solids to fluid particle i's boundary force
 * (Nie et al. eq. (9) in the symmetric form, scale = m_i (p_i + p_w) /
 * rho0^2; g NULL), or to its hydrostatic support by them (boundary_support
 * with gravity g, scale = -m_i times its share f): boundary particle k of
 * body b takes scale m_k g(r) (x_i - x_k), times (x_i - x_k).g / rho0 for
 * the support, and its moment about the origin, into acc[6 b ..]. The
 * halo's fifth row holds each boundary particle's body (-1: static). */
static void body_reaction(const weir_sim *s, const float *bx, int64_t bc, const uint16_t *nb,
                          int32_t m, float xi, float yi, float zi, const float *g, float scale,
                          double *acc)
{
    const float *by = bx + bc, *bz = by + bc, *bm = bz + bc, *bb = bm + bc;
    const float inv_rho0 = (float)(1.0 / s->prm.rest_density);
    for (int32_t q = 0; q < m; q++) {
        int32_t j = nb[q], k = (int32_t)bb[j];
        if (k < 0)
            continue;
        float dx = xi - bx[j], dy = yi - by[j], dz = zi - bz[j];
        float r = sqrtf(dx * dx + dy * dy + dz * dz);
        if (r <= 0.0f)
            continue;
        float f = scale * bm[j] * kernel_grad_scale(&s->ker, r);
        if (g)
            f *= inv_rho0 * (dx * g[0] + dy * g[1] + dz * g[2]);
        add_force(acc + 6 * k, bx[j], by[j], bz[j], (double)f * dx, (double)f * dy,
                  (double)f * dz);
    }
}

/* -(1/rho0) sum_k m_k |g(r)| (x_i - x_k)(x_i - x_k)^T g over the boundary
 * particles k of halo copy bx (rows x, y, z, mass, bc apart): the
 * hydrostatic part of the pressure the solids take, p_w + rho0 g.(x_k - x_i),
 * as walls_support gives it for the container (Adami et al. 2012). */
static inline void boundary_support(const float *bx, int64_t bc, const uint16_t *nb, int32_t k0,
                                    int32_t k1, float xi, float yi, float zi, const float g[3],
                                    float inv_rho0, const kernel_t *ker, float a[3])
{
    const float *by = bx + bc, *bz = by + bc, *bm = bz + bc;
    for (int32_t k = k0; k < k1; k++) {
        int32_t j = nb[k];
        float dx = xi - bx[j], dy = yi - by[j], dz = zi - bz[j];
        float r = sqrtf(dx * dx + dy * dy + dz * dz);
        if (r <= 0.0f)
            continue;
        float f = -inv_rho0 * bm[j] * -kernel_grad_scale(ker, r) * (dx * g[0] + dy * g[1]
                                                                    + dz * g[2]);
        a[0] += f * dx;
        a[1] += f * dy;
        a[2] += f * dz;
    }
}

/* Gravity, viscosity (Morris et al. 1997 over the fluid, the solids and
 * the walls), XSPH smoothing, surface tension and the hydrostatic support
 * of the solids (and of their mirror images in the walls, walls.c) from the
 * positions and velocities at the start of the step; resets pressure and
 * pressure acceleration. The support is
 * scaled by min(1, p_i / (rho0 |g| h)) with the pressure of the previous
 * step: the extrapolation assumes fluid under hydrostatic pressure, which a
 * free or splashing particle is not. */
static void external_forces(const weir_sim *s, weir_particles *p, const sums_t *sums)
{
    int64_t n = p->n;
    const float *x = p->pos, *y = x + n, *z = y + n;
    float *ax = p->acc_ext, *ay = ax + n, *az = ay + n, *ap = p->acc_p;
    const int32_t *off = s->nl.offsets;
    const uint16_t *nb = s->nl.indices;
    /* Morris et al. with rho_j = rho0: a_i = 2 nu sum_j m_j / rho0 ... (sums.c) */
    const float cv = (float)(2.0 * s->prm.viscosity * s->prm.mass / s->prm.rest_density);
    const float cw = (float)(2.0 * s->prm.viscosity / s->prm.rest_density);
    const float cx = (float)(s->prm.xsph * s->prm.mass / s->prm.rest_density);
    const float kappa = (float)s->prm.surface_tension;
    /* no viscosity, XSPH or cohesion: their neighbour sums are zero, skip them */
    const int smooth = cv != 0.0f || cx != 0.0f || kappa != 0.0f;
    const float gx = (float)s->prm.gravity[0], gy = (float)s->prm.gravity[1],
                gz = (float)s->prm.gravity[2];
    const double gnorm = sqrt(gx * gx + gy * gy + gz * gz);
    const float inv_pref = gnorm > 0.0 ? (float)(1.0 / (s->prm.rest_density * gnorm * s->ker.h))
                                       : 0.0f;
    const kernel_t ker = s->ker;
    visc_sum_fn *const visc_sum = sums->visc_sum;
    const int64_t hc = s->nl.buf_cap, bc = s->bnl.buf_cap;
    const int32_t *boff = s->bnl.offsets;
    const uint16_t *bnb = s->bnl.indices;
    const float grav[3] = {gx, gy, gz}, inv_rho0 = (float)(1.0 / s->prm.rest_density);
    const grid_t *g = &s->grid;
#pragma omp parallel num_threads(s->threads)
    {
        /* the halo's positions and velocities, rows x, y, z, vx, vy, vz */
        int t = omp_get_thread_num();
        float *hx = s->nl.buf[t], *hy = hx + hc, *hz = hy + hc;
        float *hu = hz + hc, *hv = hu + hc, *hw = hv + hc, *bx = s->bnl.buf[t];
#pragma omp for schedule(dynamic, 1)
        for (int64_t a = 0; a < g->nact; a++) {
            halo_copy(&s->nl, a, p->pos, n, 3, hx);
            if (smooth)
                halo_copy(&s->nl, a, p->vel, n, 3, hu);
            if (boff[g->act_first[a]] < boff[g->act_first[a + 1]]) {
                boundary_halo(s, a, bx);
                /* velocities and normals: only the viscous sums read them */
                if (smooth && s->moving)
                    halo_copy(&s->bnl, a, s->bnd.vel, s->bnd.n, 3, bx + 5 * bc);
                if (smooth)
                    halo_copy(&s->bnl, a, s->bnd.normal, s->bnd.n, 3, bx + 8 * bc);
            }
            if (s->moving)
                memset(s->body_acc_ext + 6 * s->bnd.nbody * a, 0,
                       sizeof(double) * 6 * (size_t)s->bnd.nbody);
            const int64_t first = g->act_first[a];
            for (int64_t i = first; i < g->act_first[a + 1]; i++) {
                float sum[9] = {0.0f}, sup[3];
                const float vi[3] = {p->vel[i], p->vel[n + i], p->vel[2 * n + i]};
                if (smooth)
                    visc_sum(hx, hy, hz, hu, hv, hw, nb, off[i], off[i + 1], i - first, &ker, sum);
                if (smooth && boff[i + 1] > boff[i])
                    boundary_visc(s, bx, bc, bnb, boff[i], boff[i + 1], x[i], y[i], z[i], vi,
                                  cx, cv, s->moving ? s->body_acc_ext + 6 * s->bnd.nbody * a : NULL,
                                  sum);
                const float tw = cw > 0.0f && walls_near(s, x[i], y[i], z[i])
                                     ? cw * walls_viscosity(s, x[i], y[i], z[i])
                                     : 0.0f;
                sup[0] = sup[1] = sup[2] = 0.0f;  /* the walls' own: in pressure_accel */
                boundary_support(bx, bc, bnb, boff[i], boff[i + 1], x[i], y[i], z[i], grav,
                                 inv_rho0, &ker, sup);
                if (boff[i + 1] > boff[i] && walls_near(s, x[i], y[i], z[i])) {
                    const float xi[3] = {x[i], y[i], z[i]};
                    float mir[3];
                    walls_solid_images(s, bx, bc, bnb, boff[i], boff[i + 1], xi, NULL, mir);
                    sup[0] += mir[0];
                    sup[1] += mir[1];
                    sup[2] += mir[2];
                }
                float f = p->pressure[i] * inv_pref;
                f = f > 1.0f ? 1.0f : (f > 0.0f ? f : 0.0f);
                if (s->moving && boff[i + 1] > boff[i] && f > 0.0f)
                    body_reaction(s, bx, bc, bnb + boff[i], boff[i + 1] - boff[i], x[i], y[i],
                                  z[i], grav, -(float)s->prm.mass * f,
                                  s->body_acc_ext + 6 * s->bnd.nbody * a);
                ax[i] = gx + cx * sum[0] + cv * sum[6] - tw * vi[0] - kappa * sum[3] + f * sup[0];
                ay[i] = gy + cx * sum[1] + cv * sum[7] - tw * vi[1] - kappa * sum[4] + f * sup[1];
                az[i] = gz + cx * sum[2] + cv * sum[8] - tw * vi[2] - kappa * sum[5] + f * sup[2];
                p->pressure[i] = 0.0f;
                ap[i] = ap[n + i] = ap[2 * n + i] = 0.0f;
            }
        }
    }
    if (s->moving)
        bodies_sum(s, s->body_acc_ext, s->body_support);
}

/* x* = x + dt (v + dt (a_ext + a_p)) */
static void predict(const weir_sim *s, weir_particles *p)
{
    int64_t n3 = 3 * p->n;
    const float dt = (float)s->prm.time_step;
    const float *x = p->pos, *v = p->vel, *ae = p->acc_ext, *ap = p->acc_p;
    float *xp = p->pred;
#pragma omp parallel for num_threads(s->threads) schedule(dynamic, 3 * WEIR_CHUNK)
    for (int64_t i = 0; i < n3; i++)
        xp[i] = x[i] + dt * (v[i] + dt * (ae[i] + ap[i]));
}

/* Density-error figures of one correction. */
typedef struct {
    double avg, max;            /* mean compression, maximum signed error */
    double p99;                 /* 99th percentile of the compression */
    double near_avg;            /* mean |error| of particles with boundary neighbours */
    int64_t near;               /* their number */
} density_report;

/* The compression below which the fraction q of the n particles lies, from
 * the threads' histograms (the upper edge of its bin; max beyond the last). */
static double percentile(const weir_sim *s, int64_t n, double q, double max)
{
    const int64_t want = (int64_t)ceil(q * (double)n);
    int64_t seen = 0;
    for (int b = 0; b < WEIR_HIST_BINS; b++) {
        for (int t = 0; t < s->threads; t++)
            seen += s->hist[(size_t)t * (WEIR_HIST_BINS + 1) + b];
        if (seen >= want)
            return (b + 1) * WEIR_HIST_WIDTH;
    }
    return max;
}

/* rho*_i from predicted positions (Nie et al. eq. (7) plus the walls), p_i += delta
 * (rho_bar_i - rho0). Threads take bricks as they come free; the sums go
 * per brick and are added in brick order, so the result is the same on
 * every run and for every thread count. */
static density_report density_pressure(weir_sim *s, weir_particles *p, const sums_t *sums)
{
    int64_t n = p->n;
    const float *x = p->pred, *y = x + n, *z = y + n;
    const int32_t *off = s->nl.offsets, *boff = s->bnl.offsets;
    const uint16_t *nb = s->nl.indices, *bnb = s->bnl.indices;
    const float m = (float)s->prm.mass, rho0 = (float)s->prm.rest_density;
    const float delta = (float)s->delta, inv_rho0 = 1.0f / rho0;
    const int corrected = s->prm.free_surface == WEIR_SURFACE_CORRECTED_KERNEL;
    const int clamp = s->prm.free_surface == WEIR_SURFACE_CLAMP;
    const int64_t hc = s->nl.buf_cap, bc = s->bnl.buf_cap;
    const kernel_t ker = s->ker;
    wsum_fn *const wsum = sums->wsum;
    const grid_t *g = &s->grid;
    double *part = s->chunk_sums;
    const float inv_width = (float)(1.0 / WEIR_HIST_WIDTH);
#pragma omp parallel num_threads(s->threads)
    {
        int t = omp_get_thread_num();
        float *hx = s->nl.buf[t], *hy = hx + hc, *hz = hy + hc;
        float *bx = s->bnl.buf[t], *by = bx + bc, *bz = by + bc, *bm = bz + bc;
        int64_t *hist = s->hist + (size_t)t * (WEIR_HIST_BINS + 1);
        memset(hist, 0, sizeof(int64_t) * (WEIR_HIST_BINS + 1));
#pragma omp for schedule(dynamic, 1)
        for (int64_t a = 0; a < g->nact; a++) {
            double sum = 0.0, mx = -INFINITY, near_sum = 0.0, near = 0.0;
            halo_copy(&s->nl, a, x, n, 3, hx);
            boundary_halo(s, a, bx);
            const int64_t first = g->act_first[a];
            for (int64_t i = first; i < g->act_first[a + 1]; i++) {
                float wb = 0.0f;
                float w = wsum(hx, hy, hz, nb, off[i], off[i + 1], i - first, &ker, ker.w0);
                for (int32_t k = boff[i]; k < boff[i + 1]; k++) {
                    int32_t j = bnb[k];
                    float dx = x[i] - bx[j], dy = y[i] - by[j], dz = z[i] - bz[j];
                    wb += bm[j] * kernel_w(&ker, sqrtf(dx * dx + dy * dy + dz * dz));
                }
                float rho = m * w + wb;
                if (walls_near(s, x[i], y[i], z[i]))
                    rho += walls_density(s, x[i], y[i], z[i]);
                float err = (rho - rho0) * inv_rho0;
                /* Nie et al. eqs. (10)-(11) */
                float rho_bar = (corrected && rho < rho0) ? rho0 : rho;
                float pr = p->pressure[i] + delta * (rho_bar - rho0);
                p->pressure[i] = (clamp && pr < 0.0f) ? 0.0f : pr;
                p->density[i] = rho;
                sum += err > 0.0f ? err : 0.0f;
                float bin = err > 0.0f ? err * inv_width : 0.0f;
                hist[bin < (float)WEIR_HIST_BINS ? (int)bin : WEIR_HIST_BINS]++;
                mx = err > mx ? err : mx;
                if (boff[i + 1] > boff[i]) {
                    near_sum += fabsf(err);
                    near += 1.0;
                }
            }
            part[4 * a] = sum;
            part[4 * a + 1] = mx;
            part[4 * a + 2] = near_sum;
            part[4 * a + 3] = near;
        }
    }
    density_report rep = {0.0, -INFINITY, 0.0, 0.0, 0};
    double near_sum = 0.0, near = 0.0;
    for (int64_t c = 0; c < g->nact; c++) {
        rep.avg += part[4 * c];
        rep.max = part[4 * c + 1] > rep.max ? part[4 * c + 1] : rep.max;
        near_sum += part[4 * c + 2];
        near += part[4 * c + 3];
    }
    rep.avg = n > 0 ? rep.avg / (double)n : 0.0;
    rep.p99 = percentile(s, n, 0.99, rep.max);
    rep.max = n > 0 ? rep.max : 0.0;
    rep.near = (int64_t)near;
    rep.near_avg = near > 0.0 ? near_sum / near : 0.0;
    return rep;
}

/* The container face nearest to x within h: its axis (-1 if none) and plane. */
static inline void nearest_face(const weir_sim *s, float x, float y, float z, int *axis,
                                float *plane)
{
    const float p[3] = {x, y, z};
    float best = s->ker.h;
    for (int k = 0; k < 3; k++) {
        float lo = p[k] - s->box_lo[k], hi = s->box_hi[k] - p[k];
        if (lo < best) {
            best = lo;
            *axis = k;
            *plane = s->box_lo[k];
        }
        if (hi < best) {
            best = hi;
            *axis = k;
            *plane = s->box_hi[k];
        }
    }
}

/* a_p,i = -m / rho0^2 sum_j (p_i + p_j) grad W(x*_i - x*_j)
 *        - (p_i + p_w) / rho0^2 sum_k m_k grad W(x*_i - x_k) + walls:
 * Nie et al. eq. (8) in the symmetric form and Nie et al. eq. (9), p_w the
 * Shepard pressure of the neighbours (see the header). The walls: their
 * tables along each face's normal, the fluid's and the solids' mirror
 * images for the rest (walls.c). */
static void pressure_accel(const weir_sim *s, weir_particles *p, const sums_t *sums)
{
    int64_t n = p->n;
    const float *x = p->pred, *y = x + n, *z = y + n, *pr = p->pressure;
    float *ax = p->acc_p, *ay = ax + n, *az = ay + n;
    const int32_t *off = s->nl.offsets, *boff = s->bnl.offsets;
    const uint16_t *nb = s->nl.indices, *bnb = s->bnl.indices;
    const float rho0 = (float)s->prm.rest_density;
    const float c = (float)s->prm.mass / (rho0 * rho0), inv_rho02 = 1.0f / (rho0 * rho0);
    const double gnorm = sqrt(s->prm.gravity[0] * s->prm.gravity[0]
                              + s->prm.gravity[1] * s->prm.gravity[1]
                              + s->prm.gravity[2] * s->prm.gravity[2]);
    const float inv_pref = gnorm > 0.0 ? (float)(1.0 / (rho0 * gnorm * s->ker.h)) : 0.0f;
    const int64_t hc = s->nl.buf_cap, bc = s->bnl.buf_cap;
    const kernel_t ker = s->ker;
    grad_sum_fn *const grad_sum = sums->grad_sum;
    grad_wall_sum_fn *const grad_wall_sum = sums->grad_wall_sum;
    const grid_t *g = &s->grid;
    const float m = (float)s->prm.mass;
#pragma omp parallel num_threads(s->threads)
    {
        int t = omp_get_thread_num();
        float *hx = s->nl.buf[t], *hy = hx + hc, *hz = hy + hc, *hp = hz + hc;
        float *bx = s->bnl.buf[t], *by = bx + bc, *bz = by + bc, *bm = bz + bc;
#pragma omp for schedule(dynamic, 1)
        for (int64_t a = 0; a < g->nact; a++) {
            halo_copy(&s->nl, a, x, n, 3, hx);
            halo_copy(&s->nl, a, pr, n, 1, hp);
            boundary_halo(s, a, bx);
            if (s->moving)
                memset(s->body_acc + 6 * s->bnd.nbody * a, 0,
                       sizeof(double) * 6 * (size_t)s->bnd.nbody);
            const int64_t first = g->act_first[a];
            for (int64_t i = first; i < g->act_first[a + 1]; i++) {
                float pi = pr[i], bsx = 0.0f, bsy = 0.0f, bsz = 0.0f;
                for (int32_t k = boff[i]; k < boff[i + 1]; k++) {
                    int32_t j = bnb[k];
                    float dx = x[i] - bx[j], dy = y[i] - by[j], dz = z[i] - bz[j];
                    float r = sqrtf(dx * dx + dy * dy + dz * dz);
                    if (r <= 0.0f)
                        continue;
                    float f = bm[j] * kernel_grad_scale(&ker, r);
                    bsx += f * dx;
                    bsy += f * dy;
                    bsz += f * dz;
                }
                float sum[3], gw[3] = {0.0f, 0.0f, 0.0f}, pw = pi;
                const int faces = walls_near(s, x[i], y[i], z[i]);
                if (faces)
                    walls_gradient(s, x[i], y[i], z[i], gw);
                const int walled = gw[0] != 0.0f || gw[1] != 0.0f || gw[2] != 0.0f
                                   || boff[i + 1] > boff[i];
                const int near = walled && faces;
                int axis = -1;
                float plane = 0.0f, img[3], hydro = pi * inv_pref;
                hydro = hydro > 1.0f ? 1.0f : (hydro > 0.0f ? hydro : 0.0f);
                if (walled) {
                    nearest_face(s, x[i], y[i], z[i], &axis, &plane);
                    grad_wall_sum(hx, hy, hz, hp, nb, off[i], off[i + 1], i - first, &ker, axis,
                                  plane, axis >= 0 ? hydro * rho0 * (float)s->prm.gravity[axis]
                                                   : 0.0f,
                                  sum, &pw, img);
                } else {
                    grad_sum(hx, hy, hz, hp, nb, off[i], off[i + 1], i - first, &ker, sum);
                }
                float extra[3] = {0.0f, 0.0f, 0.0f};
                if (near) {
                    const float xi[3] = {x[i], y[i], z[i]};
                    float wi[3] = {0.0f, 0.0f, 0.0f}, wn[3] = {0.0f, 0.0f, 0.0f}, bi[3], sup[3];
                    if (faces > 1)  /* one face: grad_wall_sum took its images */
                        walls_images(s, hx, hy, hz, hp, nb, off[i], off[i + 1], i - first,
                                     hydro, axis, plane, wi, wn);
                    for (int a = 0; a < 3; a++)  /* the nearest face's images, from the sum */
                        (a == axis ? wn : wi)[a] += img[a];
                    walls_support(s, x[i], y[i], z[i], sup);
                    sum[0] += wi[0];
                    sum[1] += wi[1];
                    sum[2] += wi[2];
                    /* along each face's normal the harder push: the tables' wall or the images */
                    const float cw0 = (pi + pw) * inv_rho02;
                    for (int a = 0; a < 3; a++) {
                        if (gw[a] == 0.0f)
                            continue;
                        float tables = cw0 * gw[a] + hydro * sup[a], images = -c * wn[a];
                        float in = gw[a] > 0.0f ? 1.0f : -1.0f;
                        extra[a] = in * tables > in * images ? tables : images;
                        gw[a] = 0.0f;  /* taken */
                    }
                    if (boff[i + 1] > boff[i]) {
                        walls_solid_images(s, bx, bc, bnb, boff[i], boff[i + 1], xi, bi, NULL);
                        bsx += bi[0];
                        bsy += bi[1];
                        bsz += bi[2];
                    }
                }
                const float cw = (pi + pw) * inv_rho02;
                ax[i] = -c * sum[0] + cw * (gw[0] - bsx) + extra[0];
                ay[i] = -c * sum[1] + cw * (gw[1] - bsy) + extra[1];
                az[i] = -c * sum[2] + cw * (gw[2] - bsz) + extra[2];
                if (s->moving && boff[i + 1] > boff[i])
                    body_reaction(s, bx, bc, bnb + boff[i], boff[i + 1] - boff[i], x[i], y[i],
                                  z[i], NULL, m * cw, s->body_acc + 6 * s->bnd.nbody * a);
            }
        }
    }
    if (s->moving)
        bodies_sum(s, s->body_acc, s->body_force);
}

/* v += dt (a_ext + a_p); x += dt v; keep x inside the box (a safety net: the
 * wall force keeps particles r away). The start of the step goes to pred.
 * Fills the maximum speed and acceleration (NaN if any velocity is not
 * finite), kinetic energy and flying count of st. */
static void integrate(weir_sim *s, weir_particles *p, weir_stats *st)
{
    int64_t n = p->n;
    const float dt = (float)s->prm.time_step;
    float lo[3], hi[3];
    for (int k = 0; k < 3; k++) {
        lo[k] = (float)s->prm.box_min[k];
        hi[k] = (float)s->prm.box_max[k];
    }
    const int32_t *off = s->nl.offsets;
    const float fly2 = (float)(WEIR_FLY_SPEED * WEIR_FLY_SPEED);
    const int64_t chunks = (n + WEIR_CHUNK - 1) / WEIR_CHUNK;
    double *part = s->chunk_sums;
    float vmax2 = 0.0f, amax2 = 0.0f;
    int bad = 0;
    int64_t flying = 0;
#pragma omp parallel for num_threads(s->threads) schedule(dynamic, 1) \
    reduction(max : vmax2, amax2) reduction(| : bad) reduction(+ : flying)
    for (int64_t c = 0; c < chunks; c++) {
        double ke = 0.0;
        int64_t end = (c + 1) * WEIR_CHUNK < n ? (c + 1) * WEIR_CHUNK : n;
        for (int64_t i = c * WEIR_CHUNK; i < end; i++) {
            float v2 = 0.0f, a2 = 0.0f;
            for (int k = 0; k < 3; k++) {
                int64_t a = k * n + i;
                p->pred[a] = p->pos[a];  /* where it started, for boundary_keep_out */
                float acc = p->acc_ext[a] + p->acc_p[a];
                float v = p->vel[a] + dt * acc;
                a2 += acc * acc;
                float x = p->pos[a] + dt * v;
                box_clamp(&x, &v, lo[k], hi[k]);
                p->vel[a] = v;
                p->pos[a] = x;
                v2 += v * v;
            }
            bad |= !(v2 < INFINITY);
            vmax2 = v2 > vmax2 ? v2 : vmax2;
            amax2 = a2 > amax2 ? a2 : amax2;
            ke += v2;
            flying += (off[i + 1] - off[i] < WEIR_FLY_NEIGHBORS) && v2 > fly2;
        }
        part[c] = ke;
    }
    double ke = 0.0;
    for (int64_t c = 0; c < chunks; c++)
        ke += part[c];
    st->kinetic_energy = 0.5 * s->prm.mass * ke;
    st->flying = flying;
    st->max_speed = bad ? NAN : sqrt((double)vmax2);
    st->max_acceleration = bad ? NAN : sqrt((double)amax2);
}

int pcisph_step(weir_sim *s, weir_particles *p, weir_stats *st)
{
    memset(st, 0, sizeof(*st));
    st->threads = s->threads;
    double t0 = omp_get_wtime();
    grid_sort(s, p);
    double t1 = omp_get_wtime();
    if (neighbors_build(s, p))
        return 1;
    double t2 = omp_get_wtime();
    /* the neighbour sums (AVX2 or scalar) and the model's direct forcing, if
     * it has one, chosen once per step */
    const sums_t *sums = s->simd ? &sums_simd : &sums_scalar;
    external_forces(s, p, sums);
    double t3 = omp_get_wtime();
    void (*correct)(const weir_sim *, const weir_particles *, const float *, float *, float *) =
        s->bnd.n > 0 ? s->model->correct : NULL;
    int it = 0;
    density_report rep = {0.0, 0.0, 0.0, 0.0, 0};
    while (it < s->prm.max_iterations) {
        predict(s, p);
        if (correct)
            correct(s, p, p->pos, p->pred, NULL);
        rep = density_pressure(s, p, sums);
        pressure_accel(s, p, sums);
        it++;
        if (it >= s->prm.min_iterations && rep.avg < s->prm.density_error
            && rep.p99 < s->prm.density_error_p99)
            break;
    }
    double t4 = omp_get_wtime();
    integrate(s, p, st);
    /* the moving solids take the reaction to what keeps the fluid out of them */
    if (s->moving)
        memset(s->body_acc_kept, 0, sizeof(double) * 6 * (size_t)(s->bnd.nbody * s->grid.nact));
    if (correct)
        correct(s, p, p->pred, p->pos, p->vel);
    st->kept_out = surface_keep_out(s, p, p->pred);
    if (s->moving)
        bodies_sum(s, s->body_acc_kept, s->body_kept);
    double t5 = omp_get_wtime();
    double vmax = st->max_speed;
    st->iterations = it;
    st->avg_density_error = rep.avg;
    st->max_density_error = rep.max;
    st->p99_density_error = rep.p99;
    st->near_boundary = rep.near;
    st->near_boundary_error = rep.near_avg;
    st->neighbor_pairs = s->nl.offsets[p->n];
    st->boundary_pairs = s->bnl.offsets[p->n];
    st->t_sort = t1 - t0;
    st->t_neighbors = t2 - t1;
    st->t_forces = t3 - t2;
    st->t_solve = t4 - t3;
    st->t_integrate = t5 - t4;
    if (isnan(vmax)) {
        weir_set_error("a velocity became NaN or infinite (the simulation blew up); "
                       "lower time_step");
        return 2;
    }
    return 0;
}
