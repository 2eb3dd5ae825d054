// Explicit threading: rays are split into chunks handed out by an atomic counter to exactly
// `threads` std::threads (the caller's thread is one of them). No pool, no hidden runtime.
#pragma once
#include <algorithm>
#include <atomic>
#include <cstdint>
#include <thread>
#include <vector>

namespace dispbench {

inline int resolve_threads(int threads) {
    if (threads > 0) return threads;
    unsigned hc = std::thread::hardware_concurrency();
    return hc ? int(hc) : 1;
}

// body(begin, end, thread_index) over [0, n) in chunks.
template <class F>
void parallel_for(int64_t n, int threads, F&& body, int64_t chunk = 256) {
    threads = int(std::max<int64_t>(1, std::min<int64_t>(resolve_threads(threads), (n + chunk - 1) / chunk)));
    std::atomic<int64_t> next{0};
    auto worker = [&](int tid) {
        for (;;) {
            int64_t b = next.fetch_add(chunk);
            if (b >= n) break;
            body(b, std::min(n, b + chunk), tid);
        }
    };
    std::vector<std::thread> pool;
    pool.reserve(threads - 1);
    for (int t = 1; t < threads; ++t) pool.emplace_back(worker, t);
    worker(0);
    for (auto& th : pool) th.join();
}

}  // namespace dispbench
