// Generated from jaxgran/submodels.py by `python -m jaxgran.submodels`; do not edit.
// The sub-model codes, flag bits, coefficient columns and scalar slots that the
// Python side passes to the native kernels.
#pragma once
#include <cstdint>
#include <type_traits>

namespace jaxgran {

enum Normal { NORMAL_LINEAR = 0, NORMAL_HERTZ = 1, NORMAL_LJ = 2, NORMAL_DMT = 3 };
enum History { HISTORY_SPRING = 1, HISTORY_SPRING_PROJECTED = 2, HISTORY_NONE = 0 };
enum Rolling { ROLLING_SDS = 1, ROLLING_NONE = 0 };

// the normal, rolling and history codes the kernels are compiled for (their dispatch is generated from these)
#define JAXGRAN_NORMAL_CODES(X) X(NORMAL_LINEAR) X(NORMAL_HERTZ) X(NORMAL_LJ) X(NORMAL_DMT)
#define JAXGRAN_ROLLING_CODES(X) X(ROLLING_SDS) X(ROLLING_NONE)
#define JAXGRAN_HISTORY_CODES(X) X(HISTORY_SPRING) X(HISTORY_SPRING_PROJECTED) X(HISTORY_NONE)

template <typename F>
inline void with_normal(int64_t code, F&& f) {
#define JAXGRAN_WITH(C) if (code == C) return f(std::integral_constant<int, C>{});
  JAXGRAN_NORMAL_CODES(JAXGRAN_WITH)
#undef JAXGRAN_WITH
}
template <typename F>
inline void with_rolling(int64_t code, F&& f) {
#define JAXGRAN_WITH(C) if (code == C) return f(std::integral_constant<int, C>{});
  JAXGRAN_ROLLING_CODES(JAXGRAN_WITH)
#undef JAXGRAN_WITH
}
template <typename F>
inline void with_history(int64_t code, F&& f) {
#define JAXGRAN_WITH(C) if (code == C) return f(std::integral_constant<int, C>{});
  JAXGRAN_HISTORY_CODES(JAXGRAN_WITH)
#undef JAXGRAN_WITH
}

// the normal laws that the pair kernel's SIMD lanes implement (the others take its scalar loop)
constexpr bool normal_in_lanes(int code) {
  return code == NORMAL_LINEAR || code == NORMAL_HERTZ;
}

// floats of per-contact history of a tangential (HISTORY_FLOATS) and a rolling model
constexpr int HISTORY_FLOATS = 3;
constexpr int ROLLING_FLOATS = 3;

constexpr int64_t FLAG_DAMPING = 1;
constexpr int64_t FLAG_FRICTION = 2;
constexpr int64_t FLAG_SPIN = 4;
constexpr int64_t FLAG_PERIODIC = 8;
constexpr int64_t FLAG_ROUGH = 16;
constexpr int64_t FLAG_CAPS = 32;

constexpr int C_K_N = 0;
constexpr int C_GAMMA_N = 1;
constexpr int C_GAMMA_S = 2;
constexpr int C_MU = 3;
constexpr int C_K_S = 4;
constexpr int C_COHESION = 5;
constexpr int C_K_R = 6;
constexpr int C_GAMMA_R = 7;
constexpr int C_MU_R = 8;
constexpr int N_COEFFS = 9;

constexpr int PAIR_DT = 0;
constexpr int PAIR_U_RESET = 1;
constexpr int PAIR_EPSILON = 2;
constexpr int PAIR_L = 3;
constexpr int N_PAIR_SCALARS = 4;

constexpr int WALL_DT = 0;
constexpr int WALL_U_RESET = 1;
constexpr int WALL_EPSILON = 2;
constexpr int WALL_L = 3;
constexpr int WALL_R = 4;
constexpr int WALL_OMEGA = 5;
constexpr int WALL_BUMPS = 6;
constexpr int WALL_PHI0 = 7;
constexpr int WALL_DTH = 8;
constexpr int WALL_NZ = 9;
constexpr int WALL_DZ = 10;
constexpr int N_WALL_SCALARS = 11;

}  // namespace jaxgran
