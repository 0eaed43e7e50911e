/* boundary.c: solids of any shape as one layer of boundary particles, and
 * the table of boundary models behind one interface (internal.h).
 *
 * Every model shares the sums of pcisph.c: boundary particle k adds
 * m_k W(x*_i - x_k) to the fluid density (Nie et al. eq. (7)) and acts in
 * the pressure force as fluid at p_i (eq. (9)). A model decides the masses
 * m_k (set-up, or where solids move) and may correct positions and
 * velocities after the prediction and after the integration (direct
 * forcing). The step picks the model once, never inside a loop.
 *
 *   boundary_nie.c     the paper's weighted masses, eqs. (5)-(6)
 *   boundary_ihmsen.c  the baseline: frozen fluid particles and direct
 *                      forcing (Ihmsen, Akinci, Gissler, Teschner 2010)
 */
#include <string.h>

#include "internal.h"

/* In the order of weir_method (weir.h). */
static const boundary_model *const models[WEIR_METHOD_COUNT] = {
    [WEIR_METHOD_NIE] = &boundary_nie,
    [WEIR_METHOD_IHMSEN] = &boundary_ihmsen,
};

const boundary_model *boundary_model_of(int32_t method)
{
    return method >= 0 && method < WEIR_METHOD_COUNT ? models[method] : NULL;
}

int boundary_set(weir_sim *s, weir_boundary *b)
{
    if (b->n < 0 || b->n > INT32_MAX - 1
        || (b->n > 0 && (!b->pos || !b->normal || !b->spacing || !b->mass))) {
        weir_set_error("boundary: %lld particles or NULL arrays", (long long)b->n);
        return 1;
    }
    int64_t before = s->bnd.n;
    s->bnd = *b;
    if (b->n == 0) {
        /* the offsets start zeroed (calloc, pages not yet resident): clear
         * them only if an earlier boundary filled them */
        if (before > 0)
            memset(s->bnl.offsets, 0, sizeof(int32_t) * (s->capacity + 1));
        return 0;
    }
    for (int64_t i = 0; i < b->n; i++)
        if (!(b->spacing[i] > 0.0f)) {
            weir_set_error("boundary: particle %lld has spacing %g, must be > 0", (long long)i,
                           (double)b->spacing[i]);
            return 1;
        }
    if (grid_sort_boundary(s, &s->bnd))
        return 1;
    s->model->masses(s);
    return 0;
}
