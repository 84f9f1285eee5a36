// Multi-head attention (self and cross) with key masks, and the pre-norm transformer block,
// with explicit forward/backward passes (scheme in layers.h, token conventions in tensor.h).
// Absent keys get zero attention weight; a query whose keys are ALL absent attends to nothing
// (its attention weights and head outputs are 0, so the result is the output bias: finite,
// never NaN) and passes no gradient.
// Thread-safety: as layers.h — immutable layer objects; per-call caches/outputs/grads.
#pragma once

#include <string>

#include "common/nn/layers.h"

namespace rdar::nn {

// Queries from xq ((B*Tq) × d_model), keys/values from xkv ((B*Tk) × d_kv); key_mask B × Tk.
// Projections "<name>.q|k|v|o" (Linear with bias), heads of width d_model / heads, scaled dot
// product 1/sqrt(d_head). Self-attention: pass the same matrix as xq and xkv.
class MultiHeadAttention {
 public:
  MultiHeadAttention() = default;
  // d_kv = 0 means d_kv = d_model. d_model must be divisible by heads (else invalid_argument).
  MultiHeadAttention(ParamLayout* layout, const std::string& name, int d_model, int heads, int d_kv = 0);

  // Self-attention (the same matrix object passed as xq and xkv) projects Q, K and V with ONE
  // product x·[Wq|Wk|Wv] into P = [Q|K|V]; cross-attention projects P = Q and KV = [K|V]. The
  // backward pass mirrors this (one product per input for the weights and for the input
  // gradient), so the heads read strided column blocks of P / KV.
  template <typename T>
  struct Cache {
    Mat<T> xq, xkv;  // the inputs (xkv empty for self-attention: it is xq)
    Mat<T> P;        // self: (B*T) × 3·d_model = [Q|K|V]; cross: (B*Tq) × d_model = Q
    Mat<T> KV;       // cross only: (B*Tk) × 2·d_model = [K|V]
    Mat<T> A;        // attention weights, (B*H*Tq) × Tk: row (b*H + h)*Tq + i (only with a cache)
    Mat<T> O;        // concatenated head outputs, (B*Tq) × d_model
    Mask key_mask;
    int batch = 0, tq = 0, tk = 0;
    bool self = false;
  };

  template <typename T>
  void Forward(const Params<T>& p, int batch, const Mat<T>& xq, const Mat<T>& xkv,
               const Mask& key_mask, Mat<T>* y, NoDeduce<Cache<T>>* cache) const;
  // For self-attention (xq == xkv) the caller adds dxq + dxkv.
  template <typename T>
  void Backward(const Params<T>& p, const Cache<T>& cache, const Mat<T>& dy, Params<T>* grads,
                NoDeduce<Mat<T>>* dxq, NoDeduce<Mat<T>>* dxkv) const;
  // Backward of a self-attention forward: *dx = dxq + dxkv, computed as one product.
  template <typename T>
  void BackwardSelf(const Params<T>& p, const Cache<T>& cache, const Mat<T>& dy, Params<T>* grads,
                    NoDeduce<Mat<T>>* dx) const;

  int d_model() const { return d_model_; }
  int heads() const { return heads_; }
  int d_kv() const { return d_kv_; }

 private:
  // The head loops over P / KV given dP / dKV (same shapes) to fill; *dx* are the gradients
  // w.r.t. the projections' outputs.
  template <typename T>
  void HeadsBackward(const Cache<T>& c, const Mat<T>& dO, Mat<T>* dP, Mat<T>* dKV) const;
  // dP / dKV → parameter gradients and the input gradients (null = not needed).
  template <typename T>
  void ProjectionsBackward(const Params<T>& p, const Cache<T>& c, const Mat<T>& dP, const Mat<T>& dKV,
                           Params<T>* grads, Mat<T>* dxq, Mat<T>* dxkv, Mat<T>* dx_self) const;

  int d_model_ = 0, heads_ = 1, d_kv_ = 0;
  Linear q_, k_, v_, o_;
};

// Pre-norm transformer block:
//   self:  h = x + MHA(LN1(x), LN1(x); mask);           y = h + MLP(LN2(h))
//   cross: h = x + MHA(LN1(x), LNc(ctx); ctx_mask);     y = h + MLP(LN2(h))
// Parameters "<name>.ln1|attn|ln2|mlp" (+ "<name>.lnc" for cross). MLP: d_model → mlp_hidden →
// d_model with `act`. Tokens of x that are absent are still transformed (their outputs are
// finite and should be masked downstream); only keys are masked. Inference (no cache) over a
// large batch is tiled internally by sets (~512 token rows per tile); results are identical.
class TransformerBlock {
 public:
  TransformerBlock() = default;
  // d_ctx = 0: self-attention block; d_ctx > 0: cross-attention block over a context of width d_ctx.
  TransformerBlock(ParamLayout* layout, const std::string& name, int d_model, int heads,
                   int mlp_hidden, Activation act = Activation::kGELU, int d_ctx = 0);

  template <typename T>
  struct Cache {
    typename LayerNorm::template Cache<T> ln1, lnc, ln2;
    typename MultiHeadAttention::template Cache<T> attn;
    typename MLP::template Cache<T> mlp;
    Mat<T> h1, hc, h, g;  // LN1(x), LNc(ctx), residual after attention, LN2(h)
  };

  // Self-attention block; x (B*T) × d_model, mask B × T (keys).
  template <typename T>
  void Forward(const Params<T>& p, int batch, const Mat<T>& x, const Mask& mask, Mat<T>* y,
               NoDeduce<Cache<T>>* cache) const;
  // Cross-attention block; ctx (B*Tc) × d_ctx, ctx_mask B × Tc.
  template <typename T>
  void Forward(const Params<T>& p, int batch, const Mat<T>& x, const Mat<T>& ctx,
               const Mask& ctx_mask, Mat<T>* y, NoDeduce<Cache<T>>* cache) const;
  // dctx is only written by a cross block (may be null).
  template <typename T>
  void Backward(const Params<T>& p, const Cache<T>& cache, const Mat<T>& dy, Params<T>* grads,
                NoDeduce<Mat<T>>* dx, NoDeduce<Mat<T>>* dctx = nullptr) const;

  bool is_cross() const { return cross_; }
  int d_model() const { return attn_.d_model(); }
  const MultiHeadAttention& attention() const { return attn_; }

 private:
  bool cross_ = false;
  LayerNorm ln1_, lnc_, ln2_;
  MultiHeadAttention attn_;
  MLP mlp_;
};

}  // namespace rdar::nn
