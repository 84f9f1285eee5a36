// Tensor conventions of the neural-network core (rdar::nn): plain Eigen row-major matrices.
// Types only; no state, so no thread-safety concerns.
//
// Token batches: B sets of T tokens of width D are ONE row-major matrix of (B*T) rows × D
// columns; row b*T + t is token t of set b (so a scene's agents tensor, max_agents × agent_dim
// row-major, is a B = 1 token batch as is, and B scenes stack by rows). Which tokens are present
// is a Mask of B rows × T columns with 1 = present, 0 = absent (padding). An EMPTY mask (0×0)
// means "every token present". Per-set quantities (pooled features, per-token scores) are B × D
// or B × T matrices.
//
// Every layer is templated on the scalar T and explicitly instantiated for float (production)
// and double (gradient checks).
#pragma once

#include <cstdint>

#include <Eigen/Core>

namespace rdar::nn {

template <typename T>
using Mat = Eigen::Matrix<T, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
template <typename T>
using RowVec = Eigen::Matrix<T, 1, Eigen::Dynamic, Eigen::RowMajor>;
using MatF = Mat<float>;
using MatD = Mat<double>;

// Wraps a type so that it takes no part in template argument deduction: nullable pointer
// arguments (caches, input gradients) of the layer templates then accept a plain nullptr.
template <typename X>
struct NoDeduceT {
  using type = X;
};
template <typename X>
using NoDeduce = typename NoDeduceT<X>::type;

// B × T presence mask, 1 = present. Build from a scene: Mask m = Eigen::Map<const Mask>(ptr, B, T).
using Mask = Eigen::Array<uint8_t, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;

// True when `m` is empty (all present) or is `batch` × `tokens`.
inline bool MaskFits(const Mask& m, int batch, int tokens) {
  return m.size() == 0 || (m.rows() == batch && m.cols() == tokens);
}
// Presence of token t of set b under the "empty = all present" rule.
inline bool Present(const Mask& m, int b, int t) { return m.size() == 0 || m(b, t) != 0; }

}  // namespace rdar::nn
