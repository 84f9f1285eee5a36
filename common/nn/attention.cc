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

template <typename T>
void MultiHeadAttention::Forward(const Params<T>& p, int batch, const Mat<T>& xq, const Mat<T>& xkv,
                                 const Mask& key_mask, Mat<T>* y, NoDeduce<Cache<T>>* cache) const {
  const int tq = static_cast<int>(xq.rows() / batch);
  const int tk = static_cast<int>(xkv.rows() / batch);
  assert(xq.rows() == static_cast<Eigen::Index>(batch) * tq && xkv.rows() == static_cast<Eigen::Index>(batch) * tk);
  assert(MaskFits(key_mask, batch, tk));
  Cache<T> local;
  Cache<T>* c = cache ? cache : &local;
  c->batch = batch;
  c->tq = tq;
  c->tk = tk;
  c->key_mask = key_mask;
  q_.Forward(p, xq, &c->Q, cache ? &c->q : nullptr);
  k_.Forward(p, xkv, &c->K, cache ? &c->k : nullptr);
  v_.Forward(p, xkv, &c->V, cache ? &c->v : nullptr);

  const int dh = d_model_ / heads_;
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
      const auto Qb = c->Q.block(static_cast<Eigen::Index>(b) * tq, h * dh, tq, dh);
      const auto Kb = c->K.block(static_cast<Eigen::Index>(b) * tk, h * dh, tk, dh);
      const auto Vb = c->V.block(static_cast<Eigen::Index>(b) * tk, h * dh, tk, dh);
      Ab.noalias() = (Qb * scale) * Kb.transpose();
      if (present < tk) Ab.rowwise() += bias;
      const Eigen::Matrix<T, Eigen::Dynamic, 1> mx = Ab.rowwise().maxCoeff();
      Ab.colwise() -= mx;
      Ab = Ab.array().exp().matrix();
      if (present < tk) Ab.array().rowwise() *= keep.array();
      const Eigen::Matrix<T, Eigen::Dynamic, 1> inv = Ab.rowwise().sum().cwiseInverse();
      Ab.array().colwise() *= inv.array();
      Ob.noalias() = Ab * Vb;
    }
  }
  o_.Forward(p, c->O, y, cache ? &c->o : nullptr);
}

template <typename T>
void MultiHeadAttention::Backward(const Params<T>& p, const Cache<T>& c, const Mat<T>& dy, Params<T>* grads,
                                  NoDeduce<Mat<T>>* dxq, NoDeduce<Mat<T>>* dxkv) const {
  const int batch = c.batch, tq = c.tq, tk = c.tk;
  const int dh = d_model_ / heads_;
  const T scale = T(1) / std::sqrt(T(dh));
  Mat<T> dO;
  o_.Backward(p, c.o, dy, grads, &dO);
  Mat<T> dQ(static_cast<Eigen::Index>(batch) * tq, d_model_);
  Mat<T> dK(static_cast<Eigen::Index>(batch) * tk, d_model_);
  Mat<T> dV(static_cast<Eigen::Index>(batch) * tk, d_model_);
  Mat<T> dA(tq, tk);
  Eigen::Matrix<T, Eigen::Dynamic, 1> rs(tq);
  for (int b = 0; b < batch; ++b) {
    bool any = false;
    for (int j = 0; j < tk && !any; ++j) any = Present(c.key_mask, b, j);
    for (int h = 0; h < heads_; ++h) {
      auto dQb = dQ.block(static_cast<Eigen::Index>(b) * tq, h * dh, tq, dh);
      auto dKb = dK.block(static_cast<Eigen::Index>(b) * tk, h * dh, tk, dh);
      auto dVb = dV.block(static_cast<Eigen::Index>(b) * tk, h * dh, tk, dh);
      if (!any) {
        dQb.setZero();
        dKb.setZero();
        dVb.setZero();
        continue;
      }
      const auto Ab = c.A.middleRows((static_cast<Eigen::Index>(b) * heads_ + h) * tq, tq);
      const auto dOb = dO.block(static_cast<Eigen::Index>(b) * tq, h * dh, tq, dh);
      const auto Qb = c.Q.block(static_cast<Eigen::Index>(b) * tq, h * dh, tq, dh);
      const auto Kb = c.K.block(static_cast<Eigen::Index>(b) * tk, h * dh, tk, dh);
      const auto Vb = c.V.block(static_cast<Eigen::Index>(b) * tk, h * dh, tk, dh);
      dVb.noalias() = Ab.transpose() * dOb;
      dA.noalias() = dOb * Vb.transpose();
      rs = (dA.array() * Ab.array()).rowwise().sum();
      dA.colwise() -= rs;
      dA.array() *= Ab.array() * scale;  // dS, already scaled
      dQb.noalias() = dA * Kb;
      dKb.noalias() = dA.transpose() * Qb;
    }
  }
  q_.Backward(p, c.q, dQ, grads, dxq);
  if (dxkv) {
    Mat<T> tmp;
    k_.Backward(p, c.k, dK, grads, dxkv);
    v_.Backward(p, c.v, dV, grads, &tmp);
    *dxkv += tmp;
  } else {
    k_.Backward(p, c.k, dK, grads, static_cast<Mat<T>*>(nullptr));
    v_.Backward(p, c.v, dV, grads, static_cast<Mat<T>*>(nullptr));
  }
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
    attn_.Backward(p, c.attn, dh, grads, &t1, &t2);
    t1 += t2;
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
  template void TransformerBlock::Forward<T>(const Params<T>&, int, const Mat<T>&, const Mask&, Mat<T>*,      \
                                             Cache<T>*) const;                                               \
  template void TransformerBlock::Forward<T>(const Params<T>&, int, const Mat<T>&, const Mat<T>&,             \
                                             const Mask&, Mat<T>*, Cache<T>*) const;                         \
  template void TransformerBlock::Backward<T>(const Params<T>&, const Cache<T>&, const Mat<T>&, Params<T>*,   \
                                              Mat<T>*, Mat<T>*) const;

RDAR_NN_INSTANTIATE_ATTENTION(float)
RDAR_NN_INSTANTIATE_ATTENTION(double)

}  // namespace rdar::nn
