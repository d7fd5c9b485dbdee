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
#include <chrono>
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

}  // namespace jaxgran
