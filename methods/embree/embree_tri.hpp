// `embree`: pretess's welded level-N micro-surface (tessellate.hpp) as one Embree 3 triangle
// geometry, built and traced from C++. Embree's primID is the micro-triangle id of
// tessellate.hpp's numbering, so the hit maps back to (base face, barycentrics) with nothing
// stored per triangle, as pretess's HitMapper does.
#pragma once
#include <cstring>

#include "embree_device.hpp"

namespace dispbench::embree {

class TriangleKernel {
public:
    TriangleKernel(const MeshView& m, const DispProgram& prog, bool robust, bool compact,
                   int quality, bool refine, int64_t budget, int threads)
        : mesh_(m), prog_(prog), refine_(refine), dev_(budget),
          scene_(dev_, SceneOptions{robust, compact, quality}) {
        Tessellation T = tessellate(m, prog, threads);
        face_offset_ = std::move(T.face_offset);
        num_vertices_ = T.num_vertices();
        num_triangles_ = T.num_triangles();
        RTCGeometry g = rtcNewGeometry(dev_.get(), RTC_GEOMETRY_TYPE_TRIANGLE);
        dev_.check("rtcNewGeometry");
        rtcSetGeometryBuildQuality(g, build_quality(quality));
        // Embree-owned copies (counted by the monitor; Embree pads and aligns them), so that
        // our own arrays are freed before the BVH is built.
        void* vb = rtcSetNewGeometryBuffer(g, RTC_BUFFER_TYPE_VERTEX, 0, RTC_FORMAT_FLOAT3,
                                           3 * sizeof(float), size_t(num_vertices_));
        void* ib = rtcSetNewGeometryBuffer(g, RTC_BUFFER_TYPE_INDEX, 0, RTC_FORMAT_UINT3,
                                           3 * sizeof(uint32_t), size_t(num_triangles_));
        if (!vb || !ib) {
            rtcReleaseGeometry(g);
            dev_.check("rtcSetNewGeometryBuffer");
            throw std::bad_alloc();
        }
        // float32 world coordinates: the same rounding of grid_point's S as pretess's before its
        // scene-centred frame (unreferenced base vertices stay at the origin).
        float* vf = static_cast<float*>(vb);
        for (size_t q = 0; q < T.points.size(); ++q) vf[q] = float(T.points[q]);
        std::memcpy(ib, T.indices.data(), T.indices.size() * sizeof(int32_t));
        T = Tessellation();
        scene_.attach(g);
        scene_.commit();
    }

    bool map(const Ray& r, const RawHit& raw, MappedHit& h) const {
        const int64_t id = int64_t(raw.prim);
        if (id < 0 || id >= num_triangles_) return false;
        return map_micro(mesh_, prog_, face_offset_.data(), refine_, r, id, raw.u, raw.v, raw,
                         h);
    }

    RTCScene scene() const { return scene_.get(); }
    const Device& device() const { return dev_; }
    int64_t micro_triangles() const { return num_triangles_; }
    int64_t micro_vertices() const { return num_vertices_; }
    // Embree's measured bytes plus the mapping array.
    size_t memory_bytes() const {
        return size_t(dev_.bytes()) + face_offset_.size() * sizeof(int64_t);
    }

    // Whether map refines in double (the precision step trace_rays times apart).
    bool refines() const { return refine_; }

private:
    MeshView mesh_;
    DispProgram prog_;
    bool refine_;
    std::vector<int64_t> face_offset_;
    int64_t num_vertices_ = 0, num_triangles_ = 0;
    Device dev_;  // before scene_: destroyed after it
    Scene scene_;
};

}  // namespace dispbench::embree
