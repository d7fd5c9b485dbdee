// What one core pays to read data the other core has just written (benchmarks/cores/run.sh).
// Two threads pinned to cores 0 and 1.  (1) ping-pong: one cache line bounced between them, the round
// trip's time.  (2) hand-off: a writer fills an array of S bytes, then a reader gathers it in random
// order (as the pair kernel gathers particles); the reader is the writer's own core or the other one.
// The difference per 64-byte line is what a kernel pays for every particle line the other core wrote.
#define _GNU_SOURCE
#include <pthread.h>
#include <sched.h>
#include <stdatomic.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

static double now(void) { struct timespec t; clock_gettime(CLOCK_MONOTONIC, &t); return t.tv_sec + 1e-9 * t.tv_nsec; }
static void pin(int c) { cpu_set_t s; CPU_ZERO(&s); CPU_SET(c, &s); pthread_setaffinity_np(pthread_self(), sizeof s, &s); }

static _Alignas(64) atomic_int ball;
enum { ROUNDS = 200000 };
static void* pong(void* arg) {
  pin(1);
  for (int r = 0; r < ROUNDS; ++r) { while (atomic_load(&ball) != 2 * r + 1) {} atomic_store(&ball, 2 * r + 2); }
  return 0;
}

// hand-off: phase counter drives writer (core 0) and reader (core `rc`)
static float* buf; static uint32_t* idx; static size_t n; static atomic_int phase; static int reps = 50;
static double t_read; static volatile float sink;
static void* reader(void* arg) {
  pin(1);
  for (int r = 0; r < reps; ++r) {
    while (atomic_load(&phase) != 2 * r + 1) {}
    double t0 = now(); float s = 0;
    for (size_t k = 0; k < n; k += 16) s += buf[idx[k / 16]];
    t_read += now() - t0; sink = s;
    atomic_store(&phase, 2 * r + 2);
  }
  return 0;
}
static void fill(int r) { for (size_t k = 0; k < n; ++k) buf[k] = (float)(k + r); }

int main(int argc, char** argv) {
  pin(0);
  pthread_t t; pthread_create(&t, 0, pong, 0);
  double t0 = now();
  for (int r = 0; r < ROUNDS; ++r) { atomic_store(&ball, 2 * r + 1); while (atomic_load(&ball) != 2 * r + 2) {} }
  printf("ping-pong: %.0f ns per round trip (one line, core 0 <-> core 1)\n", (now() - t0) / ROUNDS * 1e9);
  pthread_join(t, 0);
  for (size_t S = 256 << 10; S <= (4u << 20); S *= 4) {
    n = S / 4; buf = aligned_alloc(64, S); idx = malloc(n / 16 * 4);
    for (size_t k = 0; k < n / 16; ++k) idx[k] = (uint32_t)(k * 16);
    for (size_t k = n / 16 - 1; k > 0; --k) { size_t j = rand() % (k + 1); uint32_t x = idx[k]; idx[k] = idx[j]; idx[j] = x; }
    // the same core writes then reads
    double own = 0; float s = 0;
    for (int r = 0; r < reps; ++r) { fill(r); double a = now(); for (size_t k = 0; k < n; k += 16) s += buf[idx[k / 16]]; own += now() - a; }
    sink = s;
    // core 0 writes, core 1 reads
    t_read = 0; atomic_store(&phase, 0); pthread_create(&t, 0, reader, 0);
    for (int r = 0; r < reps; ++r) { fill(r); atomic_store(&phase, 2 * r + 1); while (atomic_load(&phase) != 2 * r + 2) {} }
    pthread_join(t, 0);
    const double lines = (double)n / 16 * reps;
    printf("hand-off %5zu kB: random read of %zu lines, the writer's core %.1f ns/line, the other core %.1f ns/line\n",
           S >> 10, n / 16, own / lines * 1e9, t_read / lines * 1e9);
    free(buf); free(idx);
  }
  return 0;
}
