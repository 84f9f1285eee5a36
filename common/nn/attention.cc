#include "common/nn/attention.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>

namespace rdar::nn {

MultiHeadAttention::MultiHeadAttention(ParamLayout* layout, const std::string& name, int d_model, int heads, int d_kv)
    : d_model_(d_model), heads_(heads), d_kv_(d_kv > 0 ? d_kv : d_model) {
  if (heads <= 0 || d_model % heads != 0)
    throw std::invalid_argument("MultiHeadAttention '" + name + "': d_model " + std::to_string(d_model) +
                                " is not divisible by heads " + std::to_string(heads));
  q_ = Linear(layout, name + ".q", d_model_, d_model_);
  k_ = Linear(layout, name + ".k", d_kv_, d_model_);
  v_ = Linear(layout, name + ".v", d_kv_, d_model_);
  o_ = Linear(layout, name + ".o", d_model_, d_model_);
}

namespace {
// [W_0 | W_1 | ...] and [b_0 | b_1 | ...] of Linear layers with the same input width.
template <typename T>
void StackLinears(const Params<T>& p, std::initializer_list<const Linear*> ls, Mat<T>* W, RowVec<T>* b) {
  Eigen::Index cols = 0;
  const Eigen::Index in = (*ls.begin())->in();
  for (const Linear* l : ls) cols += l->out();
  W->resize(in, cols);
  b->resize(cols);
  Eigen::Index off = 0;
  for (const Linear* l : ls) {
    W->middleCols(off, l->out()) = p[l->weight()];
    b->segment(off, l->out()) = p[l->bias()].row(0);
    off += l->out();
  }
}
// Adds x^T·dY and colsum(dY) into the stacked layers' gradients.
template <typename T>
void StackedGrads(const Mat<T>& x, const Mat<T>& dY, std::initializer_list<const Linear*> ls, Params<T>* grads) {
  const Mat<T> gW = x.transpose() * dY;
  const RowVec<T> gb = dY.colwise().sum();
  Eigen::Index off = 0;
  for (const Linear* l : ls) {
    (*grads)[l->weight()] += gW.middleCols(off, l->out());
    (*grads)[l->bias()].row(0) += gb.segment(off, l->out());
    off += l->out();
  }
}
}  // namespace

template <typename T>
void MultiHeadAttention::Forward(const Params<T>& p, int batch, const Mat<T>& xq, const Mat<T>& xkv,
                                 const Mask& key_mask, Mat<T>* y, NoDeduce<Cache<T>>* cache) const {
  const int tq = static_cast<int>(xq.rows() / batch);
  const int tk = static_cast<int>(xkv.rows() / batch);
  assert(xq.rows() == static_cast<Eigen::Index>(batch) * tq && xkv.rows() == static_cast<Eigen::Index>(batch) * tk);
  assert(MaskFits(key_mask, batch, tk));
  Cache<T> local;
  Cache<T>* c = cache ? cache : &local;
  const bool self = &xq == &xkv && d_kv_ == d_model_;
  c->batch = batch;
  c->tq = tq;
  c->tk = tk;
  c->self = self;
  c->key_mask = key_mask;
  Mat<T> W;
  RowVec<T> bias_w;
  if (self) {
    StackLinears<T>(p, {&q_, &k_, &v_}, &W, &bias_w);
    c->P.noalias() = xq * W;
    c->P.rowwise() += bias_w;
    c->KV.resize(0, 0);
  } else {
    q_.Forward(p, xq, &c->P, nullptr);
    StackLinears<T>(p, {&k_, &v_}, &W, &bias_w);
    c->KV.noalias() = xkv * W;
    c->KV.rowwise() += bias_w;
  }
  if (cache) {
    c->xq = xq;
    if (self) c->xkv.resize(0, 0);
    else c->xkv = xkv;
  }
  const int d = d_model_, dh = d / heads_;
  const Mat<T>& KVm = self ? c->P : c->KV;
  const int koff = self ? d : 0, voff = koff + d;
  const T scale = T(1) / std::sqrt(T(dh));
  // Training keeps every head's weights for Backward; inference reuses one Tq × Tk scratch
  // (stays in cache instead of streaming B·H·Tq·Tk weights through memory).
  Mat<T> scratch;
  if (cache) {
    c->A.resize(static_cast<Eigen::Index>(batch) * heads_ * tq, tk);
  } else {
    scratch.resize(tq, tk);
  }
  c->O.resize(static_cast<Eigen::Index>(batch) * tq, d_model_);
  RowVec<T> bias(tk);  // 0 for present keys, -inf for absent ones
  RowVec<T> keep(tk);  // 1 for present keys, 0 for absent ones (vectorised exp(-inf) is not exactly 0)
  for (int b = 0; b < batch; ++b) {
    int present = 0;
    for (int j = 0; j < tk; ++j) {
      const bool on = Present(key_mask, b, j);
      present += on ? 1 : 0;
      bias(j) = on ? T(0) : -std::numeric_limits<T>::infinity();
      keep(j) = on ? T(1) : T(0);
    }
    for (int h = 0; h < heads_; ++h) {
      Eigen::Ref<Mat<T>> Ab =
          cache ? Eigen::Ref<Mat<T>>(c->A.middleRows((static_cast<Eigen::Index>(b) * heads_ + h) * tq, tq))
                : Eigen::Ref<Mat<T>>(scratch);
      auto Ob = c->O.block(static_cast<Eigen::Index>(b) * tq, h * dh, tq, dh);
      if (present == 0) {  // nothing to attend to: zero weights, zero output
        Ab.setZero();
        Ob.setZero();
        continue;
      }
      const auto Qb = c->P.block(static_cast<Eigen::Index>(b) * tq, h * dh, tq, dh);
      const auto Kb = KVm.block(static_cast<Eigen::Index>(b) * tk, koff + h * dh, tk, dh);
      const auto Vb = KVm.block(static_cast<Eigen::Index>(b) * tk, voff + h * dh, tk, dh);
      Ab.noalias() = Qb * Kb.transpose();
      // Row by row (stays in L1): softmax of scale·s over the present keys. Absent keys' scores
      // are clamped to the row maximum before exp (no overflow) and then zeroed.
      for (int i = 0; i < tq; ++i) {
        Eigen::Map<Eigen::Array<T, 1, Eigen::Dynamic>> r(Ab.row(i).data(), tk);
        if (present < tk) {
          const T mx = (r + bias.array()).maxCoeff();
          r = ((r - mx).min(T(0)) * scale).exp() * keep.array();
        } else {
          const T mx = r.maxCoeff();
          r = ((r - mx) * scale).exp();
        }
        r *= T(1) / r.sum();
      }
      Ob.noalias() = Ab * Vb;
    }
  }
  o_.Forward(p, c->O, y, nullptr);
}

template <typename T>
void MultiHeadAttention::HeadsBackward(const Cache<T>& c, const Mat<T>& dO, Mat<T>* dP, Mat<T>* dKV) const {
  const int batch = c.batch, tq = c.tq, tk = c.tk;
  const int d = d_model_, dh = d / heads_;
  const T scale = T(1) / std::sqrt(T(dh));
  const Mat<T>& KVm = c.self ? c.P : c.KV;
  Mat<T>& dKVm = c.self ? *dP : *dKV;
  const int koff = c.self ? d : 0, voff = koff + d;
  Mat<T> dA(tq, tk);
  for (int b = 0; b < batch; ++b) {
    bool any = false;
    for (int j = 0; j < tk && !any; ++j) any = Present(c.key_mask, b, j);
    for (int h = 0; h < heads_; ++h) {
      auto dQb = dP->block(static_cast<Eigen::Index>(b) * tq, h * dh, tq, dh);
      auto dKb = dKVm.block(static_cast<Eigen::Index>(b) * tk, koff + h * dh, tk, dh);
      auto dVb = dKVm.block(static_cast<Eigen::Index>(b) * tk, voff + h * dh, tk, dh);
      if (!any) {
        dQb.setZero();
        dKb.setZero();
        dVb.setZero();
        continue;
      }
      const auto Ab = c.A.middleRows((static_cast<Eigen::Index>(b) * heads_ + h) * tq, tq);
      const auto dOb = dO.block(static_cast<Eigen::Index>(b) * tq, h * dh, tq, dh);
      const auto Qb = c.P.block(static_cast<Eigen::Index>(b) * tq, h * dh, tq, dh);
      const auto Kb = KVm.block(static_cast<Eigen::Index>(b) * tk, koff + h * dh, tk, dh);
      const auto Vb = KVm.block(static_cast<Eigen::Index>(b) * tk, voff + h * dh, tk, dh);
      dVb.noalias() = Ab.transpose() * dOb;
      dA.noalias() = dOb * Vb.transpose();
      for (int i = 0; i < tq; ++i) {  // dS = A ⊙ (dA − rowsum(dA ⊙ A)), scaled; row by row
        Eigen::Map<Eigen::Array<T, 1, Eigen::Dynamic>> r(dA.row(i).data(), tk);
        const Eigen::Map<const Eigen::Array<T, 1, Eigen::Dynamic>> a(Ab.row(i).data(), tk);
        const T rs = (r * a).sum();
        r = (r - rs) * a * scale;
      }
      dQb.noalias() = dA * Kb;
      dKb.noalias() = dA.transpose() * Qb;
    }
  }
}

template <typename T>
void MultiHeadAttention::ProjectionsBackward(const Params<T>& p, const Cache<T>& c, const Mat<T>& dP, const Mat<T>& dKV,
                                             Params<T>* grads, Mat<T>* dxq, Mat<T>* dxkv, Mat<T>* dx_self) const {
  const int d = d_model_;
  Mat<T> W;
  RowVec<T> unused;
  if (c.self) {
    StackedGrads<T>(c.xq, dP, {&q_, &k_, &v_}, grads);
    if (dx_self) {
      StackLinears<T>(p, {&q_, &k_, &v_}, &W, &unused);
      dx_self->noalias() = dP * W.transpose();
    }
    if (dxq) dxq->noalias() = dP.leftCols(d) * p[q_.weight()].transpose();
    if (dxkv) {
      StackLinears<T>(p, {&k_, &v_}, &W, &unused);
      dxkv->noalias() = dP.rightCols(2 * d) * W.transpose();
    }
    return;
  }
  q_.BackwardFromInput(p, c.xq, dP, grads, dxq);
  StackedGrads<T>(c.xkv, dKV, {&k_, &v_}, grads);
  if (dxkv) {
    StackLinears<T>(p, {&k_, &v_}, &W, &unused);
    dxkv->noalias() = dKV * W.transpose();
  }
}

template <typename T>
void MultiHeadAttention::Backward(const Params<T>& p, const Cache<T>& c, const Mat<T>& dy, Params<T>* grads,
                                  NoDeduce<Mat<T>>* dxq, NoDeduce<Mat<T>>* dxkv) const {
  Mat<T> dO, dP(c.P.rows(), c.P.cols()), dKV(c.KV.rows(), c.KV.cols());
  o_.BackwardFromInput(p, c.O, dy, grads, &dO);
  HeadsBackward<T>(c, dO, &dP, &dKV);
  ProjectionsBackward<T>(p, c, dP, dKV, grads, dxq, dxkv, nullptr);
}

template <typename T>
void MultiHeadAttention::BackwardSelf(const Params<T>& p, const Cache<T>& c, const Mat<T>& dy, Params<T>* grads,
                                      NoDeduce<Mat<T>>* dx) const {
  if (!c.self) throw std::logic_error("MultiHeadAttention::BackwardSelf after a cross-attention forward");
  Mat<T> dO, dP(c.P.rows(), c.P.cols()), dKV;
  o_.BackwardFromInput(p, c.O, dy, grads, &dO);
  HeadsBackward<T>(c, dO, &dP, &dKV);
  ProjectionsBackward<T>(p, c, dP, dKV, grads, nullptr, nullptr, dx);
}

// ---- TransformerBlock ----------------------------------------------------------------------

namespace {
// Sets per inference tile: about 512 token rows, so a tile's activations (rows × 4·D MLP
// hidden included) stay in L2 between the block's passes instead of streaming through memory.
int InferenceChunk(int batch, Eigen::Index tokens) {
  constexpr Eigen::Index kRows = 512;
  return static_cast<int>(std::max<Eigen::Index>(1, std::min<Eigen::Index>(batch, kRows / std::max<Eigen::Index>(1, tokens))));
}
}  // namespace

TransformerBlock::TransformerBlock(ParamLayout* layout, const std::string& name, int d_model, int heads,
                                   int mlp_hidden, Activation act, int d_ctx)
    : cross_(d_ctx > 0) {
  ln1_ = LayerNorm(layout, name + ".ln1", d_model);
  if (cross_) lnc_ = LayerNorm(layout, name + ".lnc", d_ctx);
  attn_ = MultiHeadAttention(layout, name + ".attn", d_model, heads, cross_ ? d_ctx : d_model);
  ln2_ = LayerNorm(layout, name + ".ln2", d_model);
  mlp_ = MLP(layout, name + ".mlp", {d_model, mlp_hidden, d_model}, act);
}

template <typename T>
void TransformerBlock::Forward(const Params<T>& p, int batch, const Mat<T>& x, const Mask& mask, Mat<T>* y,
                               NoDeduce<Cache<T>>* cache) const {
  if (cross_) throw std::logic_error("TransformerBlock: cross block called without a context");
  const Eigen::Index tx = x.rows() / batch;
  const int chunk = InferenceChunk(batch, tx);
  if (!cache && chunk < batch) {  // inference over a large batch: tile by sets to stay in cache
    y->resize(x.rows(), x.cols());
    Mat<T> xc, yc;
    for (int b0 = 0; b0 < batch; b0 += chunk) {
      const int nb = std::min(chunk, batch - b0);
      xc = x.middleRows(b0 * tx, nb * tx);
      Forward(p, nb, xc, mask.size() ? Mask(mask.middleRows(b0, nb)) : Mask(), &yc, nullptr);
      y->middleRows(b0 * tx, nb * tx) = yc;
    }
    return;
  }
  Cache<T> local;
  Cache<T>* c = cache ? cache : &local;
  const bool keep = cache != nullptr;
  ln1_.Forward(p, x, &c->h1, keep ? &c->ln1 : nullptr);
  attn_.Forward(p, batch, c->h1, c->h1, mask, &c->h, keep ? &c->attn : nullptr);
  c->h += x;
  ln2_.Forward(p, c->h, &c->g, keep ? &c->ln2 : nullptr);
  mlp_.Forward(p, c->g, y, keep ? &c->mlp : nullptr);
  *y += c->h;
}

template <typename T>
void TransformerBlock::Forward(const Params<T>& p, int batch, const Mat<T>& x, const Mat<T>& ctx,
                               const Mask& ctx_mask, Mat<T>* y, NoDeduce<Cache<T>>* cache) const {
  if (!cross_) throw std::logic_error("TransformerBlock: self block called with a context");
  const Eigen::Index tx = x.rows() / batch, tc = ctx.rows() / batch;
  const int chunk = InferenceChunk(batch, std::max(tx, tc));
  if (!cache && chunk < batch) {  // inference over a large batch: tile by sets to stay in cache
    y->resize(x.rows(), x.cols());
    Mat<T> xc, cc, yc;
    for (int b0 = 0; b0 < batch; b0 += chunk) {
      const int nb = std::min(chunk, batch - b0);
      xc = x.middleRows(b0 * tx, nb * tx);
      cc = ctx.middleRows(b0 * tc, nb * tc);
      Forward(p, nb, xc, cc, ctx_mask.size() ? Mask(ctx_mask.middleRows(b0, nb)) : Mask(), &yc, nullptr);
      y->middleRows(b0 * tx, nb * tx) = yc;
    }
    return;
  }
  Cache<T> local;
  Cache<T>* c = cache ? cache : &local;
  const bool keep = cache != nullptr;
  ln1_.Forward(p, x, &c->h1, keep ? &c->ln1 : nullptr);
  lnc_.Forward(p, ctx, &c->hc, keep ? &c->lnc : nullptr);
  attn_.Forward(p, batch, c->h1, c->hc, ctx_mask, &c->h, keep ? &c->attn : nullptr);
  c->h += x;
  ln2_.Forward(p, c->h, &c->g, keep ? &c->ln2 : nullptr);
  mlp_.Forward(p, c->g, y, keep ? &c->mlp : nullptr);
  *y += c->h;
}

template <typename T>
void TransformerBlock::Backward(const Params<T>& p, const Cache<T>& c, const Mat<T>& dy, Params<T>* grads,
                                NoDeduce<Mat<T>>* dx, NoDeduce<Mat<T>>* dctx) const {
  Mat<T> dg, dh, t1, t2;
  mlp_.Backward(p, c.mlp, dy, grads, &dg);
  ln2_.Backward(p, c.ln2, dg, grads, &dh);
  dh += dy;  // residual
  if (cross_) {
    attn_.Backward(p, c.attn, dh, grads, &t1, &t2);
    lnc_.Backward(p, c.lnc, t2, grads, dctx);
  } else {
    attn_.BackwardSelf(p, c.attn, dh, grads, &t1);
  }
  if (dx) {
    ln1_.Backward(p, c.ln1, t1, grads, dx);
    *dx += dh;
  } else {
    ln1_.Backward(p, c.ln1, t1, grads, static_cast<Mat<T>*>(nullptr));
  }
}

#define RDAR_NN_INSTANTIATE_ATTENTION(T)                                                                      \
  template void MultiHeadAttention::Forward<T>(const Params<T>&, int, const Mat<T>&, const Mat<T>&,           \
                                               const Mask&, Mat<T>*, Cache<T>*) const;                       \
  template void MultiHeadAttention::Backward<T>(const Params<T>&, const Cache<T>&, const Mat<T>&, Params<T>*, \
                                                Mat<T>*, Mat<T>*) const;                                     \
  template void MultiHeadAttention::BackwardSelf<T>(const Params<T>&, const Cache<T>&, const Mat<T>&,         \
                                                    Params<T>*, Mat<T>*) const;                              \
  template void TransformerBlock::Forward<T>(const Params<T>&, int, const Mat<T>&, const Mask&, Mat<T>*,      \
                                             Cache<T>*) const;                                               \
  template void TransformerBlock::Forward<T>(const Params<T>&, int, const Mat<T>&, const Mat<T>&,             \
                                             const Mask&, Mat<T>*, Cache<T>*) const;                         \
  template void TransformerBlock::Backward<T>(const Params<T>&, const Cache<T>&, const Mat<T>&, Params<T>*,   \
                                              Mat<T>*, Mat<T>*) const;

RDAR_NN_INSTANTIATE_ATTENTION(float)
RDAR_NN_INSTANTIATE_ATTENTION(double)

}  // namespace rdar::nn
