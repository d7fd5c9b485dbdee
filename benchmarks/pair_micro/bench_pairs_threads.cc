// The pair kernel's two-thread scaling without XLA (benchmarks/pair_micro.py --threads): the chunks of
// run<> (four of the pair array, each into its own force buffer, then the element-wise sum) run by
// one thread, by two persistent threads pinned to cores 0 and 1 (chunks 0-1 and 2-3, then half the sum
// each, spin barriers), and as two independent copies of the whole one-thread call side by side (each
// thread its own copy of every array).  If the two-thread call is near half the one-thread call, the
// kernel scales and any loss of the library's step is elsewhere (the pool, the glue, the other
// kernels); if even two independent copies slow down, the memory system is shared.
#include PAIRS_CC
#include <pthread.h>
#include <sched.h>
#include <atomic>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <thread>
#include <vector>

#ifndef BENCH_NORMAL
#define BENCH_NORMAL NORMAL_LINEAR
#define BENCH_HISTORY HISTORY_SPRING
#endif

struct Bed {
  int64_t N, P, H, NT, NS;
  std::vector<float> pos, vel, om, diam, u, tab, scal, unew, p4;
  std::vector<int32_t> spec, pi, pj;
  std::vector<std::vector<float>> bufs;
  Args<float> a{};
  void point() {
    a = Args<float>{};
    a.N = N; a.P = P; a.S = species_count(NT); a.H = H;
    a.pos = pos.data(); a.vel = vel.data(); a.om = om.data(); a.diam = diam.data(); a.tab = tab.data();
    a.u = u.data(); a.spec = spec.data(); a.pi = pi.data(); a.pj = pj.data();
    a.dt = scal[0]; a.u_reset = scal[1]; a.eps = scal[2]; a.L = scal[3]; a.unew = unew.data();
    p4.assign(4 * N, 0.f);
    for (int64_t k = 0; k < N; ++k) { for (int c = 0; c < 3; ++c) p4[4 * k + c] = pos[3 * k + c]; p4[4 * k + 3] = diam[k]; }
    a.p4 = p4.data();
    bufs.assign(4, std::vector<float>(6 * N));
  }
};

static void pin(int c) { cpu_set_t s; CPU_ZERO(&s); CPU_SET(c, &s); pthread_setaffinity_np(pthread_self(), sizeof s, &s); }

constexpr int NC = 4;
static void chunk(Bed& b, int k) {
  const int64_t c = (b.P + NC - 1) / NC, p0 = std::min(b.P, k * c), p1 = std::min(b.P, (k + 1) * c);
  float* dst = b.bufs[k].data();
  std::memset(dst, 0, sizeof(float) * 6 * b.N);
  pair_range_blocked<float, BENCH_NORMAL, true, true, BENCH_HISTORY, true, false>(b.a, p0, p1, dst);
}
static void sum(Bed& b, int64_t k0, int64_t k1) {
  float* out = b.bufs[0].data();
  for (int c = 1; c < NC; ++c) { const float* s = b.bufs[c].data(); for (int64_t k = k0; k < k1; ++k) out[k] += s[k]; }
}
static void whole(Bed& b) { for (int k = 0; k < NC; ++k) chunk(b, k); sum(b, 0, 6 * b.N); }

int main(int argc, char** argv) {
  FILE* f = fopen(argv[1], "rb");
  if (!f) { perror(argv[1]); return 2; }
  const int reps = argc > 2 ? atoi(argv[2]) : 300;
  Bed b;
  int64_t hdr[5];
  if (fread(hdr, 8, 5, f) != 5) return 2;
  b.N = hdr[0]; b.P = hdr[1]; b.H = hdr[2]; b.NT = hdr[3]; b.NS = hdr[4];
  const int64_t N = b.N, P = b.P, H = b.H;
  b.pos.resize(3 * N); b.vel.resize(3 * N); b.om.resize(3 * N); b.diam.resize(N); b.u.resize(H * P);
  b.tab.resize(b.NT); b.scal.resize(b.NS); b.unew.resize(H * P); b.spec.resize(N); b.pi.resize(P); b.pj.resize(P);
  fread(b.pos.data(), 4, 3 * N, f); fread(b.vel.data(), 4, 3 * N, f); fread(b.om.data(), 4, 3 * N, f);
  fread(b.diam.data(), 4, N, f); fread(b.spec.data(), 4, N, f); fread(b.pi.data(), 4, P, f);
  fread(b.pj.data(), 4, P, f); fread(b.u.data(), 4, H * P, f); fread(b.tab.data(), 4, b.NT, f);
  fread(b.scal.data(), 4, b.NS, f);
  b.point();
  Bed b2 = b;       // the second thread's own copy, for the side-by-side run
  b2.point();
  pin(0);
  using clk = std::chrono::steady_clock;
  auto secs = [](clk::time_point t0) { return std::chrono::duration<double>(clk::now() - t0).count(); };
  for (int round = 0; round < 3; ++round) {
    // one thread
    double one = 1e9;
    for (int r = 0; r < reps; ++r) { auto t0 = clk::now(); whole(b); one = std::min(one, secs(t0)); }
    double chk = 0;
    for (float x : b.bufs[0]) chk += x;
    // two persistent threads, spin barriers
    std::atomic<int> go{0}, done{0}, half{0};
    std::atomic<bool> quit{false};
    std::thread helper([&] {
      pin(1);
      for (int r = 1;; ++r) {
        while (go.load() < r) if (quit.load()) return;
        chunk(b, 2); chunk(b, 3);
        half.fetch_add(1);
        while (half.load() < 2 * r) {}
        sum(b, 3 * N, 6 * N);
        done.fetch_add(1);
      }
    });
    double two = 1e9;
    for (int r = 1; r <= reps; ++r) {
      auto t0 = clk::now();
      go.store(r);
      chunk(b, 0); chunk(b, 1);
      half.fetch_add(1);
      while (half.load() < 2 * r) {}
      sum(b, 0, 3 * N);
      while (done.load() < r) {}
      two = std::min(two, secs(t0));
    }
    quit.store(true);
    helper.join();
    double chk2 = 0;
    for (float x : b.bufs[0]) chk2 += x;
    // two independent whole calls side by side
    double side0 = 1e9, side1 = 1e9;
    std::atomic<int> start{0};
    std::thread other([&] {
      pin(1);
      while (!start.load()) {}
      for (int r = 0; r < reps; ++r) { auto t0 = clk::now(); whole(b2); side1 = std::min(side1, secs(t0)); }
    });
    start.store(1);
    for (int r = 0; r < reps; ++r) { auto t0 = clk::now(); whole(b); side0 = std::min(side0, secs(t0)); }
    other.join();
    printf("round %d: one thread %.1f us, two threads %.1f us (%.2fx), two copies side by side %.1f / %.1f us; "
           "checksums %.6g %.6g\n", round, one * 1e6, two * 1e6, one / two, side0 * 1e6, side1 * 1e6, chk, chk2);
  }
  return 0;
}
