/* weir_vdb.h: Weir's OpenVDB export behind a C ABI (csrc/vdb/weir_vdb.cpp).
 *
 * The text between the cdef markers is what build.py hands to cffi's cdef()
 * for the weir._weir_vdb extension. Keep it plain C declarations.
 *
 * Unlike the core (3, n) layout, the arrays here are (n, 3) rows of x, y, z:
 * the layout the bake hands to its writers. All memory is the caller's.
 * Every function returning int gives 0 on success and non-zero on failure;
 * weir_vdb_last_error() then holds the message (a C++ exception's what()).
 */
#ifndef WEIR_VDB_H
#define WEIR_VDB_H

#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

/* cdef-begin */
typedef struct {
    int64_t n;
    const float *pos;         /* (n, 3) positions [m] */
    const float *vel;         /* (n, 3) velocities [m/s] */
    const float *density;     /* (n) SPH density [kg/m^3]; may be NULL for meshes */
    const int32_t *id;        /* (n) particle ids; may be NULL for meshes */
    double radius;            /* particle radius r [m] */
    double voxel_size;        /* [m] */
} weir_vdb_particles;

typedef struct {
    const char *key;
    int32_t kind;             /* 0 string, 1 int64, 2 double, 3 bool */
    const char *text;
    int64_t integer;
    double real;
} weir_vdb_meta;

/* Write one frame: the .vdb file (grids surface, vel, density, points) to
 * vdb_path and the surface mesh to mesh_path (format 0: binary PLY with
 * vx vy vz, 1: OBJ); either path may be NULL. The surface is built once. */
int weir_vdb_write_frame(const char *vdb_path, const char *mesh_path, int32_t mesh_format,
                         const weir_vdb_particles *p, const weir_vdb_meta *meta,
                         int64_t n_meta);
/* For tests: the surface level set's value at m points (m, 3) into out (m). */
int weir_vdb_sample_surface(const weir_vdb_particles *p, const float *xyz, int64_t m,
                            float *out);
const char *weir_vdb_last_error(void);
/* cdef-end */

#ifdef __cplusplus
}
#endif

#endif
