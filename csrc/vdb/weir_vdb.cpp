/* weir_vdb.cpp: OpenVDB caches of a frame of particles, behind a C ABI.
 *
 * One surface per frame, shared by the .vdb writer and the mesh writer:
 *
 *   1. ParticlesToLevelSet (Museth et al., "OpenVDB", SIGGRAPH 2013 course;
 *      the tool rasterises each particle as the signed distance to a sphere
 *      and keeps the union) with spheres of radius 2r, the rest spacing, and
 *      transfer of the closest particle's index into an Index32 grid;
 *   2. levelSetRebuild: an exact signed distance of that union (the raster
 *      is one only outside) r + 3 voxels deep, then phi + r clamped to a
 *      narrow band of 3 voxels: the surface moves r inwards.
 *
 *   Steps 1-2 are a morphological closing of the balls of radius r: at the
 *   rest spacing 2r balls of radius r only touch, so their union is porous
 *   (the holes between lattice neighbours reach 0.73 r deep) and its mesh
 *   would have tunnels; balls of radius 2r overlap and fill them, and the
 *   erosion by r brings the outer surface back to r beyond the outermost
 *   particles, where the union of radius-r balls has it.
 *
 * The other grids come from the closest-particle index of step 1, which
 * covers every voxel inside the raster's band (r + 4 voxels deep):
 *   vel      the closest particle's velocity [m/s] (nearest-particle
 *            transfer, no averaging) in the surface's narrow band (3 voxels
 *            each side: what motion blur and the mesh read; filling the
 *            inside too would cost as much as the rest of the export);
 *   density  the closest particle's SPH density [kg/m^3], on the voxels
 *            inside the surface (level set <= 0), GRID_FOG_VOLUME;
 *   points   a PointDataGrid with v, density, id per particle.
 *
 * The mesh is tools::volumeToMesh at isovalue 0, adaptivity 0, quads split
 * into two triangles, with vel sampled at each vertex (BoxSampler).
 *
 * Every exception is caught at the ABI boundary and its what() kept for
 * weir_vdb_last_error(). Writes check the stream after closing, so a full
 * disk (ENOSPC) is an error naming the path.
 */
#include "weir_vdb.h"

#include <openvdb/openvdb.h>
#include <openvdb/io/Stream.h>
#include <openvdb/points/PointConversion.h>
#include <openvdb/points/PointDataGrid.h>
#include <openvdb/tools/ChangeBackground.h>
#include <openvdb/tools/Interpolation.h>
#include <openvdb/tools/LevelSetRebuild.h>
#include <openvdb/tools/ParticlesToLevelSet.h>
#include <openvdb/tools/PointIndexGrid.h>
#include <openvdb/tools/Prune.h>
#include <openvdb/tools/VolumeToMesh.h>
#include <openvdb/tree/LeafManager.h>

#include <cerrno>
#include <cmath>
#include <cstring>
#include <fstream>
#include <mutex>
#include <stdexcept>
#include <string>
#include <vector>

namespace {

using openvdb::Index32;
using openvdb::Vec3R;
using openvdb::Vec3f;
using Index32Grid = openvdb::FloatGrid::ValueConverter<Index32>::Type;

constexpr float HALF_WIDTH = 3.0f;  /* narrow band, voxels each side */

thread_local std::string last_error;

struct Error : std::runtime_error {
    using std::runtime_error::runtime_error;
};

/* The particle list ParticlesToLevelSet reads; the attribute is the index. */
class ParticleList {
public:
    using PosType = Vec3R;
    ParticleList(const weir_vdb_particles &p, double radius) : p_(p), radius_(radius) {}
    size_t size() const { return size_t(p_.n); }
    void getPos(size_t i, Vec3R &xyz) const {
        const float *q = p_.pos + 3 * i;
        xyz = Vec3R(q[0], q[1], q[2]);
    }
    void getPosRad(size_t i, Vec3R &xyz, openvdb::Real &rad) const {
        getPos(i, xyz);
        rad = radius_;
    }
    void getAtt(size_t i, Index32 &att) const { att = Index32(i); }

private:
    const weir_vdb_particles &p_;
    double radius_;
};

struct Surface {
    openvdb::FloatGrid::Ptr sdf;
    Index32Grid::Ptr closest;
};

void check_particles(const weir_vdb_particles *p) {
    if (p == nullptr || p->pos == nullptr || p->vel == nullptr) throw Error("no particle arrays");
    if (p->n <= 0) throw Error("no particles: cannot build a surface");
    if (p->n > int64_t(UINT32_MAX)) throw Error("too many particles for a 32-bit index");
    if (!(p->radius > 0.0) || !(p->voxel_size > 0.0))
        throw Error("particle radius and voxel size must be positive");
    /* ParticlesToLevelSet skips spheres under 1.5 voxels (its Nyquist limit) */
    if (2.0 * p->radius / p->voxel_size < 1.5)
        throw Error("voxel size " + std::to_string(p->voxel_size) +
                    " m is too coarse for particle radius " + std::to_string(p->radius) +
                    " m (needs at most 4/3 r)");
    /* ... and, silently too, spheres over 100 voxels */
    if (2.0 * p->radius / p->voxel_size > 100.0)
        throw Error("voxel size " + std::to_string(p->voxel_size) +
                    " m is too fine for particle radius " + std::to_string(p->radius) +
                    " m (needs at least r / 50)");
}

/* Move an exact signed distance field's surface `by` inwards and keep a
 * band of `band` each side: phi + by, clamped, as a narrow-band level set. */
void erode(openvdb::FloatGrid &sdf, float by, float band) {
    openvdb::tree::LeafManager<openvdb::FloatTree> leaves(sdf.tree());
    leaves.foreach([&](openvdb::FloatTree::LeafNodeType &leaf, size_t) {
        for (auto it = leaf.beginValueOn(); it; ++it) {
            const float v = *it + by;
            if (v >= band)
                it.setValueOff(), it.setValue(band);
            else if (v <= -band)
                it.setValueOff(), it.setValue(-band);
            else
                it.setValue(v);
        }
    });
    openvdb::tools::changeLevelSetBackground(sdf.tree(), band);
    openvdb::tools::pruneLevelSet(sdf.tree());
}

Surface make_surface(const weir_vdb_particles &p) {
    Surface s;
    /* The raster's band must reach inside past the eroded surface and the
     * sampler's stencil around it (where vel is read): r + 3 + 1 voxels. */
    const float erosion = float(p.radius), dx = float(p.voxel_size);
    const float raster_band = std::ceil(erosion / dx) + HALF_WIDTH + 1.0f;
    s.sdf = openvdb::createLevelSet<openvdb::FloatGrid>(p.voxel_size, raster_band);
    openvdb::tools::ParticlesToLevelSet<openvdb::FloatGrid, Index32> raster(*s.sdf);
    raster.rasterizeSpheres(ParticleList(p, 2.0 * p.radius), 2.0 * p.radius);
    raster.finalize(false);
    s.closest = raster.attributeGrid();
    /* The raster holds min_i |x - p_i| - 2r: the distance to the union
     * outside, but not inside. Rebuild an exact signed distance deep enough
     * inside, then take its -r isosurface (the erosion) as the surface. */
    s.sdf = openvdb::tools::levelSetRebuild(*s.sdf, 0.0f, 1.0f, erosion / dx + HALF_WIDTH);
    erode(*s.sdf, erosion, HALF_WIDTH * dx);
    s.sdf->setName("surface");
    s.sdf->setGridClass(openvdb::GRID_LEVEL_SET);
    return s;
}

openvdb::Vec3fGrid::Ptr make_velocity(const weir_vdb_particles &p, const Surface &s) {
    auto tree = std::make_shared<openvdb::Vec3fTree>(s.closest->tree(), Vec3f(0.0f),
                                                     openvdb::TopologyCopy());
    const auto &ctree = s.closest->tree();
    const auto &stree = s.sdf->tree();
    const float band = HALF_WIDTH * float(p.voxel_size);
    openvdb::tree::LeafManager<openvdb::Vec3fTree> leaves(*tree);
    leaves.foreach([&](openvdb::Vec3fTree::LeafNodeType &leaf, size_t) {
        openvdb::tree::ValueAccessor<const openvdb::FloatTree> sdf(stree);
        const auto *src = ctree.probeConstLeaf(leaf.origin());
        for (auto it = leaf.beginValueOn(); it; ++it) {
            if (!(std::abs(sdf.getValue(it.getCoord())) < band)) {
                it.setValueOff();
                continue;
            }
            const Index32 i = src ? src->getValue(it.pos()) : ctree.getValue(it.getCoord());
            const float *v = p.vel + 3 * size_t(i);
            it.setValue(Vec3f(v[0], v[1], v[2]));
        }
    });
    openvdb::tools::pruneInactive(*tree);
    auto grid = openvdb::Vec3fGrid::create(tree);
    grid->setTransform(s.sdf->transform().copy());
    grid->setName("vel");
    grid->setVectorType(openvdb::VEC_CONTRAVARIANT_RELATIVE);
    return grid;
}

openvdb::FloatGrid::Ptr make_density(const weir_vdb_particles &p, const Surface &s) {
    auto tree = std::make_shared<openvdb::FloatTree>(s.closest->tree(), 0.0f,
                                                     openvdb::TopologyCopy());
    const auto &ctree = s.closest->tree();
    const auto &stree = s.sdf->tree();
    openvdb::tree::LeafManager<openvdb::FloatTree> leaves(*tree);
    leaves.foreach([&](openvdb::FloatTree::LeafNodeType &leaf, size_t) {
        openvdb::tree::ValueAccessor<const openvdb::FloatTree> sdf(stree);
        const auto *src = ctree.probeConstLeaf(leaf.origin());
        for (auto it = leaf.beginValueOn(); it; ++it) {
            if (sdf.getValue(it.getCoord()) > 0.0f) {
                it.setValueOff();
                it.setValue(0.0f);
                continue;
            }
            const Index32 i = src ? src->getValue(it.pos()) : ctree.getValue(it.getCoord());
            it.setValue(p.density[i]);
        }
    });
    openvdb::tools::pruneInactive(*tree);
    auto grid = openvdb::FloatGrid::create(tree);
    grid->setTransform(s.sdf->transform().copy());
    grid->setName("density");
    grid->setGridClass(openvdb::GRID_FOG_VOLUME);
    return grid;
}

openvdb::points::PointDataGrid::Ptr make_points(const weir_vdb_particles &p,
                                                const openvdb::math::Transform &xform) {
    namespace pts = openvdb::points;
    const size_t n = size_t(p.n);
    std::vector<Vec3f> pos(n), vel(n);
    for (size_t i = 0; i < n; ++i) {
        pos[i] = Vec3f(p.pos + 3 * i);
        vel[i] = Vec3f(p.vel + 3 * i);
    }
    std::vector<float> density(p.density, p.density + n);
    std::vector<int32_t> id(p.id, p.id + n);

    pts::PointAttributeVector<Vec3f> pos_w(pos);
    auto index = openvdb::tools::createPointIndexGrid<openvdb::tools::PointIndexGrid>(pos_w, xform);
    auto grid = pts::createPointDataGrid<pts::NullCodec, pts::PointDataGrid>(*index, pos_w, xform);
    auto &tree = grid->tree();
    const auto &itree = index->tree();
    pts::appendAttribute<Vec3f>(tree, "v");
    pts::populateAttribute<pts::PointDataTree, openvdb::tools::PointIndexTree,
                           pts::PointAttributeVector<Vec3f>>(tree, itree, "v",
                                                              pts::PointAttributeVector<Vec3f>(vel));
    pts::appendAttribute<float>(tree, "density");
    pts::populateAttribute<pts::PointDataTree, openvdb::tools::PointIndexTree,
                           pts::PointAttributeVector<float>>(tree, itree, "density",
                                                             pts::PointAttributeVector<float>(density));
    pts::appendAttribute<int32_t>(tree, "id");
    pts::populateAttribute<pts::PointDataTree, openvdb::tools::PointIndexTree,
                           pts::PointAttributeVector<int32_t>>(tree, itree, "id",
                                                               pts::PointAttributeVector<int32_t>(id));
    grid->setName("points");
    return grid;
}

openvdb::MetaMap make_meta(const weir_vdb_meta *meta, int64_t n) {
    openvdb::MetaMap map;
    for (int64_t k = 0; k < n; ++k) {
        const weir_vdb_meta &m = meta[k];
        switch (m.kind) {
        case 0: map.insertMeta(m.key, openvdb::StringMetadata(m.text ? m.text : "")); break;
        case 1: map.insertMeta(m.key, openvdb::Int64Metadata(m.integer)); break;
        case 2: map.insertMeta(m.key, openvdb::DoubleMetadata(m.real)); break;
        case 3: map.insertMeta(m.key, openvdb::BoolMetadata(m.integer != 0)); break;
        default: throw Error(std::string("metadata ") + m.key + ": unknown kind");
        }
    }
    return map;
}

/* An output file whose every failure (open, write, close: ENOSPC) names the path. */
class OutFile {
public:
    explicit OutFile(const char *path) : path_(path) {
        errno = 0;
        os_.open(path, std::ios::binary | std::ios::trunc);
        if (!os_) fail("cannot open for writing");
    }
    std::ostream &stream() { return os_; }
    void close() {
        os_.flush();
        if (!os_) fail("write failed");
        os_.close();
        if (os_.fail()) fail("write failed");
    }

private:
    [[noreturn]] void fail(const char *what) {
        const int e = errno;
        throw Error(path_ + ": " + what + (e ? std::string(": ") + std::strerror(e) : ""));
    }
    std::string path_;
    std::ofstream os_;
};

void init_openvdb() {
    static std::once_flag once;
    std::call_once(once, [] { openvdb::initialize(); });
}

void write_vdb(const char *path, const weir_vdb_particles &p, const Surface &s,
               const openvdb::Vec3fGrid::Ptr &vel, const weir_vdb_meta *meta, int64_t n_meta) {
    if (p.density == nullptr || p.id == nullptr) throw Error("no density or id array");
    openvdb::GridCPtrVec grids;
    grids.push_back(s.sdf);
    grids.push_back(vel);
    grids.push_back(make_density(p, s));
    grids.push_back(make_points(p, s.sdf->transform()));
    const openvdb::MetaMap map = make_meta(meta, n_meta);
    OutFile out(path);
    openvdb::io::Stream(out.stream()).write(grids, map);
    out.close();
}

struct Mesh {
    std::vector<openvdb::Vec3s> points;
    std::vector<openvdb::Vec3I> triangles;
    std::vector<Vec3f> velocity;
};

Mesh make_mesh(const Surface &s, const openvdb::Vec3fGrid &vel) {
    Mesh mesh;
    std::vector<openvdb::Vec4I> quads;
    openvdb::tools::volumeToMesh(*s.sdf, mesh.points, mesh.triangles, quads, 0.0, 0.0);
    /* volumeToMesh winds faces clockwise seen from outside: reverse them so
     * that normals point out (counter-clockwise, as PLY/OBJ readers expect) */
    for (auto &t : mesh.triangles) std::swap(t[1], t[2]);
    mesh.triangles.reserve(mesh.triangles.size() + 2 * quads.size());
    for (const auto &q : quads) {
        mesh.triangles.emplace_back(q[0], q[2], q[1]);
        mesh.triangles.emplace_back(q[0], q[3], q[2]);
    }
    mesh.velocity.resize(mesh.points.size());
    openvdb::tools::GridSampler<openvdb::Vec3fGrid, openvdb::tools::BoxSampler> sampler(vel);
    for (size_t i = 0; i < mesh.points.size(); ++i)
        mesh.velocity[i] = sampler.wsSample(Vec3R(mesh.points[i]));
    return mesh;
}

void write_ply(const char *path, const Mesh &m) {
    static_assert(sizeof(float) == 4 && sizeof(int32_t) == 4, "PLY needs 32-bit float and int");
    {
        const uint16_t probe = 1;
        if (*reinterpret_cast<const uint8_t *>(&probe) != 1)
            throw Error("binary PLY writer needs a little-endian machine");
    }
    OutFile out(path);
    std::ostream &os = out.stream();
    os << "ply\nformat binary_little_endian 1.0\ncomment weir surface mesh\n"
       << "element vertex " << m.points.size() << "\n"
       << "property float x\nproperty float y\nproperty float z\n"
       << "property float vx\nproperty float vy\nproperty float vz\n"
       << "element face " << m.triangles.size() << "\n"
       << "property list uchar int vertex_indices\nend_header\n";
    std::vector<float> verts(6 * m.points.size());
    for (size_t i = 0; i < m.points.size(); ++i)
        for (int k = 0; k < 3; ++k) {
            verts[6 * i + k] = m.points[i][k];
            verts[6 * i + 3 + k] = m.velocity[i][k];
        }
    os.write(reinterpret_cast<const char *>(verts.data()), std::streamsize(verts.size() * 4));
    std::vector<char> faces(13 * m.triangles.size());
    for (size_t i = 0; i < m.triangles.size(); ++i) {
        char *f = faces.data() + 13 * i;
        f[0] = 3;
        for (int k = 0; k < 3; ++k) {
            const int32_t v = int32_t(m.triangles[i][k]);
            std::memcpy(f + 1 + 4 * k, &v, 4);
        }
    }
    os.write(faces.data(), std::streamsize(faces.size()));
    out.close();
}

void write_obj(const char *path, const Mesh &m) {
    OutFile out(path);
    std::ostream &os = out.stream();
    os << "# weir surface mesh\n";
    char line[96];
    for (const auto &v : m.points) {
        const int len = std::snprintf(line, sizeof line, "v %.7g %.7g %.7g\n", v[0], v[1], v[2]);
        os.write(line, len);
    }
    for (const auto &t : m.triangles) {
        const int len = std::snprintf(line, sizeof line, "f %u %u %u\n", t[0] + 1, t[1] + 1,
                                      t[2] + 1);
        os.write(line, len);
    }
    out.close();
}

template <typename F>
int guarded(F &&f) {
    try {
        init_openvdb();
        f();
        last_error.clear();
        return 0;
    } catch (const std::exception &e) {
        last_error = e.what();
    } catch (...) {
        last_error = "unknown C++ exception";
    }
    return 1;
}

}  // namespace

extern "C" {

int weir_vdb_write_frame(const char *vdb_path, const char *mesh_path, int32_t mesh_format,
                         const weir_vdb_particles *p, const weir_vdb_meta *meta,
                         int64_t n_meta) {
    return guarded([&] {
        check_particles(p);
        if (mesh_path && mesh_format != 0 && mesh_format != 1)
            throw Error("mesh format must be 0 (PLY) or 1 (OBJ)");
        const Surface s = make_surface(*p);
        const auto vel = make_velocity(*p, s);
        if (vdb_path) write_vdb(vdb_path, *p, s, vel, meta, n_meta);
        if (mesh_path) {
            const Mesh m = make_mesh(s, *vel);
            if (mesh_format == 0)
                write_ply(mesh_path, m);
            else
                write_obj(mesh_path, m);
        }
    });
}

int weir_vdb_sample_surface(const weir_vdb_particles *p, const float *xyz, int64_t m,
                            float *out) {
    return guarded([&] {
        check_particles(p);
        const Surface s = make_surface(*p);
        openvdb::tools::GridSampler<openvdb::FloatGrid, openvdb::tools::BoxSampler> sampler(*s.sdf);
        for (int64_t i = 0; i < m; ++i)
            out[i] = sampler.wsSample(Vec3R(xyz[3 * i], xyz[3 * i + 1], xyz[3 * i + 2]));
    });
}

const char *weir_vdb_last_error(void) { return last_error.c_str(); }

}  /* extern "C" */
