// The pair kernel alone on a dumped bed (benchmarks/pair_micro.py): run<> of a tree's pairs.cc called
// directly on one thread, many calls; prints the best and mean time per call and a checksum (the sum of
// the forces and new histories: equal checksums, bit-identical kernels).
#include PAIRS_CC
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <vector>

// the registry's enum names (since 2026-12-20); trees before that are compiled with
// -DBENCH_NORMAL=LINEAR -DBENCH_HISTORY=SPRING (benchmarks/pair_micro.py retries with them)
#ifndef BENCH_NORMAL
#define BENCH_NORMAL NORMAL_LINEAR
#define BENCH_HISTORY HISTORY_SPRING
#endif

// trees from issue 33 on pack (x, y, z, d) per particle before the call (PairForces does): set it where
// the kernel's Args has it
template <typename A> auto set_p4(A& a, const float* p, int) -> decltype(a.p4 = p, void()) { a.p4 = p; }
template <typename A> void set_p4(A&, const float*, long) {}

int main(int argc, char** argv) {
  FILE* f = fopen(argv[1], "rb");
  if (!f) { perror(argv[1]); return 2; }
  const int reps = argc > 2 ? atoi(argv[2]) : 2000;
  int64_t hdr[5];
  if (fread(hdr, 8, 5, f) != 5) return 2;
  const int64_t N = hdr[0], P = hdr[1], H = hdr[2], NT = hdr[3], NS = hdr[4];
  std::vector<float> pos(3 * N), vel(3 * N), om(3 * N), diam(N), u(H * P), tab(NT), scal(NS), unew(H * P), acc(6 * N);
  std::vector<int32_t> spec(N), pi(P), pj(P);
  size_t ok = fread(pos.data(), 4, 3 * N, f) + fread(vel.data(), 4, 3 * N, f) + fread(om.data(), 4, 3 * N, f) +
              fread(diam.data(), 4, N, f) + fread(spec.data(), 4, N, f) + fread(pi.data(), 4, P, f) +
              fread(pj.data(), 4, P, f) + fread(u.data(), 4, H * P, f) + fread(tab.data(), 4, NT, f) +
              fread(scal.data(), 4, NS, f);
  if (ok != size_t(11 * N + 2 * P + H * P + NT + NS)) { fprintf(stderr, "short bed file\n"); return 2; }
  Args<float> a{};
  a.N = N; a.P = P; a.S = species_count(NT); a.H = H;
  a.pos = pos.data(); a.vel = vel.data(); a.om = om.data(); a.diam = diam.data(); a.tab = tab.data(); a.u = u.data();
  a.spec = spec.data(); a.pi = pi.data(); a.pj = pj.data();
  a.dt = scal[0]; a.u_reset = scal[1]; a.eps = scal[2]; a.L = scal[3]; a.unew = unew.data();
  alignas(64) char buf[sizeof(ffi::ThreadPool)] = {};
  auto& pool = *reinterpret_cast<ffi::ThreadPool*>(buf);   // one thread: never scheduled on
  double best = 1e9, sum = 0;
  for (int r = 0; r < reps; ++r) {
    const auto t0 = std::chrono::steady_clock::now();
    std::vector<float> p4(4 * N);                            // the packing is part of the call's cost
    for (int64_t k = 0; k < N; ++k) {
      for (int c = 0; c < 3; ++c) p4[4 * k + c] = pos[3 * k + c];
      p4[4 * k + 3] = diam[k];
    }
    set_p4(a, p4.data(), 0);
    run<float, BENCH_NORMAL, true, true, BENCH_HISTORY, true, false, ROLLING_NONE>(a, acc.data(), pool, 1);
    const double dt = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    best = std::min(best, dt);
    sum += dt;
  }
  double chk = 0;
  for (float x : acc) chk += x;
  for (float x : unew) chk += x;
  printf("%s: best %.1f us, mean %.1f us, checksum %.9g\n", argv[0], best * 1e6, sum / reps * 1e6, chk);
  return 0;
}
