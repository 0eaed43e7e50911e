/* weir_vdb.cpp: OpenVDB caches of a frame of particles, behind a C ABI.
 *
 * One surface per frame (surface.cpp: the closing of the particles' balls
 * of radius r, as a level set with a band of 3 voxels), shared by the .vdb
 * writer and the mesh writer. The other grids come from each voxel's
 * nearest particle, which the surface pass keeps:
 *   vel      the nearest particle's velocity [m/s] (no averaging) in the
 *            surface's narrow band, what motion blur and the mesh read;
 *   density  the nearest particle's SPH density [kg/m^3] on the voxels
 *            inside the surface, GRID_FOG_VOLUME; the leaves deep inside
 *            are tiles at their particles' mean density;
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
#include "surface.h"

#include <openvdb/openvdb.h>
#include <openvdb/io/Stream.h>
#include <openvdb/points/PointConversion.h>
#include <openvdb/points/PointDataGrid.h>
#include <openvdb/tools/Interpolation.h>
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

using openvdb::Vec3R;
using openvdb::Vec3f;
using weir_vdb::Surface;

constexpr float HALF_WIDTH = 3.0f;  /* narrow band, voxels each side */

thread_local std::string last_error;

struct Error : std::runtime_error {
    using std::runtime_error::runtime_error;
};

void check_particles(const weir_vdb_particles *p) {
    if (p == nullptr || p->pos == nullptr || p->vel == nullptr) throw Error("no particle arrays");
    if (p->n <= 0) throw Error("no particles: cannot build a surface");
    if (p->n >= int64_t(weir_vdb::NO_PARTICLE)) throw Error("too many particles for a 32-bit index");
    if (!(p->radius > 0.0) || !(p->voxel_size > 0.0))
        throw Error("particle radius and voxel size must be positive");
    /* the erosion by r must span most of a voxel */
    if (p->voxel_size > 4.0 / 3.0 * p->radius)
        throw Error("voxel size " + std::to_string(p->voxel_size) +
                    " m is too coarse for particle radius " + std::to_string(p->radius) +
                    " m (needs at most 4/3 r)");
    /* the work grows as (r / voxel size)^3 */
    if (p->voxel_size < p->radius / 8.0)
        throw Error("voxel size " + std::to_string(p->voxel_size) +
                    " m is too fine for particle radius " + std::to_string(p->radius) +
                    " m (needs at least r / 8)");
}

Surface make_surface(const weir_vdb_particles &p) {
    Surface s = weir_vdb::build_surface(p.pos, size_t(p.n), p.radius, p.voxel_size, HALF_WIDTH);
    s.sdf->setName("surface");
    s.sdf->setGridClass(openvdb::GRID_LEVEL_SET);
    return s;
}

/* The nearest particle of each voxel of an evaluated leaf, or nullptr. */
const uint32_t *nearest_of(const Surface &s, const openvdb::Coord &origin) {
    const auto it = s.slot.find(origin);
    return it == s.slot.end() ? nullptr : &s.nearest[size_t(it->second) * 512];
}

openvdb::Vec3fGrid::Ptr make_velocity(const weir_vdb_particles &p, const Surface &s) {
    auto tree = std::make_shared<openvdb::Vec3fTree>(s.sdf->tree(), Vec3f(0.0f),
                                                     openvdb::TopologyCopy());
    openvdb::tree::LeafManager<openvdb::Vec3fTree> leaves(*tree);
    leaves.foreach([&](openvdb::Vec3fTree::LeafNodeType &leaf, size_t) {
        const uint32_t *near = nearest_of(s, leaf.origin());
        for (auto it = leaf.beginValueOn(); it; ++it) {
            const uint32_t i = near ? near[it.pos()] : weir_vdb::NO_PARTICLE;
            if (i == weir_vdb::NO_PARTICLE) {
                it.setValueOff();
                continue;
            }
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

/* The nearest particle's density on every voxel inside the surface of the
 * evaluated leaves; a deep leaf is one active tile at its particles' mean. */
openvdb::FloatGrid::Ptr make_density(const weir_vdb_particles &p, const Surface &s) {
    auto grid = openvdb::FloatGrid::create(0.0f);
    auto &tree = grid->tree();
    openvdb::tree::ValueAccessor<const openvdb::FloatTree> sdf(s.sdf->tree());
    for (const auto &[origin, k] : s.slot) {
        const uint32_t *near = &s.nearest[size_t(k) * 512];
        auto *leaf = new openvdb::FloatTree::LeafNodeType(origin, 0.0f, false);
        for (openvdb::Index v = 0; v < 512; ++v)
            if (near[v] != weir_vdb::NO_PARTICLE && sdf.getValue(leaf->offsetToGlobalCoord(v)) <= 0.0f)
                leaf->setValueOn(v, p.density[near[v]]);
        if (leaf->isEmpty())
            delete leaf;
        else
            tree.addLeaf(leaf);
    }
    for (const openvdb::Coord &origin : s.deep) {
        const std::vector<uint32_t> &members = s.particles.at(origin);
        double sum = 0.0;
        for (const uint32_t i : members) sum += p.density[i];
        tree.addTile(1, origin, float(sum / double(members.size())), true);
    }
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
