#include "common/nn/attention.h"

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
  c->A.resize(static_cast<Eigen::Index>(batch) * heads_ * tq, tk);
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
      auto Ab = c->A.middleRows((static_cast<Eigen::Index>(b) * heads_ + h) * tq, tq);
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
