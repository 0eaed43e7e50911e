/* surface.cpp: a narrow-band level set of a frame of particles.
 *
 * The surface is the closing of the particles' balls of radius r: the union
 * U of balls of radius 2r, eroded by r. At the rest spacing 2r balls of
 * radius r only touch and their union is porous; balls of radius 2r overlap,
 * and the erosion brings the outer surface back to r beyond the outermost
 * particles. U is a union of 2r-balls, so it is its own opening by r-balls,
 * and the signed distance to the eroded set is SDF_U + r (exact outside U
 * and inside the eroded set):
 *   outside U   phi = min_j |x - p_j| - 2r + r,
 *   inside U    phi = r - dist(x, outside of U),
 * where dist(x, outside of U) is min over the exterior voxels y within a
 * voxel of U of |x - y| - d(y), d(y) = min_j |y - p_j| - 2r: each y is the
 * centre of a ball of radius d(y) outside U. (Points sampled on U's
 * boundary instead leave ridges between samples that mesh non-manifold.)
 *
 * Work is done per OpenVDB leaf (8^3 voxels), only where the band can be:
 * leaves within reach of a particle, except "deep" leaves, whose own and
 * neighbouring leaves all hold at least 3/4 of the particles they hold at
 * rest. Deep leaves are inside by sign flood fill. (OpenVDB's
 * ParticlesToLevelSet rasterises every ball whole; at radius 2r every
 * particle's Voronoi cell stays in the band and the interior costs most.)
 * A pocket of air inside the deep region, narrower than a leaf, is filled.
 *
 * The same pass keeps each voxel's nearest particle, for the velocity and
 * density grids. Distances are in voxel units until the grid is written.
 */
#include "surface.h"

#include <openvdb/tools/Prune.h>
#include <openvdb/tools/SignedFloodFill.h>

#include <tbb/parallel_for.h>

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>
#include <unordered_set>

namespace weir_vdb {
namespace {

using openvdb::Coord;
using LeafT = openvdb::FloatTree::LeafNodeType;
constexpr int LEAF = 8;           /* voxels per leaf side */
constexpr int LEAF_VOXELS = 512;
constexpr float SEED_DEPTH = 1.0f; /* exterior voxels within this of U seed the inside:
                                      every one 6-adjacent to an inside voxel */
constexpr double FULL = 0.75;      /* share of the rest count that makes a leaf full */

int leaf_floor(int v) { return v >= 0 ? v / LEAF : -((-v + LEAF - 1) / LEAF); }

struct Geometry {
    float ball;      /* 2r */
    float erosion;   /* r */
    float band;      /* half width */
    float reach;     /* the exterior distance evaluated: ball + max(band - erosion, seed) */
    float inner;     /* depth inside U evaluated: erosion + band */
    int leaf_reach;  /* leaves to look at around a leaf for particles */
    int leaf_inner;  /* ... and for seeds */
};

/* Particles binned by leaf: origin -> indices. */
using Bins = decltype(Surface::particles);

Bins bin_particles(const float *pos, size_t n, double dx) {
    Bins bins;
    bins.reserve(n / 4 + 1);
    const double inv = 1.0 / dx;
    for (size_t i = 0; i < n; ++i) {
        const float *q = pos + 3 * i;
        int ijk[3];
        for (int k = 0; k < 3; ++k) {
            const double v = std::floor(q[k] * inv + 0.5);
            if (!(std::abs(v) < 1e8))
                throw std::runtime_error("particle " + std::to_string(i) +
                                         " is too far from the origin or not finite");
            ijk[k] = LEAF * leaf_floor(int(v));
        }
        bins[Coord(ijk[0], ijk[1], ijk[2])].push_back(uint32_t(i));
    }
    return bins;
}

/* The voxels of a leaf within r of p (leaf-local index space), per axis;
 * false if there are none. */
bool clip(const double p[3], double r, int lo[3], int hi[3]) {
    for (int k = 0; k < 3; ++k) {
        lo[k] = std::max(0, int(std::ceil(p[k] - r)));
        hi[k] = std::min(LEAF - 1, int(std::floor(p[k] + r)));
        if (lo[k] > hi[k]) return false;
    }
    return true;
}

template <typename F>
void for_neighbours(const Coord &origin, int reach, F &&f) {
    for (int a = -reach; a <= reach; ++a)
        for (int b = -reach; b <= reach; ++b)
            for (int c = -reach; c <= reach; ++c)
                f(origin.offsetBy(a * LEAF, b * LEAF, c * LEAF));
}

/* The leaves to evaluate: within reach of a particle and not deep. */
std::vector<Coord> band_leaves(const Bins &bins, const Geometry &g, double rest,
                               Surface &s) {
    const size_t full = size_t(std::max(1.0, std::ceil(FULL * rest)));
    auto is_full = [&](const Coord &o) {
        const auto it = bins.find(o);
        return it != bins.end() && it->second.size() >= full;
    };
    std::unordered_map<Coord, bool> seen;  /* occupied leaf -> deep */
    const int deep_reach = std::max(g.leaf_reach, g.leaf_inner);
    for (const auto &[origin, members] : bins) {
        bool deep = members.size() >= full;
        for_neighbours(origin, deep_reach, [&](const Coord &o) { deep = deep && is_full(o); });
        if (deep) s.deep.push_back(origin);
        seen.emplace(origin, deep);
    }
    std::unordered_set<Coord> candidates;
    for (const auto &[origin, members] : bins)
        for_neighbours(origin, g.leaf_reach, [&](const Coord &o) {
            const auto it = seen.find(o);
            if (it == seen.end() || !it->second) candidates.insert(o);
        });
    std::vector<Coord> leaves(candidates.begin(), candidates.end());
    std::sort(leaves.begin(), leaves.end());
    return leaves;
}

/* Nearest particle and its distance for every voxel of one leaf. */
void nearest_in_leaf(const Coord &origin, const Bins &bins, const float *pos, double inv_dx,
                     const Geometry &g, float *dist, uint32_t *nearest) {
    std::fill(dist, dist + LEAF_VOXELS, g.reach * g.reach);
    std::fill(nearest, nearest + LEAF_VOXELS, NO_PARTICLE);
    for_neighbours(origin, g.leaf_reach, [&](const Coord &o) {
        const auto it = bins.find(o);
        if (it == bins.end()) return;
        for (const uint32_t i : it->second) {
            const float *q = pos + 3 * size_t(i);
            const double p[3] = {q[0] * inv_dx - origin.x(), q[1] * inv_dx - origin.y(),
                                 q[2] * inv_dx - origin.z()};
            int lo[3], hi[3];
            if (!clip(p, g.reach, lo, hi)) continue;
            const float r2 = g.reach * g.reach, pz = float(p[2]);
            for (int x = lo[0]; x <= hi[0]; ++x)
                for (int y = lo[1]; y <= hi[1]; ++y) {
                    const float dxy2 = float((x - p[0]) * (x - p[0]) + (y - p[1]) * (y - p[1]));
                    if (dxy2 >= r2) continue;
                    float *row = dist + (x << 6) + (y << 3);
                    uint32_t *nrow = nearest + (x << 6) + (y << 3);
                    for (int z = 0; z < LEAF; ++z) {  /* whole rows: vectorised */
                        const float d2 = dxy2 + (float(z) - pz) * (float(z) - pz);
                        const bool closer = d2 < row[z];
                        row[z] = closer ? d2 : row[z];
                        nrow[z] = closer ? i : nrow[z];
                    }
                }
        }
    });
    for (int v = 0; v < LEAF_VOXELS; ++v) dist[v] = std::sqrt(dist[v]);
}

/* An exterior voxel y near U (index space) and d(y) in voxels: the centre
 * and radius of a ball outside U. */
struct Seed {
    float x, y, z, depth;
};

/* Signed distance (voxels) to the eroded set for every voxel of a leaf. */
void phi_in_leaf(const Coord &origin, const float *dist,
                 const std::unordered_map<Coord, std::vector<Seed>> &seeds,
                 const Geometry &g, float *phi) {
    float best[LEAF_VOXELS];  /* dist(x, outside of U), up to g.inner */
    bool any_inside = false;
    for (int v = 0; v < LEAF_VOXELS; ++v) {
        best[v] = g.inner;
        any_inside = any_inside || dist[v] < g.ball;
    }
    if (any_inside)
        for_neighbours(origin, g.leaf_inner, [&](const Coord &o) {
            const auto it = seeds.find(o);
            if (it == seeds.end()) return;
            for (const Seed &sd : it->second) {
                const double p[3] = {sd.x - origin.x(), sd.y - origin.y(), sd.z - origin.z()};
                const float reach = g.inner + sd.depth;
                int lo[3], hi[3];
                if (!clip(p, reach, lo, hi)) continue;
                const float pz = float(p[2]), reach2 = reach * reach;
                for (int x = lo[0]; x <= hi[0]; ++x)
                    for (int y = lo[1]; y <= hi[1]; ++y) {
                        const float dxy2 =
                            float((x - p[0]) * (x - p[0]) + (y - p[1]) * (y - p[1]));
                        if (dxy2 >= reach2) continue;
                        float *row = best + (x << 6) + (y << 3);
                        for (int z = 0; z < LEAF; ++z)  /* whole rows: vectorised */
                            row[z] = std::min(
                                row[z], std::sqrt(dxy2 + (float(z) - pz) * (float(z) - pz)) -
                                            sd.depth);
                    }
            }
        });
    for (int v = 0; v < LEAF_VOXELS; ++v)
        phi[v] = dist[v] >= g.ball ? dist[v] - g.ball + g.erosion : g.erosion - best[v];
}

}  // namespace

Surface build_surface(const float *pos, size_t n, double radius, double voxel_size,
                      float half_width) {
    Surface s;
    const double inv_dx = 1.0 / voxel_size;
    Geometry g;
    g.ball = float(2.0 * radius * inv_dx);
    g.erosion = float(radius * inv_dx);
    g.band = half_width;
    g.reach = g.ball + std::max(g.band - g.erosion, SEED_DEPTH);
    g.inner = g.erosion + g.band;
    g.leaf_reach = int(std::ceil(g.reach / LEAF));
    g.leaf_inner = int(std::ceil((g.inner + SEED_DEPTH) / LEAF));
    const double rest = std::pow(LEAF / g.ball, 3.0);  /* particles per leaf at spacing 2r */

    s.particles = bin_particles(pos, n, voxel_size);
    const Bins &bins = s.particles;
    const std::vector<Coord> leaves = band_leaves(bins, g, rest, s);
    const size_t m = leaves.size();
    std::vector<float> dist(m * LEAF_VOXELS);
    s.nearest.resize(m * LEAF_VOXELS);
    tbb::parallel_for(size_t(0), m, [&](size_t k) {
        nearest_in_leaf(leaves[k], bins, pos, inv_dx, g, &dist[k * LEAF_VOXELS],
                        &s.nearest[k * LEAF_VOXELS]);
    });

    /* Seeds: the exterior voxels within SEED_DEPTH of U, per leaf. */
    std::vector<std::vector<Seed>> seed_lists(m);
    tbb::parallel_for(size_t(0), m, [&](size_t k) {
        const float *d = &dist[k * LEAF_VOXELS];
        for (int v = 0; v < LEAF_VOXELS; ++v) {
            const float depth = d[v] - g.ball;
            if (!(depth >= 0.0f && depth < SEED_DEPTH)) continue;
            const Coord c = leaves[k].offsetBy(v >> 6, (v >> 3) & 7, v & 7);
            seed_lists[k].push_back({float(c.x()), float(c.y()), float(c.z()), depth});
        }
    });
    std::unordered_map<Coord, std::vector<Seed>> seeds;
    for (size_t k = 0; k < m; ++k) {
        s.slot.emplace(leaves[k], uint32_t(k));
        if (!seed_lists[k].empty()) seeds.emplace(leaves[k], std::move(seed_lists[k]));
    }

    /* Level set leaves, built apart in parallel and added in order. */
    const float band = float(half_width * voxel_size);
    std::vector<LeafT *> built(m, nullptr);
    tbb::parallel_for(size_t(0), m, [&](size_t k) {
        float phi[LEAF_VOXELS];
        phi_in_leaf(leaves[k], &dist[k * LEAF_VOXELS], seeds, g, phi);
        auto *leaf = new LeafT(leaves[k], band, false);
        for (int v = 0; v < LEAF_VOXELS; ++v) {
            const float w = phi[v] * float(voxel_size);
            if (w >= band)
                leaf->setValueOff(v, band);
            else if (w <= -band)
                leaf->setValueOff(v, -band);
            else
                leaf->setValueOn(v, w);
        }
        built[k] = leaf;
    });
    s.sdf = openvdb::createLevelSet<openvdb::FloatGrid>(voxel_size, half_width);
    auto &tree = s.sdf->tree();
    for (LeafT *leaf : built) tree.addLeaf(leaf);
    openvdb::tools::signedFloodFill(tree);
    openvdb::tools::pruneLevelSet(tree);
    return s;
}

}  // namespace weir_vdb
