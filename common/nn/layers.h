// Building blocks of the networks (linear, layer norm, activations, MLP, learned tokens, masked
// pooling, masked softmax / log-softmax, token concatenation), each with an explicit forward and
// backward pass over token batches (conventions in tensor.h).
//
// Gradient scheme (no tape): a layer object only describes the architecture (dimensions and the
// ParamIds it registered); values, gradients and activations live outside it.
//   Forward(params, inputs..., outputs..., cache)   — cache may be null for inference; when given
//                                                      it keeps what Backward needs.
//   Backward(params, cache, d_outputs..., grads, d_inputs...)
//                                                    — ADDS parameter gradients into *grads (a
//                                                      Params<T> of the same layout; zero it
//                                                      first) and OVERWRITES d_inputs (any may be
//                                                      null when not needed).
// A model is a struct of layers whose Forward calls its layers' Forwards in order, keeping their
// caches in a model cache, and whose Backward calls their Backwards in reverse order.
// Outputs must not alias inputs.
// Thread-safety: layer objects are immutable after construction; any number of threads may run
// Forward/Backward on one layer at once as long as each uses its own cache, outputs and grads.
#pragma once

#include <string>
#include <vector>

#include "common/nn/params.h"
#include "common/nn/tensor.h"

namespace rdar::nn {

// y = x W + b. x: N × in, W: in × out ("<name>.w"), b: 1 × out ("<name>.b"), y: N × out.
class Linear {
 public:
  Linear() = default;
  // Init: W ~ U(±init_scale/sqrt(in)), b = 0.
  Linear(ParamLayout* layout, const std::string& name, int in, int out, bool bias = true,
         float init_scale = 1.f);

  template <typename T>
  struct Cache {
    Mat<T> x;
  };

  template <typename T>
  void Forward(const Params<T>& p, const Mat<T>& x, Mat<T>* y, NoDeduce<Cache<T>>* cache) const;
  template <typename T>
  void Backward(const Params<T>& p, const Cache<T>& cache, const Mat<T>& dy, Params<T>* grads,
                NoDeduce<Mat<T>>* dx) const;
  // Backward given the forward input x itself (for callers that keep x anyway and so need no
  // Cache copy of it).
  template <typename T>
  void BackwardFromInput(const Params<T>& p, const Mat<T>& x, const Mat<T>& dy, Params<T>* grads,
                         NoDeduce<Mat<T>>* dx) const;

  int in() const { return in_; }
  int out() const { return out_; }
  ParamId weight() const { return w_; }
  ParamId bias() const { return b_; }  // invalid when built without bias

 private:
  int in_ = 0, out_ = 0;
  ParamId w_, b_;
};

// Per-row layer normalisation: y = (x - mean) / sqrt(var + eps) * gamma + beta, over D columns.
// gamma ("<name>.g", init 1) and beta ("<name>.b", init 0) are 1 × D.
class LayerNorm {
 public:
  LayerNorm() = default;
  LayerNorm(ParamLayout* layout, const std::string& name, int dim, float eps = 1e-5f);

  template <typename T>
  struct Cache {
    Mat<T> xhat;                                     // normalised input, N × D
    Eigen::Matrix<T, Eigen::Dynamic, 1> rstd;        // 1 / sqrt(var + eps), N
  };

  template <typename T>
  void Forward(const Params<T>& p, const Mat<T>& x, Mat<T>* y, NoDeduce<Cache<T>>* cache) const;
  template <typename T>
  void Backward(const Params<T>& p, const Cache<T>& cache, const Mat<T>& dy, Params<T>* grads,
                NoDeduce<Mat<T>>* dx) const;

  int dim() const { return dim_; }

 private:
  int dim_ = 0;
  float eps_ = 1e-5f;
  ParamId g_, b_;
};

// Element-wise activations. GELU is the tanh approximation
// 0.5 x (1 + tanh(sqrt(2/pi) (x + 0.044715 x³))).
enum class Activation { kNone, kReLU, kGELU };

template <typename T>
void ActivationForward(Activation act, const Mat<T>& x, Mat<T>* y);
// dx = dy ⊙ act'(x), with x the activation's INPUT.
template <typename T>
void ActivationBackward(Activation act, const Mat<T>& x, const Mat<T>& dy, NoDeduce<Mat<T>>* dx);

// Multi-layer perceptron: dims = {in, h1, ..., out}; Linear layers "<name>.0", "<name>.1", ...
// with `act` between them and, if activate_last, after the last.
class MLP {
 public:
  MLP() = default;
  MLP(ParamLayout* layout, const std::string& name, const std::vector<int>& dims,
      Activation act = Activation::kReLU, bool activate_last = false, float last_init_scale = 1.f);

  template <typename T>
  struct Cache {
    std::vector<typename Linear::template Cache<T>> lin;
    std::vector<Mat<T>> pre;  // pre-activation outputs of the activated layers
  };

  template <typename T>
  void Forward(const Params<T>& p, const Mat<T>& x, Mat<T>* y, NoDeduce<Cache<T>>* cache) const;
  template <typename T>
  void Backward(const Params<T>& p, const Cache<T>& cache, const Mat<T>& dy, Params<T>* grads,
                NoDeduce<Mat<T>>* dx) const;

  int in() const { return layers_.front().in(); }
  int out() const { return layers_.back().out(); }
  const std::vector<Linear>& layers() const { return layers_; }

 private:
  std::vector<Linear> layers_;
  Activation act_ = Activation::kReLU;
  bool activate_last_ = false;
};

// M learned tokens of width D ("<name>", M × D, N(0, 0.02²)) broadcast to every set of a batch:
// y is (B*M) × D. E.g. the latent queries of the scene encoder, or a learned ego/CLS token.
class LearnedTokens {
 public:
  LearnedTokens() = default;
  LearnedTokens(ParamLayout* layout, const std::string& name, int tokens, int dim, float init_std = 0.02f);

  template <typename T>
  void Forward(const Params<T>& p, int batch, Mat<T>* y) const;
  // Sums dy over the batch into the tokens' gradient.
  template <typename T>
  void Backward(int batch, const Mat<T>& dy, Params<T>* grads) const;

  int tokens() const { return tokens_; }
  int dim() const { return dim_; }
  ParamId id() const { return id_; }

 private:
  int tokens_ = 0, dim_ = 0;
  ParamId id_;
};

// ---- Masked set operations (no parameters) -------------------------------------------------

// Mean over the present tokens of each set: x (B*T) × D → y B × D. A set with no present token
// gives a zero row.
template <typename T>
void MaskedMeanPool(const Mat<T>& x, int batch, const Mask& mask, Mat<T>* y);
template <typename T>
void MaskedMeanPoolBackward(const Mat<T>& dy, int batch, int tokens, const Mask& mask, NoDeduce<Mat<T>>* dx);

// Max over the present tokens of each set, per column: x (B*T) × D → y B × D; *argmax (B × D)
// receives the winning token index, -1 for an empty set (whose output row is 0).
using ArgMax = Eigen::Matrix<int, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
template <typename T>
void MaskedMaxPool(const Mat<T>& x, int batch, const Mask& mask, Mat<T>* y, ArgMax* argmax);
template <typename T>
void MaskedMaxPoolBackward(const Mat<T>& dy, const ArgMax& argmax, int tokens, NoDeduce<Mat<T>>* dx);

// Softmax over the present entries of each row: x, y are B × T (mask B × T, empty = all).
// Absent entries get probability 0; a row with no present entry is all 0 (never NaN).
template <typename T>
void MaskedSoftmax(const Mat<T>& x, const Mask& mask, Mat<T>* y);
// Given y = MaskedSoftmax(x) and dL/dy, dx = y ⊙ (dy − Σ_present y·dy); 0 where absent.
template <typename T>
void MaskedSoftmaxBackward(const Mat<T>& y, const Mat<T>& dy, const Mask& mask, NoDeduce<Mat<T>>* dx);

// Log-softmax over the present entries of each row. Absent entries are set to 0 (NOT −inf, so
// that products and sums stay finite): the caller must mask them out of any loss.
template <typename T>
void MaskedLogSoftmax(const Mat<T>& x, const Mask& mask, Mat<T>* y);
// Given y = MaskedLogSoftmax(x) and dL/dy, dx = dy − softmax ⊙ Σ_present dy; 0 where absent.
template <typename T>
void MaskedLogSoftmaxBackward(const Mat<T>& y, const Mat<T>& dy, const Mask& mask, NoDeduce<Mat<T>>* dx);

// ---- Token sets ----------------------------------------------------------------------------

// Concatenates token sets set by set: parts[i] is (B*T_i) × D; y is (B*ΣT_i) × D with, in each
// set, the tokens of part 0, then part 1, ... (e.g. [ego | agents] or [agents | road | route]).
template <typename T>
void ConcatTokens(const std::vector<const Mat<T>*>& parts, int batch, Mat<T>* y);
// The matching mask; masks[i] is B × T_i or empty (= all present), tokens[i] = T_i.
Mask ConcatMasks(const std::vector<const Mask*>& masks, const std::vector<int>& tokens, int batch);
// Backward of ConcatTokens: splits dy into parts (*dparts[i] is (B*T_i) × D; null = skip).
template <typename T>
void SplitTokens(const Mat<T>& dy, int batch, const std::vector<int>& tokens,
                 const std::vector<Mat<T>*>& dparts);

}  // namespace rdar::nn
