// Work sharing on XLA's intra-op thread pool without waiting on tasks that never start.
//
// A kernel runs inside an XLA thread; independent kernels (pairs and walls) may run at
// the same time on the pool's other threads.  Waiting for a scheduled task that is
// still queued behind them could deadlock, so chunks are *claimed*: the caller works
// through them itself, a helper task takes whatever is left when it starts, and the
// caller waits only for a helper that is in the middle of a chunk.  Before taking a
// helper's share itself, the caller gives the helpers a short grace period to start
// (2 ms: a busy pool frees a thread well within it).  Which thread runs a chunk never
// changes the result: each chunk k writes its own output k.
#pragma once
#include <atomic>
#include <algorithm>
#include <chrono>
#include <cstdint>
#include <memory>

#include "xla/ffi/api/ffi.h"

namespace jaxgran {

template <typename F>
void parallel_chunks(xla::ffi::ThreadPool& pool, int n, int helpers, F&& f) {
  if (n <= 0) return;
  if (n == 1 || helpers <= 0) {
    for (int k = 0; k < n; ++k) f(k);
    return;
  }
  struct Shared {
    std::atomic<int> next{0}, active{0};
    std::atomic<bool> closed{false};
  };
  auto sh = std::make_shared<Shared>();
  auto* fp = &f;
  for (int h = 0; h < helpers; ++h) {
    pool.Schedule([sh, fp, n] {
      sh->active.fetch_add(1);
      if (!sh->closed.load()) {           // the caller is still inside the kernel: f is alive
        for (int k; (k = sh->next.fetch_add(1)) < n;) (*fp)(k);
      }
      sh->active.fetch_sub(1);
    });
  }
  const int mine = sh->next.fetch_add(1);
  if (mine < n) f(mine);
  const auto t0 = std::chrono::steady_clock::now();
  while (sh->next.load() < n && sh->active.load() == 0 &&
         std::chrono::steady_clock::now() - t0 < std::chrono::microseconds(2000)) {
  }
  for (int k; (k = sh->next.fetch_add(1)) < n;) f(k);
  sh->closed.store(true);
  while (sh->active.load() != 0) {
  }
}

// The thread count a kernel uses: `threads` (the kernels' attribute, $JAXGRAN_NATIVE_THREADS; 0: the pool's),
// never more than XLA's pool has.  The caller is one of the pool's threads, so a helper beyond them waits
// behind it and every call spent parallel_chunks' 2 ms grace (measured: 9 ms per step instead of 0.6 on the
// paper-size drum with JAXGRAN_NATIVE_THREADS=2 and a pool of one thread, NPROC=1).
inline int64_t thread_count(xla::ffi::ThreadPool& pool, int64_t threads) {
  const int64_t p = std::max<int64_t>(1, int64_t(pool.num_threads()));
  return threads > 0 ? std::min(threads, p) : p;
}

// A vmapped batch reaches a kernel as one call (vmap_method "broadcast_all": every operand carries the
// batch's leading dimensions in front of its own `rank`); this is the number of members, 0 for an
// operand of lower rank.
inline int64_t batch_size(xla::ffi::Span<const int64_t> dims, int64_t rank) {
  const int64_t n = int64_t(dims.size());
  if (n < rank) return 0;
  int64_t b = 1;
  for (int64_t k = 0; k < n - rank; ++k) b *= dims[k];
  return b;
}

// The members of a batch side by side: member b runs f(b, threads) on its own slice of every operand.
// One member gets every thread; B members share them, each on at least one.  A member's arithmetic
// does not depend on the thread count (each kernel's chunks are fixed by its sizes), so a member of a
// batch gives the bits of its solo run.
template <typename F>
void batch_members(xla::ffi::ThreadPool& pool, int64_t B, int64_t threads, F&& f) {
  threads = std::max<int64_t>(1, threads);
  if (B <= 1) {
    if (B == 1) f(0, threads);
    return;
  }
  const int64_t per = std::max<int64_t>(1, threads / B);
  const int64_t side = std::min<int64_t>(B, threads);
  parallel_chunks(pool, int(B), int(side - 1), [&](int b) { f(int64_t(b), per); });
}

}  // namespace jaxgran
