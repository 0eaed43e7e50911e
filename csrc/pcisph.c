/* pcisph.c: one PCISPH time step (Solenthaler & Pajarola 2009) in the order
 * of the paper's Algorithm 1, with the container by wall weights (walls.c).
 *
 *   neighbours -> non-pressure forces, p = 0, F_p = 0 ->
 *   repeat { predict v*, x*; predict rho*, update p; pressure force }
 *   until the mean compression is below the threshold -> integrate.
 *
 * Pressure force: eq. (3) with rho_i = rho_j = rho0 as in eq. (8), keeping
 * the symmetric sum p_i + p_j rather than eq. (8)'s last line (which sets
 * p_j = p_i and takes their mean). The symmetric sum conserves momentum and
 * is the force delta is derived for (beta's factor 2, methods.md); eq. (8)'s
 * mean would halve the correction per iteration.
 * Viscosity: XSPH, a_i = eps/dt sum_j m/rho0 (v_j - v_i) W_ij, applied as a
 * non-pressure acceleration (not eq. (4): the cubic spline's Laplacian
 * changes sign inside the support).
 * Integration: leap-frog (kick-drift): v += dt a; x += dt v.
 * The density error is the mean over particles of max(rho* - rho0, 0)/rho0:
 * free-surface particles (rho* < rho0) count as zero error, so they cannot
 * cancel compressed ones as a signed mean would.
 */
#include <math.h>
#include <string.h>
#include <omp.h>

#include "internal.h"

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

/* Gravity, XSPH viscosity and the walls' hydrostatic support (walls.c) from
 * the positions and velocities at the start of the step; resets pressure and
 * pressure acceleration. The support is scaled by min(1, p_i / (rho0 |g| h))
 * with the pressure of the previous step: the extrapolation assumes fluid
 * under hydrostatic pressure, which a free or splashing particle is not. */
static void external_forces(const weir_sim *s, weir_particles *p)
{
    int64_t n = p->n;
    const float *x = p->pos, *y = x + n, *z = y + n;
    const float *vx = p->vel, *vy = vx + n, *vz = vy + n;
    float *ax = p->acc_ext, *ay = ax + n, *az = ay + n;
    const int32_t *off = s->nl.offsets, *nb = s->nl.indices;
    const float c = (float)(s->prm.viscosity / s->prm.time_step * s->prm.mass
                            / s->prm.rest_density);
    const float gx = (float)s->prm.gravity[0], gy = (float)s->prm.gravity[1],
                gz = (float)s->prm.gravity[2];
    const double gnorm = sqrt(gx * gx + gy * gy + gz * gz);
    const float inv_pref = gnorm > 0.0 ? (float)(1.0 / (s->prm.rest_density * gnorm * s->ker.h))
                                       : 0.0f;
    const kernel_t ker = s->ker;
#pragma omp parallel for num_threads(s->threads) schedule(static)
    for (int64_t i = 0; i < n; i++) {
        float sx = 0.0f, sy = 0.0f, sz = 0.0f, sup[3];
        for (int32_t k = off[i]; k < off[i + 1]; k++) {
            int32_t j = nb[k];
            float dx = x[i] - x[j], dy = y[i] - y[j], dz = z[i] - z[j];
            float w = kernel_w(&ker, sqrtf(dx * dx + dy * dy + dz * dz));
            sx += (vx[j] - vx[i]) * w;
            sy += (vy[j] - vy[i]) * w;
            sz += (vz[j] - vz[i]) * w;
        }
        walls_support(s, x[i], y[i], z[i], sup);
        float f = p->pressure[i] * inv_pref;
        f = f > 1.0f ? 1.0f : (f > 0.0f ? f : 0.0f);
        ax[i] = gx + c * sx + f * sup[0];
        ay[i] = gy + c * sy + f * sup[1];
        az[i] = gz + c * sz + f * sup[2];
        p->pressure[i] = 0.0f;
    }
    memset(p->acc_p, 0, sizeof(float) * 3 * n);
}

/* x* = x + dt (v + dt (a_ext + a_p)) */
static void predict(const weir_sim *s, weir_particles *p)
{
    int64_t n3 = 3 * p->n;
    const float dt = (float)s->prm.time_step;
    const float *x = p->pos, *v = p->vel, *ae = p->acc_ext, *ap = p->acc_p;
    float *xp = p->pred;
#pragma omp parallel for num_threads(s->threads) schedule(static)
    for (int64_t i = 0; i < n3; i++)
        xp[i] = x[i] + dt * (v[i] + dt * (ae[i] + ap[i]));
}

/* rho*_i from predicted positions (eq. (2) plus the walls), p_i += delta
 * (rho*_i - rho0). Returns the mean compression; *max_err gets the maximum
 * signed error. Per-thread partial sums are added in thread order, so the
 * result is the same on every run with the same thread count. */
static double density_pressure(weir_sim *s, weir_particles *p, double *max_err)
{
    int64_t n = p->n;
    const float *x = p->pred, *y = x + n, *z = y + n;
    const int32_t *off = s->nl.offsets, *nb = s->nl.indices;
    const float m = (float)s->prm.mass, rho0 = (float)s->prm.rest_density;
    const float delta = (float)s->delta, inv_rho0 = 1.0f / rho0;
    const int clamp = s->prm.clamp_pressure;
    const kernel_t ker = s->ker;
    double *part = s->partial;
    for (int t = 0; t < s->threads; t++) {
        part[t * WEIR_PAD] = 0.0;
        part[t * WEIR_PAD + 1] = -INFINITY;
    }
#pragma omp parallel num_threads(s->threads)
    {
        double sum = 0.0, mx = -INFINITY;
#pragma omp for schedule(static)
        for (int64_t i = 0; i < n; i++) {
            float w = ker.w0;
            for (int32_t k = off[i]; k < off[i + 1]; k++) {
                int32_t j = nb[k];
                float dx = x[i] - x[j], dy = y[i] - y[j], dz = z[i] - z[j];
                w += kernel_w(&ker, sqrtf(dx * dx + dy * dy + dz * dz));
            }
            float rho = m * w + walls_density(s, x[i], y[i], z[i]);
            float err = (rho - rho0) * inv_rho0;
            float pr = p->pressure[i] + delta * (rho - rho0);
            p->pressure[i] = (clamp && pr < 0.0f) ? 0.0f : pr;
            p->density[i] = rho;
            sum += err > 0.0f ? err : 0.0f;
            mx = err > mx ? err : mx;
        }
        int t = omp_get_thread_num();
        part[t * WEIR_PAD] = sum;
        part[t * WEIR_PAD + 1] = mx;
    }
    double total = 0.0, mx = -INFINITY;
    for (int t = 0; t < s->threads; t++) {
        total += part[t * WEIR_PAD];
        mx = part[t * WEIR_PAD + 1] > mx ? part[t * WEIR_PAD + 1] : mx;
    }
    *max_err = n > 0 ? mx : 0.0;
    return n > 0 ? total / (double)n : 0.0;
}

/* a_p,i = -m / rho0^2 sum_j (p_i + p_j) grad W(x*_i - x*_j) + wall term. */
static void pressure_accel(const weir_sim *s, weir_particles *p)
{
    int64_t n = p->n;
    const float *x = p->pred, *y = x + n, *z = y + n, *pr = p->pressure;
    float *ax = p->acc_p, *ay = ax + n, *az = ay + n;
    const int32_t *off = s->nl.offsets, *nb = s->nl.indices;
    const float rho0 = (float)s->prm.rest_density;
    const float c = (float)s->prm.mass / (rho0 * rho0), cw = 2.0f / (rho0 * rho0);
    const kernel_t ker = s->ker;
#pragma omp parallel for num_threads(s->threads) schedule(static)
    for (int64_t i = 0; i < n; i++) {
        float sx = 0.0f, sy = 0.0f, sz = 0.0f, pi = pr[i];
        for (int32_t k = off[i]; k < off[i + 1]; k++) {
            int32_t j = nb[k];
            float dx = x[i] - x[j], dy = y[i] - y[j], dz = z[i] - z[j];
            float r = sqrtf(dx * dx + dy * dy + dz * dz);
            if (r <= 0.0f)
                continue;
            float f = (pi + pr[j]) * kernel_grad_scale(&ker, r);
            sx += f * dx;
            sy += f * dy;
            sz += f * dz;
        }
        float g[3];
        walls_gradient(s, x[i], y[i], z[i], g);
        ax[i] = -c * sx + cw * pi * g[0];
        ay[i] = -c * sy + cw * pi * g[1];
        az[i] = -c * sz + cw * pi * g[2];
    }
}

/* v += dt (a_ext + a_p); x += dt v; keep x inside the box (a safety net: the
 * wall force keeps particles r away). Returns the maximum speed, or NaN if
 * any velocity is not finite. */
static double integrate(const weir_sim *s, weir_particles *p)
{
    int64_t n = p->n;
    const float dt = (float)s->prm.time_step;
    float lo[3], hi[3];
    for (int k = 0; k < 3; k++) {
        lo[k] = (float)s->prm.box_min[k];
        hi[k] = (float)s->prm.box_max[k];
    }
    float vmax2 = 0.0f;
    int bad = 0;
#pragma omp parallel for num_threads(s->threads) schedule(static) \
    reduction(max : vmax2) reduction(| : bad)
    for (int64_t i = 0; i < n; i++) {
        float v2 = 0.0f;
        for (int k = 0; k < 3; k++) {
            int64_t a = k * n + i;
            float v = p->vel[a] + dt * (p->acc_ext[a] + p->acc_p[a]);
            float x = p->pos[a] + dt * v;
            if (x < lo[k]) {
                x = lo[k];
                v = v < 0.0f ? 0.0f : v;
            } else if (x > hi[k]) {
                x = hi[k];
                v = v > 0.0f ? 0.0f : v;
            }
            p->vel[a] = v;
            p->pos[a] = x;
            v2 += v * v;
        }
        bad |= !(v2 < INFINITY);
        vmax2 = v2 > vmax2 ? v2 : vmax2;
    }
    return bad ? NAN : sqrt((double)vmax2);
}

int pcisph_step(weir_sim *s, weir_particles *p, weir_stats *st)
{
    memset(st, 0, sizeof(*st));
    st->threads = s->threads;
    double t0 = omp_get_wtime();
    grid_sort(s, p);
    double t1 = omp_get_wtime();
    if (grid_neighbors(s, p))
        return 1;
    double t2 = omp_get_wtime();
    external_forces(s, p);
    double t3 = omp_get_wtime();
    int it = 0;
    double avg = 0.0, mx = 0.0;
    while (it < s->prm.max_iterations) {
        predict(s, p);
        avg = density_pressure(s, p, &mx);
        pressure_accel(s, p);
        it++;
        if (it >= s->prm.min_iterations && avg < s->prm.density_error)
            break;
    }
    double t4 = omp_get_wtime();
    double vmax = integrate(s, p);
    double t5 = omp_get_wtime();
    st->iterations = it;
    st->avg_density_error = avg;
    st->max_density_error = mx;
    st->max_speed = vmax;
    st->neighbor_pairs = s->nl.offsets[p->n];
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
