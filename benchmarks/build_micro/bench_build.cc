// The native neighbour builder alone on a dumped bed (benchmarks/build_micro.py): build_member<float> of a
// tree's build.cc called directly on one thread, many calls; prints the best and mean time per call and a
// checksum of the pair array and the history sources (equal checksums: the builders agree bit for bit).
#include BUILD_CC
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <vector>

struct Bed {
  int64_t N, Po, P, periodic;
  std::vector<float> pos, diam;
  std::vector<int32_t> oi, oj, ni, nj, src;
  std::vector<double> g;
  int32_t count = 0;
};

static bool read_bed(const char* path, Bed& b) {
  FILE* f = fopen(path, "rb");
  if (!f) { perror(path); return false; }
  int64_t hdr[4];
  if (fread(hdr, 8, 4, f) != 4) return false;
  b.N = hdr[0]; b.Po = hdr[1]; b.P = hdr[2]; b.periodic = hdr[3];
  b.pos.resize(3 * b.N); b.diam.resize(b.N); b.oi.resize(b.Po); b.oj.resize(b.Po);
  b.ni.resize(b.P); b.nj.resize(b.P); b.src.resize(b.P); b.g.resize(10);
  size_t ok = fread(b.pos.data(), 4, 3 * b.N, f) + fread(b.diam.data(), 4, b.N, f) + fread(b.oi.data(), 4, b.Po, f) +
              fread(b.oj.data(), 4, b.Po, f) + fread(b.g.data(), 8, 10, f);
  fclose(f);
  if (ok != size_t(4 * b.N + 2 * b.Po + 10)) { fprintf(stderr, "short bed file %s\n", path); return false; }
  return true;
}

// argv: REPS BED [BED ...]; call r builds bed r % beds, so that no one bed's branch pattern is learnt
int main(int argc, char** argv) {
  const int reps = atoi(argv[1]);
  std::vector<Bed> beds(argc - 2);
  for (int k = 2; k < argc; ++k)
    if (!read_bed(argv[k], beds[k - 2])) return 2;
  alignas(64) char buf[sizeof(ffi::ThreadPool)] = {};
  auto& pool = *reinterpret_cast<ffi::ThreadPool*>(buf);   // one thread: never scheduled on
  double best = 1e9, sum = 0;
  for (int r = 0; r < reps; ++r) {
    Bed& b = beds[r % beds.size()];
    const auto t0 = std::chrono::steady_clock::now();
    build_member<float>(pool, 1, b.pos.data(), b.diam.data(), b.N, b.oi.data(), b.oj.data(), b.Po, b.g.data(),
                        b.ni.data(), b.nj.data(), b.src.data(), b.P, &b.count, b.periodic != 0);
    const double dt = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    best = std::min(best, dt);
    sum += dt;
  }
  unsigned long long chk = 1469598103934665603ull;   // FNV-1a over each bed's (i, j, src) and count
  auto mix = [&](int32_t v) { chk = (chk ^ uint32_t(v)) * 1099511628211ull; };
  int64_t pairs = 0;
  for (auto& b : beds) {
    for (int64_t s = 0; s < b.P; ++s) { mix(b.ni[s]); mix(b.nj[s]); mix(b.src[s]); }
    mix(b.count);
    pairs += b.count;
  }
  printf("%s: best %.1f us, mean %.1f us, %lld pairs, checksum %016llx\n", argv[0], best * 1e6, sum / reps * 1e6,
         (long long)pairs, chk);
  return 0;
}
