// `embreesubdiv`: Embree's own displacement path. The base mesh is one Embree 3 subdivision
// geometry with RTC_SUBDIVISION_MODE_PIN_ALL (every patch linearly interpolated: the surface
// before displacement is the flat base mesh), each edge's tessellation level set to the
// level-N edge's (conforming levels: edge_N, the lower of the two faces'), and a displacement
// callback that moves every tessellation point onto the project's displaced surface through
// the data floor's evaluators (eval_height). Embree tessellates and displaces inside
// rtcCommitScene, from its own (TBB) threads; the callback only reads the scene.
//
// Embree splits a triangle into three quads (one Catmull-Clark step) and tessellates each at
// half the edge level, so a level-N edge has N segments, like ours, but a face gets about
// 1.5 N^2 micro-triangles at other points than the level-N grid's: a different micro-surface
// of the same continuous surface (docs/embree.md).
//
// The callback gets each point's (u, v) and its base position P (float32). With PIN_ALL the
// base patches are flat, but their (u, v) is not the face's barycentric parametrization (Embree
// evaluates the sub-quads as patches: measured, the centre of a sub-quad is not its bilinear
// centre), so the barycentrics come from P: its projection on the base triangle, in double.
// A point within kSnap of a base edge is put on it, with its parameter along the edge measured
// from the edge's lower-index vertex, so that both faces of the edge evaluate it from the same
// numbers (Embree evaluates a shared edge's points from both patches); a point near a corner
// becomes the corner. Hits map back the same way: rtcInterpolate gives the base point of the
// hit's (u, v), projected to barycentrics; t and the normal are Embree's float32 ones.
#pragma once
#include <cstring>

#include "embree_device.hpp"

namespace dispbench::embree {

// Barycentric distance below which a tessellation point is taken to lie on a base edge (far
// below the spacing of Embree's points, 1 / (2 * 4096) at the largest edge level, and above
// float32 rounding of P relative to the face).
inline constexpr double kSnap = 1e-5;

class SubdivKernel {
public:
    SubdivKernel(const MeshView& m, const DispProgram& prog, bool robust, bool compact,
                 int quality, int64_t budget, int /*threads*/)
        : mesh_(m), prog_(prog), dev_(budget), scene_(dev_, SceneOptions{robust, compact, quality}) {
        const int64_t F = m.num_faces, V = m.num_vertices;
        if (V > int64_t(UINT32_MAX) || 3 * F > int64_t(UINT32_MAX))
            throw std::length_error("embreesubdiv: more than 2^32 - 1 vertices or edges");
        RTCGeometry g = rtcNewGeometry(dev_.get(), RTC_GEOMETRY_TYPE_SUBDIVISION);
        dev_.check("rtcNewGeometry");
        rtcSetGeometryBuildQuality(g, build_quality(quality));
        // 16-byte vertices with a zero fourth float: Embree's subdivision code loads vertices
        // as 4 floats and (in Debian's build, with assertions on) checks all four are finite,
        // so a 12-byte layout would read the next vertex, or unset padding after the last.
        auto* vb = static_cast<float*>(rtcSetNewGeometryBuffer(
            g, RTC_BUFFER_TYPE_VERTEX, 0, RTC_FORMAT_FLOAT3, 4 * sizeof(float), size_t(V)));
        auto* fb = static_cast<unsigned*>(rtcSetNewGeometryBuffer(
            g, RTC_BUFFER_TYPE_FACE, 0, RTC_FORMAT_UINT, sizeof(unsigned), size_t(F)));
        auto* ib = static_cast<unsigned*>(rtcSetNewGeometryBuffer(
            g, RTC_BUFFER_TYPE_INDEX, 0, RTC_FORMAT_UINT, sizeof(unsigned), size_t(3 * F)));
        auto* lb = static_cast<float*>(rtcSetNewGeometryBuffer(
            g, RTC_BUFFER_TYPE_LEVEL, 0, RTC_FORMAT_FLOAT, sizeof(float), size_t(3 * F)));
        if (!vb || !fb || !ib || !lb) {
            rtcReleaseGeometry(g);
            dev_.check("rtcSetNewGeometryBuffer");
            throw std::bad_alloc();
        }
        for (int64_t v = 0; v < V; ++v) {
            const V3 p = m.p(int32_t(v));
            vb[4 * v] = float(p.x), vb[4 * v + 1] = float(p.y), vb[4 * v + 2] = float(p.z);
            vb[4 * v + 3] = 0.0f;
        }
        for (int64_t f = 0; f < F; ++f) {
            fb[f] = 3;
            for (int c = 0; c < 3; ++c) {
                ib[3 * f + c] = unsigned(m.corner(f, c));
                // Half-edge c runs from corner c to corner c + 1: the edge opposite c + 2.
                const int opp = (c + 2) % 3;
                lb[3 * f + c] = float(m.edge_N ? m.edge_N[3 * f + opp] : m.N[f]);
            }
        }
        rtcSetGeometrySubdivisionMode(g, 0, RTC_SUBDIVISION_MODE_PIN_ALL);
        rtcSetGeometryUserData(g, this);
        rtcSetGeometryDisplacementFunction(g, &SubdivKernel::displace);
        geom_ = g;
        scene_.attach(g);  // the scene keeps geom_ alive
        scene_.commit();
    }
    SubdivKernel(const SubdivKernel&) = delete;
    SubdivKernel& operator=(const SubdivKernel&) = delete;

    bool map(const Ray& r, const RawHit& raw, MappedHit& h) const {
        const int64_t f = int64_t(raw.prim);
        if (f < 0 || f >= mesh_.num_faces) return false;
        float P[3];
        rtcInterpolate0(geom_, raw.prim, raw.u, raw.v, RTC_BUFFER_TYPE_VERTEX, 0, P, 3);
        double w[3];
        barycentrics(f, V3(P[0], P[1], P[2]), w);
        const V3 g(raw.ng[0], raw.ng[1], raw.ng[2]);
        const double len = std::sqrt(dot(g, g));
        if (!(len > 0)) return false;
        h.t = detail::embree_t(r, raw);
        h.prim = int32_t(f);
        h.b = w[1];
        h.c = w[2];
        h.normal = (1.0 / len) * g;
        return true;
    }

    RTCScene scene() const { return scene_.get(); }
    const Device& device() const { return dev_; }
    // Points the displacement callback moved during the build (Embree's tessellation points,
    // each shared edge's counted from both faces).
    int64_t displaced_points() const { return displaced_.load(); }
    size_t memory_bytes() const { return size_t(dev_.bytes()); }
    // Its map is its answer (Embree's own float32 hit on the limit surface): nothing to time
    // apart.
    bool refines() const { return false; }

private:
    // Barycentrics (in face f's corner order) of a point P on the flat base triangle: the
    // least-squares solution in the triangle's plane, clamped into the triangle.
    void barycentrics(int64_t f, const V3& P, double w[3]) const {
        const V3 p0 = mesh_.p(mesh_.corner(f, 0)), p1 = mesh_.p(mesh_.corner(f, 1)),
                 p2 = mesh_.p(mesh_.corner(f, 2));
        const V3 e1 = p1 - p0, e2 = p2 - p0, q = P - p0;
        const double d00 = dot(e1, e1), d01 = dot(e1, e2), d11 = dot(e2, e2);
        const double d20 = dot(q, e1), d21 = dot(q, e2);
        const double den = d00 * d11 - d01 * d01;
        double b = den != 0 ? (d11 * d20 - d01 * d21) / den : 0.0;
        double c = den != 0 ? (d00 * d21 - d01 * d20) / den : 0.0;
        double a = 1.0 - b - c;
        a = std::max(a, 0.0), b = std::max(b, 0.0), c = std::max(c, 0.0);
        const double s = a + b + c;
        w[0] = a / s, w[1] = b / s, w[2] = c / s;
    }

    // The displaced point of base point P on face f.
    V3 displaced(int64_t f, const V3& P) const {
        const MeshView& m = mesh_;
        double w[3];
        barycentrics(f, P, w);
        const int32_t v[3] = {m.corner(f, 0), m.corner(f, 1), m.corner(f, 2)};
        EvalPoint e;
        e.face = f;
        e.uv[0] = e.uv[1] = 0.0;
        const int small = (w[0] < kSnap) + (w[1] < kSnap) + (w[2] < kSnap);
        if (small >= 2) {
            // A base vertex: its own position, normal and uv (its lowest-index face's).
            const int c = w[0] >= w[1] && w[0] >= w[2] ? 0 : (w[1] >= w[2] ? 1 : 2);
            e.bary[0] = e.bary[1] = e.bary[2] = 0.0;
            e.bary[c] = 1.0;
            e.P = m.p(v[c]);
            e.n = m.n(v[c]);
            if (m.uv) {
                const double* u = m.corner_uv(m.uv_vertex_face[v[c]], v[c]);
                e.uv[0] = u[0], e.uv[1] = u[1];
            }
        } else if (small == 1) {
            // On the edge opposite corner `opp`: the parameter from its lower-index vertex.
            const int opp = w[0] < kSnap ? 0 : (w[1] < kSnap ? 1 : 2);
            int a = (opp + 1) % 3, b = (opp + 2) % 3;
            if (v[a] > v[b]) std::swap(a, b);
            const V3 pa = m.p(v[a]), pb = m.p(v[b]), ab = pb - pa;
            const double len2 = dot(ab, ab);
            double t = len2 > 0 ? dot(P - pa, ab) / len2 : 0.0;
            t = std::min(std::max(t, 0.0), 1.0);
            const double wa = 1.0 - t, wb = t;
            e.bary[opp] = 0.0, e.bary[a] = wa, e.bary[b] = wb;
            e.P = wa * pa + wb * pb;
            e.n = wa * m.n(v[a]) + wb * m.n(v[b]);
            if (m.uv) {
                const int64_t uvf = m.uv_edge_face ? m.uv_edge_face[3 * f + opp] : f;
                const double *ua = m.corner_uv(uvf, v[a]), *ub = m.corner_uv(uvf, v[b]);
                e.uv[0] = wa * ua[0] + wb * ub[0];
                e.uv[1] = wa * ua[1] + wb * ub[1];
            }
        } else {
            for (int q = 0; q < 3; ++q) e.bary[q] = w[q];
            e.P = w[0] * m.p(v[0]) + w[1] * m.p(v[1]) + w[2] * m.p(v[2]);
            e.n = w[0] * m.n(v[0]) + w[1] * m.n(v[1]) + w[2] * m.n(v[2]);
            if (m.uv) {
                const double* u = m.uv + 6 * f;  // interior: the face's own uv
                e.uv[0] = w[0] * u[0] + w[1] * u[2] + w[2] * u[4];
                e.uv[1] = w[0] * u[1] + w[1] * u[3] + w[2] * u[5];
            }
        }
        const double hgt = eval_height(prog_, e);
        return e.P + hgt * e.n;
    }

    // Embree's displacement callback (inside rtcCommitScene, on Embree's threads).
    static void displace(const RTCDisplacementFunctionNArguments* a) {
        const auto* k = static_cast<const SubdivKernel*>(a->geometryUserPtr);
        const int64_t f = int64_t(a->primID);
        for (unsigned i = 0; i < a->N; ++i) {
            const V3 S = k->displaced(f, V3(a->P_x[i], a->P_y[i], a->P_z[i]));
            a->P_x[i] = float(S.x), a->P_y[i] = float(S.y), a->P_z[i] = float(S.z);
        }
        k->displaced_.fetch_add(int64_t(a->N), std::memory_order_relaxed);
    }

    MeshView mesh_;
    DispProgram prog_;
    mutable std::atomic<int64_t> displaced_{0};
    Device dev_;  // before scene_: destroyed after it
    Scene scene_;
    RTCGeometry geom_ = nullptr;
};

}  // namespace dispbench::embree
