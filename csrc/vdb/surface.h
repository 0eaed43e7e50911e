/* surface.h: the liquid surface of a frame of particles as an OpenVDB level
 * set, built only in the leaves near the surface (csrc/vdb/surface.cpp). */
#ifndef WEIR_VDB_SURFACE_H
#define WEIR_VDB_SURFACE_H

#include <openvdb/openvdb.h>

#include <cstdint>
#include <unordered_map>
#include <vector>

namespace weir_vdb {

constexpr uint32_t NO_PARTICLE = UINT32_MAX;

struct Surface {
    openvdb::FloatGrid::Ptr sdf;  /* "surface": narrow band, negative inside */
    /* Per evaluated leaf (origin -> slot): each voxel's nearest particle,
     * NO_PARTICLE beyond the reach of every particle. */
    std::unordered_map<openvdb::Coord, uint32_t> slot;
    std::vector<uint32_t> nearest;       /* 512 per slot */
    /* The particles of each leaf that holds any (origin -> indices), and
     * the leaves deep inside the liquid, which are not evaluated. */
    std::unordered_map<openvdb::Coord, std::vector<uint32_t>> particles;
    std::vector<openvdb::Coord> deep;
};

/* The level set of the closing of the particles' balls of radius r: the
 * union of balls of radius 2r eroded by r, with a band of half_width voxels
 * each side. pos is (n, 3); radius and voxel_size in m. */
Surface build_surface(const float *pos, size_t n, double radius, double voxel_size,
                      float half_width);

}  // namespace weir_vdb

#endif
