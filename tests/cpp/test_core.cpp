// Unit tests of the C++ core without Python: the binding checks (datasets/core/include/dispbench/checks.hpp),
// the BVH's depth bound and traversal, the wide slab tests and vector traversals against the
// scalar slab test and Bvh::traverse, and the march's termination at extreme inputs. Built by
// `cmake -DDISPBENCH_CPP_TESTS=ON` (ctest target `core`); CI runs it under AddressSanitizer and
// UndefinedBehaviorSanitizer (.ci/run), so an out-of-bounds read or an overflow fails it.
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <functional>
#include <random>
#include <set>
#include <stdexcept>
#include <string>
#include <vector>

#include "dispbench/checks.hpp"
#include "dispbench/bvh.hpp"
#include "cache.hpp"
#include "direct.hpp"
#include "hier_traverse.hpp"
#include "march.hpp"

using namespace dispbench;

static int failures = 0, checks = 0;

#define EXPECT(cond)                                                                      \
    do {                                                                                  \
        ++checks;                                                                         \
        if (!(cond)) {                                                                    \
            ++failures;                                                                   \
            std::fprintf(stderr, "%s:%d: EXPECT(%s) failed\n", __FILE__, __LINE__, #cond); \
        }                                                                                 \
    } while (0)

// Expects fn() to throw std::invalid_argument whose message contains `what`.
static void expect_refused(const char* what, const std::function<void()>& fn, int line) {
    ++checks;
    try {
        fn();
    } catch (const std::invalid_argument& e) {
        if (std::strstr(e.what(), what)) return;
        std::fprintf(stderr, "line %d: message '%s' lacks '%s'\n", line, e.what(), what);
        ++failures;
        return;
    }
    std::fprintf(stderr, "line %d: accepted, expected a refusal naming '%s'\n", line, what);
    ++failures;
}
#define REFUSED(what, ...) expect_refused(what, [&] { __VA_ARGS__; }, __LINE__)

static int kind_of(const char* name) {
    for (int k = 0; k < kNumTypes; ++k)
        if (std::strcmp(kTypes[k].name, name) == 0) return k;
    return -1;
}

// The unit octahedron with radial normals, a constant displacement h, bounds set.
static SceneData octahedron(double h = 0.1) {
    SceneData s;
    s.vertices = {1, 0, 0, -1, 0, 0, 0, 1, 0, 0, -1, 0, 0, 0, 1, 0, 0, -1};
    s.normals = s.vertices;
    s.faces = {0, 2, 4, 2, 1, 4, 1, 3, 4, 3, 0, 4, 2, 0, 5, 1, 2, 5, 3, 1, 5, 0, 3, 5};
    s.kind = {kind_of("constant")};
    s.param_off = {0};
    s.child_off = {0};
    s.child_count = {0};
    s.children = {0};
    s.params = {h};
    s.h_lo.assign(8, h - 1e-6);
    s.h_hi.assign(8, h + 1e-6);
    s.finish();
    return s;
}

static void test_ray_checks() {
    std::vector<double> o(9, 0.0), d = {1, 0, 0, 0, 1, 0, 0, 0, 1}, t0(3, 0.0), t1(3, INFINITY);
    check::rays(o.data(), 9, d.data(), 9, t0.data(), 3, t1.data(), 3);  // valid: no throw
    std::vector<double> t_long(200000, 0.0), t_long1(200000, INFINITY);
    REFUSED("need shape (200000, 3)", check::rays(o.data(), 9, d.data(), 9, t_long.data(), 200000,
                                                  t_long1.data(), 200000));
    REFUSED("t_max has 2 entries", check::rays(o.data(), 9, d.data(), 9, t0.data(), 3, t1.data(), 2));
    d[4] = NAN;
    REFUSED("directions[1] is not finite", check::rays(o.data(), 9, d.data(), 9, t0.data(), 3, t1.data(), 3));
    d[4] = 0;
    d[3] = d[5] = 0;
    REFUSED("directions[1] has zero length", check::rays(o.data(), 9, d.data(), 9, t0.data(), 3, t1.data(), 3));
    d[4] = 1;
    o[6] = INFINITY;
    REFUSED("origins[2] is not finite", check::rays(o.data(), 9, d.data(), 9, t0.data(), 3, t1.data(), 3));
    o[6] = 0;
    t0[1] = NAN;
    REFUSED("ray 1", check::rays(o.data(), 9, d.data(), 9, t0.data(), 3, t1.data(), 3));
}

static void test_scene_checks() {
    SceneData ok = octahedron();
    check::scene(ok, true);  // valid: no throw
    SceneData s = ok;
    s.faces[7] = 6;
    REFUSED("faces[2] has vertex index 6", check::scene(s));
    s = ok;
    s.faces[0] = -1;
    REFUSED("faces[0] has vertex index -1", check::scene(s));
    std::vector<int32_t> N(8, 4);
    check::levels(N.data(), N.size(), 8);  // valid: no throw
    REFUSED("N needs one level per face", check::levels(N.data(), 7, 8));
    N[3] = 0;
    REFUSED("N[3] = 0 is outside", check::levels(N.data(), N.size(), 8));
    N[3] = check::kMaxLevel + 1;
    REFUSED("N[3] = 32768 is outside", check::levels(N.data(), N.size(), 8));
    s = ok;
    s.h_lo.clear();
    REFUSED("h_lo and h_hi need one entry per face", check::scene(s, true));
    s = ok;
    s.h_hi[2] = NAN;
    REFUSED("face 2 has a non-finite", check::scene(s));
    s = ok;
    s.normals.pop_back();
    REFUSED("normals need one row per vertex", check::scene(s));
    s = ok;
    s.uv = {0, 0, 1};
    REFUSED("uv needs shape (", check::scene(s));
    s = ok;
    s.kind[0] = kNumTypes;
    REFUSED("kind[0] is not a known type", check::scene(s));
    s = ok;
    s.param_off[0] = 5;
    REFUSED("param_off[0] is outside params", check::scene(s));
    s = ok;  // a sum node that is its own child: evaluation would recurse without end
    s.kind = {kind_of("sum")};
    s.child_count = {1};
    s.children = {0};
    REFUSED("node 0 has child 0, not a later node", check::scene(s));
    s = ok;  // noise needs 262 parameters
    s.kind = {kind_of("noise")};
    s.params.assign(10, 1.0);
    REFUSED("node 0 (noise) reads past the end of params", check::scene(s));
    s = ok;  // a 1000 x 1000 texture with 7 parameters
    s.kind = {kind_of("texture")};
    s.params = {1000, 1000, 1, 1, 1, 1, 0};
    REFUSED("(texture) reads past the end of params", check::scene(s));
    s = ok;  // smooth's mesh tables must lie inside params and hold valid vertex indices
    s.kind = {kind_of("smooth")};
    s.params = {3, 3 + 18, 3 + 36};
    s.params.insert(s.params.end(), ok.vertices.begin(), ok.vertices.end());
    s.params.insert(s.params.end(), ok.normals.begin(), ok.normals.end());
    for (int32_t f : ok.faces) s.params.push_back(double(f));
    check::scene(s);
    s.params.back() = 99;
    REFUSED("face table holds a vertex index outside", check::scene(s));
    s.params.resize(30);
    REFUSED("mesh tables outside params", check::scene(s));

    std::vector<int32_t> ids = {0, 7, 8};
    REFUSED("face_ids[2] = 8 is outside [0, 8)", check::heights(8, ids.data(), 3, 9));
    REFUSED("bary needs shape (3, 3)", check::heights(8, ids.data(), 3, 6));
    ids[2] = 1;
    check::heights(8, ids.data(), 3, 9);

    std::vector<int64_t> fo = {0, 4, 13};
    std::vector<int32_t> lv = {2, 3};
    check::face_offsets(fo.data(), 3, lv.data(), 2);
    fo[2] = 12;
    REFUSED("face_offset[2] is not face_offset[1] + levels[1]^2", check::face_offsets(fo.data(), 3, lv.data(), 2));
    REFUSED("one entry per face plus one", check::face_offsets(fo.data(), 2, lv.data(), 2));
}

// The boxes a ray's slab test admits, by brute force over all of them.
static std::set<int32_t> brute_hits(const std::vector<Box>& boxes, const Ray& r) {
    std::set<int32_t> out;
    for (size_t i = 0; i < boxes.size(); ++i) {
        double t0 = r.tmin, t1 = r.tmax;
        bool in = true;
        for (int a = 0; a < 3 && in; ++a) {
            // The BVH rounds its boxes outward to float: a brute hit is a BVH hit.
            double ta = (boxes[i].lo[a] - r.o[a]) * r.inv_d[a], tb = (boxes[i].hi[a] - r.o[a]) * r.inv_d[a];
            if (ta > tb) std::swap(ta, tb);
            if (ta > t0) t0 = ta;
            if (tb < t1) t1 = tb;
            in = t0 <= t1;
        }
        if (in) out.insert(int32_t(i));
    }
    return out;
}

static void check_bvh(const std::vector<Box>& boxes, int sah_depth, std::mt19937_64& rng) {
    Bvh bvh;
    bvh.build(boxes, sah_depth);
    const int bound = sah_depth + int(std::ceil(std::log2(double(boxes.size())))) + 1;
    EXPECT(bvh.depth <= bound);
    EXPECT(bvh.depth < Bvh::kStack);
    Box all;
    for (const Box& b : boxes) all.grow(b);
    std::uniform_real_distribution<double> U(0, 1);
    std::normal_distribution<double> G;
    for (int k = 0; k < 200; ++k) {
        V3 o = all.lo + V3(U(rng), U(rng), U(rng)) * 1.0;
        o = V3(all.lo.x + U(rng) * (all.hi.x - all.lo.x), all.lo.y + U(rng) * (all.hi.y - all.lo.y),
               all.lo.z + U(rng) * (all.hi.z - all.lo.z));
        const Ray r = make_ray(o, V3(G(rng), G(rng), G(rng)), 0.0, INFINITY);
        std::set<int32_t> seen;
        double tbest = INFINITY;
        bvh.traverse(r, tbest, [&](int32_t p, double&) { seen.insert(p); });
        const std::set<int32_t> want = brute_hits(boxes, r);
        bool superset = true;
        for (int32_t p : want) superset = superset && seen.count(p);
        EXPECT(superset);
    }
}

// n random boxes in the unit cube, of sides up to `size`.
static std::vector<Box> random_boxes(size_t n, double size, std::mt19937_64& rng) {
    std::uniform_real_distribution<double> U(0, 1);
    std::vector<Box> boxes(n);
    for (Box& b : boxes) {
        V3 c(U(rng), U(rng), U(rng));
        b.grow(c);
        b.grow(c + V3(size, size, size) * U(rng));
    }
    return boxes;
}

static void test_bvh() {
    std::mt19937_64 rng(7);
    const std::vector<Box> random = random_boxes(5000, 0.01, rng);
    check_bvh(random, Bvh::kSahDepth, rng);
    check_bvh(random, 0, rng);  // the median split alone: depth <= ceil(log2 n) + 1
    // Geometrically spaced boxes (SAH peels a few per level), thousands of identical boxes
    // (zero centroid span) and a mixture: the depth stays bounded and traversal complete.
    std::vector<Box> geometric;
    for (int k = 0; k < 80; ++k) {
        Box b;
        const double x = std::pow(3.0, k);
        b.grow(V3(x, 0, 0));
        b.grow(V3(1.5 * x, 0.5 * x, 0.5 * x));
        geometric.push_back(b);
    }
    check_bvh(geometric, Bvh::kSahDepth, rng);
    check_bvh(geometric, 2, rng);
    std::vector<Box> same(3000);
    for (Box& b : same) {
        b.grow(V3(0, 0, 0));
        b.grow(V3(1, 1, 1));
    }
    check_bvh(same, Bvh::kSahDepth, rng);
    std::vector<Box> mixed = random;
    mixed.insert(mixed.end(), geometric.begin(), geometric.end());
    mixed.insert(mixed.end(), same.begin(), same.end());
    check_bvh(mixed, Bvh::kSahDepth, rng);
}

// A ray for the slab tests: mostly random, but a quarter with a zero direction component and
// the origin on a box face's plane (inv_d infinite, 0 * inf = NaN in the test), where the
// lanes must ignore NaN exactly as the scalar test does.
static Ray slab_ray(std::mt19937_64& rng, const double lo[3], const double hi[3]) {
    std::uniform_real_distribution<double> U(-0.5, 1.5);
    std::uniform_real_distribution<double> W(0, 1);
    V3 o(lo[0] + U(rng) * (hi[0] - lo[0]), lo[1] + U(rng) * (hi[1] - lo[1]),
         lo[2] + U(rng) * (hi[2] - lo[2]));
    // Aimed at a point of the box (from outside or inside), so that children are often entered.
    const V3 aim(lo[0] + W(rng) * (hi[0] - lo[0]), lo[1] + W(rng) * (hi[1] - lo[1]),
                 lo[2] + W(rng) * (hi[2] - lo[2]));
    V3 d = aim - o;
    const int kind = int(rng() % 4);
    if (kind == 0) {
        const int a = int(rng() % 3);
        const double on = (rng() % 2) ? lo[a] : hi[a];
        if (a == 0) d.x = 0, o.x = on;
        if (a == 1) d.y = 0, o.y = on;
        if (a == 2) d.z = 0, o.z = on;
    }
    return make_ray(o, d, (rng() % 2) ? 0.0 : -1.0, (rng() % 4) ? INFINITY : 0.7);
}

// The four-wide tests give, lane by lane, the scalar slab_test's verdict and entry t:
// face_bvh.hpp's wide_slab (float boxes) and hier_codec.hpp's children_slab (8-bit codes
// decoded in their parent's frame, as DFrame::child decodes them).
static void test_wide_slabs() {
    std::mt19937_64 rng(11);
    std::uniform_real_distribution<double> U(0, 1);
    int entered = 0, total = 0;
    for (int k = 0; k < 4000; ++k) {
        // Four float children inside [0, 1]^3, a random one absent.
        WideNode wn{};
        const int absent = int(rng() % 5);  // 4: none absent
        for (int c = 0; c < 4; ++c) {
            for (int a = 0; a < 3; ++a) {
                float x = float(U(rng)), y = float(U(rng));
                if (rng() % 8 == 0) y = x;  // a flat box
                wn.lo[a][c] = std::min(x, y), wn.hi[a][c] = std::max(x, y);
            }
            wn.first[c] = c, wn.count[c] = (c == absent) ? -1 : 1;
        }
        const double blo[3] = {0, 0, 0}, bhi[3] = {1, 1, 1};
        const Ray r = slab_ray(rng, blo, bhi);
        const double tbest = (rng() % 4) ? r.tmax : U(rng) * 2;
        const FaceRay fr(r);
        double t0[4];
        const int m = detail::wide_slab(wn, fr, tbest, t0);
        for (int c = 0; c < 4; ++c) {
            struct {
                float lo[3], hi[3];
            } b;
            for (int a = 0; a < 3; ++a) b.lo[a] = wn.lo[a][c], b.hi[a] = wn.hi[a][c];
            double s0, s1;
            const bool in = slab_test(b, r.o, r.inv_d, r.tmin, tbest, s0, s1) && c != absent;
            ++total;
            entered += in;
            EXPECT(bool(m & (1 << c)) == in);
            if (in) EXPECT(std::memcmp(&t0[c], &s0, sizeof(double)) == 0);
        }
        // hier's four children in a random parent box, one of them perhaps virtual.
        detail::DBox parent;
        for (int a = 0; a < 3; ++a) {
            const double x = U(rng) * 4 - 2, y = U(rng) * 4 - 2;
            parent.lo[a] = std::min(x, y), parent.hi[a] = std::max(x, y);
        }
        const detail::DFrame frm(parent);
        HierQuad qd;
        for (int c = 0; c < 4; ++c)
            for (int a = 0; a < 3; ++a) {
                const uint8_t x = uint8_t(rng() % 256), y = uint8_t(rng() % 256);
                qd.lo[a][c] = std::min(x, y), qd.hi[a][c] = std::max(x, y);
            }
        if (absent < 4)
            for (int a = 0; a < 3; ++a) qd.lo[a][absent] = 255, qd.hi[a][absent] = 0;
        const Ray rh = slab_ray(rng, parent.lo, parent.hi);
        const double tbh = (rng() % 4) ? rh.tmax : U(rng) * 2;
        detail::DBox cb[4];
        double th[4];
        const int mh = detail::children_slab(frm, qd, rh, tbh, cb, th);
        for (int c = 0; c < 4; ++c) {
            detail::DBox b;
            const bool real = frm.child(qd, c, b);
            double s0, s1;
            const bool in = real && slab_test(b, rh.o, rh.inv_d, rh.tmin, tbh, s0, s1);
            ++total;
            entered += in;
            EXPECT(bool(mh & (1 << c)) == in);
            if (!in) continue;
            EXPECT(std::memcmp(&th[c], &s0, sizeof(double)) == 0);
            EXPECT(std::memcmp(&cb[c], &b, sizeof(b)) == 0);
        }
    }
    // Both verdicts occur often (the test is not vacuous).
    std::printf("wide slabs: %d of %d children entered\n", entered, total);
    EXPECT(entered > total / 20 && entered < total * 19 / 20);
}

// The vector traversals (hier_traverse.hpp's over the root boxes, cache.hpp's over the shell
// BVH) visit the same primitives in the same order as Bvh::traverse, pruning alike.
static void test_vector_traversals() {
    std::mt19937_64 rng(13);
    const std::vector<Box> boxes = random_boxes(3000, 0.1, rng);
    Bvh bvh;
    bvh.build(boxes);
    const std::vector<ChildPair> pairs = child_pairs(bvh);
    const double lo[3] = {0, 0, 0}, hi[3] = {1, 1, 1};
    size_t visits = 0;
    for (int k = 0; k < 400; ++k) {
        const Ray r = slab_ray(rng, lo, hi);
        // Visits lower t_best to a pseudo-random value now and then, so pruning is exercised.
        auto run = [&](auto&& traverse) {
            std::vector<int32_t> seen;
            double tbest = r.tmax;
            traverse(tbest, [&](int32_t p, double& tb) {
                seen.push_back(p);
                if ((uint32_t(p) * 2654435761u) % 7 == 0) tb = std::min(tb, 0.9 + 1e-3 * (p % 100));
            });
            return seen;
        };
        const auto want = run([&](double& tb, auto&& f) { bvh.traverse(r, tb, f); });
        const auto top = run([&](double& tb, auto&& f) { detail::hier_top_traverse(bvh, r, tb, f); });
        const FaceRay fr(r);
        const auto sh = run([&](double& tb, auto&& f) { traverse_shells(bvh, pairs, fr, tb, f); });
        EXPECT(top == want);
        EXPECT(sh == want);
        visits += want.size();
    }
    std::printf("vector traversals: %zu visits\n", visits);
    EXPECT(visits > 2000);  // about 12 a ray
}

// cache.hpp's four-lane slab test gives ShellSlabs::may_meet's verdict, on slab normals with
// zero components and rays parallel to them (b == 0 exactly), rays from inside and outside,
// and finite and infinite t ranges; and face_bvh.hpp's edge_signs_differ is exactly
// intersect_sheared's first rejection.
static void test_cache_lanes() {
    std::mt19937_64 rng(17);
    std::uniform_real_distribution<double> U(-1, 1);
    int met = 0, parallel = 0, total = 0;
    for (int k = 0; k < 20000; ++k) {
        ShellSlabs s;
        for (int q = 0; q < 4; ++q) {
            V3 u(U(rng), U(rng), U(rng));
            if (rng() % 3 == 0) u = V3(rng() % 2 ? 1.0 : 0.0, 0.0, rng() % 2 ? 0.0 : 1.0);
            s.u[q] = u;
            // Mostly slabs around the origin (so that all four are often met), some anywhere.
            const double a = U(rng), b = U(rng);
            const bool wide = rng() % 4 != 0;
            s.lo[q] = wide ? -std::fabs(a) : std::min(a, b);
            s.hi[q] = wide ? std::fabs(b) : std::max(a, b) + (rng() % 8 == 0 ? 0 : 0.1);
            s.pad[q] = rng() % 2 ? 1e-9 : 0.0;
        }
        const double spread = (rng() % 2) ? 0.2 : 2.0;
        V3 o(U(rng) * spread, U(rng) * spread, U(rng) * spread), d(U(rng), U(rng), U(rng));
        if (rng() % 3 == 0) d = V3(0, rng() % 2 ? 1.0 : -1.0, 0.5 * (rng() % 3));  // b == 0 for x
        if (d.x == 0 && d.y == 0 && d.z == 0) d = V3(0, 1, 0);
        const Ray r = make_ray(o, d, (rng() % 2) ? 0.0 : -1.0, INFINITY);
        const double tbest = (rng() % 4) ? r.tmax : U(rng) * 3;
        const double o1 = std::fabs(o.x) + std::fabs(o.y) + std::fabs(o.z);
        const std::vector<SlabLanes> lanes = slab_lanes(std::vector<ShellSlabs>{s});
        const bool want = s.may_meet(r, o1, tbest);
        EXPECT(may_meet_lanes(lanes[0], r, o1, tbest) == want);
        for (int q = 0; q < 4; ++q) parallel += dot(s.u[q], d) == 0;
        met += want;
        ++total;
        // Three random corners (a few on the ray's axis or sharing a coordinate with it).
        Sheared c[3];
        for (auto& x : c) {
            x = {U(rng), U(rng), U(rng)};
            if (rng() % 6 == 0) x.x = 0;
            if (rng() % 6 == 0) x.y = 0;
        }
        TriHit th;
        const bool differ = edge_signs_differ(c[0], c[1], c[2]);
        if (differ) EXPECT(!intersect_sheared(c[0], c[1], c[2], -INFINITY, INFINITY, th));
        // Not rejected by the signs: intersect_sheared decides on det and t alone.
        const double Uv = c[2].x * c[1].y - c[2].y * c[1].x, Vv = c[0].x * c[2].y - c[0].y * c[2].x,
                     Wv = c[1].x * c[0].y - c[1].y * c[0].x;
        if (!differ && Uv + Vv + Wv != 0)
            EXPECT(intersect_sheared(c[0], c[1], c[2], -INFINITY, INFINITY, th));
    }
    std::printf("cache lanes: %d of %d slab sets met, %d parallel slabs\n", met, total, parallel);
    EXPECT(met > total / 20 && met < total * 19 / 20);
    EXPECT(parallel > total / 10);
}

struct Traced {
    MarchHit hit;
    MarchStats st;
    double seconds;
};

static Traced march_one(const ShellScene& sc, MarchParams mp, V3 o, V3 d) {
    Traced r;
    const auto t0 = std::chrono::steady_clock::now();
    trace_march_ray(sc, mp, make_ray(o, d, 0.0, INFINITY), 0, r.hit, r.st);
    r.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    return r;
}

static void test_march_bounded() {
    SceneData data = octahedron();
    const Levels levels(data, std::vector<int32_t>(8, 4));
    ShellScene sc;
    sc.mesh = data.mesh(levels);
    sc.prog = data.program();
    sc.build();
    MarchParams mp;
    // Sanity: from the centre every ray hits the displaced octahedron at |x|_1 = 1 + h.
    const Traced c = march_one(sc, mp, V3(0, 0, 0), normalize(V3(0.3, 0.5, 0.7)));
    EXPECT(c.hit.prim >= 0);
    // Far origins: 1e10 and 1e14 hit at about t = R - (1 + h / |n|...), 1e30 terminates (its
    // hit is below the ulp of t, 1.4e14).
    for (double R : {1e10, 1e14}) {
        const Traced f = march_one(sc, mp, V3(R, 0.01, 0.02), V3(-1, 0, 0));
        EXPECT(f.hit.prim >= 0);
        EXPECT(std::fabs((R - f.hit.t) - 1.08) < 0.05 + 4 * R * 1e-16);
        EXPECT(f.st.unbracketed == 0);
    }
    const Traced huge = march_one(sc, mp, V3(1e30, 0.01, 0.02), V3(-1, 0, 0));
    EXPECT(huge.seconds < 5);
    EXPECT(huge.hit.steps <= 4 * (kMaxSteps + 2));
    // A step far below the cell width: lengthened to interval / kMaxSteps and counted.
    mp.step = 1e-13;
    const Traced tiny = march_one(sc, mp, V3(0, 0, 0), normalize(V3(0.3, 0.5, 0.7)));
    EXPECT(tiny.st.capped >= 1);
    EXPECT(tiny.hit.prim >= 0);
    EXPECT(tiny.hit.steps <= tiny.hit.shells * (kMaxSteps + 2));
    // direct from far away terminates too.
    DirectHit dh;
    DirectStats ds;
    trace_direct_ray(sc, make_ray(V3(1e30, 0.01, 0.02), V3(-1, 0, 0), 0.0, INFINITY), dh, ds);
    EXPECT(ds.overruns == 0);
}

// hier_leaf.hpp's masked leaf scan (hier_scan_cells_vec) against the point-by-point scan
// (hier_scan_cells_n): the same candidates in the same order, so the same hit (t, face,
// barycentrics, normal), cell count and t_best, ray by ray. Leaves and their sub-triangles of
// sides 1 to 8 (upright and inverted, partly virtual at levels that are not a multiple of the
// leaf), uniform and per-face levels (snapped edges), radial and twisted normals, scenes from
// 1e-150 to 1e150; rays aimed exactly at grid points (six cells meet there), at the midpoints
// of cell edges, at the ends of the projected height segments (the corners of the culling
// boxes) and at random points, from random and axis-aligned directions.
static void test_hier_scan() {
    std::mt19937_64 rng(23);
    std::uniform_real_distribution<double> U(-1, 1), W(0, 1);
    int64_t rays = 0, hits = 0, cells = 0;
    for (double scale : {1e-150, 1e-5, 1.0, 1e7, 1e150}) {
        for (int variant = 0; variant < 3; ++variant) {
            SceneData data = octahedron(0.1);
            for (double& x : data.vertices) x *= scale;
            for (size_t i = 0; i < data.normals.size(); ++i)
                if (variant == 2) data.normals[i] += 0.35 * U(rng);  // twisted normals
            data.params = {0.1 * scale};
            data.h_lo.assign(8, 0.1 * scale * (1 - 1e-6));
            data.h_hi.assign(8, 0.1 * scale * (1 + 1e-6));
            data.finish();
            std::vector<int32_t> N(8, 13);
            if (variant >= 1) N = {13, 6, 21, 9, 16, 5, 8, 11};  // coarser neighbours: snapped edges
            const Levels levels(data, N);
            HierScene sc;
            sc.mesh = data.mesh(levels);
            sc.prog = data.program();
            int64_t bad = -1;
            EXPECT(sc.plan(variant == 1 ? 8 : 4, 1e9, bad));
            sc.build(1);
            for (int64_t f = 0; f < sc.mesh.num_faces; ++f) {
                const HierFace& hf = sc.faces[size_t(f)];
                const FaceGrid fg(sc.mesh, sc.prog, f, sc.mesh.N[f]);
                HierScene::for_each_leaf(sc.root(f), hf.K, 0, [&](const detail::HierTri& leaf, int64_t q) {
                    double lo = hf.hlo, hi = hf.hhi;
                    if (hf.K > 0) {
                        const HierAxis hax(hf.hlo, hf.hhi, kHierRangeSteps);
                        lo = hax.at(sc.ranges[size_t(hf.rfirst + q)].lo);
                        hi = hax.at(sc.ranges[size_t(hf.rfirst + q)].hi);
                    }
                    // The leaf, then one random descendant chain down to a single cell.
                    detail::HierTri t = leaf;
                    while (true) {
                        for (int k = 0; k < 6; ++k) {
                            // A target point: a real grid point of t, the midpoint of two, a
                            // segment end P + lo n or P + hi n, or a random point near t.
                            const int sg = t.up ? 1 : -1;
                            const int u = int(rng() % (t.s + 1)), v = int(rng() % (t.s + 1 - u));
                            const int x1 = t.v[1] + sg * u, x2 = t.v[2] + sg * v, g0 = fg.N - x1 - x2;
                            V3 target = sc.mesh.p(sc.mesh.corner(f, 0));
                            const bool real = g0 >= 0 && x1 >= 0 && x2 >= 0 && g0 <= fg.N;
                            const int kind = int(rng() % 4);
                            if (real) {
                                const GridPoint g = fg.point(g0, x1, x2);
                                target = g.S;
                                if (kind == 1 && g0 > 0) {
                                    const GridPoint h = fg.point(g0 - 1, x1 + 1, x2);
                                    target = 0.5 * (g.S + h.S);
                                } else if (kind == 2) {
                                    target = g.P + (rng() % 2 ? lo : hi) * g.n;
                                } else if (kind == 3) {
                                    target = g.S + (0.02 * scale) * V3(U(rng), U(rng), U(rng));
                                }
                            }
                            V3 d(U(rng), U(rng), U(rng));
                            if (rng() % 4 == 0) d = V3(rng() % 2 ? 1.0 : -1.0, 0, 0);
                            if (rng() % 5 == 0) d = V3(0, 0, rng() % 2 ? 1.0 : -1.0);
                            if (length(d) == 0) d = V3(0, 1, 0);
                            d = normalize(d);
                            const V3 o = target - (3 * scale * (0.5 + W(rng))) * d;
                            const Ray r = make_ray(o, d, 0.0, INFINITY);
                            const detail::FaceProj fp = detail::face_proj(sc.mesh, f, r, sc.face_hmax(f));
                            HierHit ha, hb;
                            double ta = start_hit(ha, r), tb = start_hit(hb, r);
                            const bool ba = detail::hier_scan_cells_vec(sc, f, t, lo, hi, fp, r, ha, ta);
                            const bool bb = detail::hier_scan_cells_n<kHierMaxLeaf>(sc, f, t, lo, hi, fp, r, hb, tb);
                            EXPECT(ba == bb);
                            EXPECT(std::memcmp(&ta, &tb, sizeof(double)) == 0);
                            EXPECT(ha.prim == hb.prim && ha.cells == hb.cells);
                            if (ha.prim >= 0)
                                EXPECT(ha.t == hb.t && ha.b == hb.b && ha.c == hb.c &&
                                       ha.normal.x == hb.normal.x && ha.normal.y == hb.normal.y &&
                                       ha.normal.z == hb.normal.z);
                            ++rays;
                            hits += ha.prim >= 0;
                            cells += ha.cells;
                        }
                        if (t.s == 1) break;
                        if (t.s % 2 == 1) {
                            t.s = 1;  // an odd side: its corner cell, built as hier_child would
                            continue;
                        }
                        t = detail::hier_child(t, int(rng() % 4));
                    }
                });
            }
        }
    }
    std::printf("hier scan: %lld rays, %lld hits, %lld cells tested\n", (long long)rays,
                (long long)hits, (long long)cells);
    EXPECT(hits > rays / 5);
    EXPECT(cells > rays);
}

int main() {
    test_ray_checks();
    test_scene_checks();
    test_bvh();
    test_wide_slabs();
    test_vector_traversals();
    test_cache_lanes();
    test_march_bounded();
    test_hier_scan();
    std::printf("%d checks, %d failures\n", checks, failures);
    return failures ? 1 : 0;
}
