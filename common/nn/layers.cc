#include "common/nn/layers.h"

#include <cmath>
#include <limits>
#include <stdexcept>

namespace rdar::nn {

// ---- Linear --------------------------------------------------------------------------------

Linear::Linear(ParamLayout* layout, const std::string& name, int in, int out, bool bias, float init_scale)
    : in_(in), out_(out) {
  w_ = layout->Add(name + ".w", in, out, Init::kUniformFanIn, init_scale, /*decay=*/true);
  if (bias) b_ = layout->Add(name + ".b", 1, out, Init::kZeros, 1.f, /*decay=*/false);
}

template <typename T>
void Linear::Forward(const Params<T>& p, const Mat<T>& x, Mat<T>* y, NoDeduce<Cache<T>>* cache) const {
  assert(x.cols() == in_);
  y->noalias() = x * p[w_];
  if (b_.valid()) y->rowwise() += p[b_].row(0);
  if (cache) cache->x = x;
}

template <typename T>
void Linear::Backward(const Params<T>& p, const Cache<T>& cache, const Mat<T>& dy, Params<T>* grads,
                      NoDeduce<Mat<T>>* dx) const {
  BackwardFromInput(p, cache.x, dy, grads, dx);
}

template <typename T>
void Linear::BackwardFromInput(const Params<T>& p, const Mat<T>& x, const Mat<T>& dy, Params<T>* grads,
                               NoDeduce<Mat<T>>* dx) const {
  (*grads)[w_].noalias() += x.transpose() * dy;
  if (b_.valid()) (*grads)[b_].row(0) += dy.colwise().sum();
  if (dx) dx->noalias() = dy * p[w_].transpose();
}

// ---- LayerNorm -----------------------------------------------------------------------------

LayerNorm::LayerNorm(ParamLayout* layout, const std::string& name, int dim, float eps) : dim_(dim), eps_(eps) {
  g_ = layout->Add(name + ".g", 1, dim, Init::kOnes, 1.f, /*decay=*/false);
  b_ = layout->Add(name + ".b", 1, dim, Init::kZeros, 1.f, /*decay=*/false);
}

template <typename T>
void LayerNorm::Forward(const Params<T>& p, const Mat<T>& x, Mat<T>* y, NoDeduce<Cache<T>>* cache) const {
  assert(x.cols() == dim_);
  // One pass per row (a row stays in L1): mean, variance, x̂, y.
  const Eigen::Index n = x.rows(), D = x.cols();
  const auto g = p[g_].row(0).array();
  const auto b = p[b_].row(0).array();
  y->resize(n, D);
  Mat<T> local;
  Mat<T>* xhat = cache ? &cache->xhat : &local;
  xhat->resize(n, D);
  if (cache) cache->rstd.resize(n);
  const T inv_d = T(1) / T(D);
  for (Eigen::Index i = 0; i < n; ++i) {
    const auto xr = x.row(i).array();
    const T mean = xr.sum() * inv_d;
    auto xh = xhat->row(i).array();
    xh = xr - mean;
    const T rstd = T(1) / std::sqrt(xh.square().sum() * inv_d + T(eps_));
    xh *= rstd;
    y->row(i).array() = xh * g + b;
    if (cache) cache->rstd(i) = rstd;
  }
}

template <typename T>
void LayerNorm::Backward(const Params<T>& p, const Cache<T>& c, const Mat<T>& dy, Params<T>* grads,
                         NoDeduce<Mat<T>>* dx) const {
  const Eigen::Index n = dy.rows(), D = dy.cols();
  const auto g = p[g_].row(0).array();
  RowVec<T> gg = RowVec<T>::Zero(D), gb = RowVec<T>::Zero(D), dxhat(D);
  if (dx) dx->resize(n, D);
  const T inv_d = T(1) / T(D);
  for (Eigen::Index i = 0; i < n; ++i) {
    const auto dyr = dy.row(i).array();
    const auto xh = c.xhat.row(i).array();
    gg.array() += dyr * xh;
    gb.array() += dyr;
    if (!dx) continue;
    dxhat.array() = dyr * g;
    const T m1 = dxhat.sum() * inv_d;
    const T m2 = (dxhat.array() * xh).sum() * inv_d;
    dx->row(i).array() = (dxhat.array() - m1 - xh * m2) * c.rstd(i);
  }
  (*grads)[g_].row(0) += gg;
  (*grads)[b_].row(0) += gb;
}

// ---- Activations ---------------------------------------------------------------------------

namespace {
template <typename T>
constexpr T kGeluC = T(0.7978845608028654);  // sqrt(2/pi)
template <typename T>
constexpr T kGeluA = T(0.044715);
}  // namespace

template <typename T>
void ActivationForward(Activation act, const Mat<T>& x, Mat<T>* y) {
  switch (act) {
    case Activation::kNone: *y = x; break;
    case Activation::kReLU: *y = x.cwiseMax(T(0)); break;
    case Activation::kGELU: {
      const auto xa = x.array();
      y->resize(x.rows(), x.cols());
      y->array() = T(0.5) * xa * (T(1) + (kGeluC<T> * (xa + kGeluA<T> * xa.cube())).tanh());
      break;
    }
  }
}

template <typename T>
void ActivationBackward(Activation act, const Mat<T>& x, const Mat<T>& dy, NoDeduce<Mat<T>>* dx) {
  switch (act) {
    case Activation::kNone: *dx = dy; break;
    case Activation::kReLU: *dx = (x.array() > T(0)).select(dy, T(0)); break;
    case Activation::kGELU: {
      const auto xa = x.array();
      const Eigen::Array<T, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> t =
          (kGeluC<T> * (xa + kGeluA<T> * xa.cube())).tanh();
      dx->resize(x.rows(), x.cols());
      dx->array() = dy.array() * (T(0.5) * (T(1) + t) + T(0.5) * xa * (T(1) - t.square()) * kGeluC<T> *
                                                          (T(1) + T(3) * kGeluA<T> * xa.square()));
      break;
    }
  }
}

// ---- MLP -----------------------------------------------------------------------------------

MLP::MLP(ParamLayout* layout, const std::string& name, const std::vector<int>& dims, Activation act,
         bool activate_last, float last_init_scale)
    : act_(act), activate_last_(activate_last) {
  if (dims.size() < 2) throw std::invalid_argument("MLP '" + name + "': needs at least {in, out}");
  for (size_t i = 0; i + 1 < dims.size(); ++i) {
    const bool last = i + 2 == dims.size();
    layers_.emplace_back(layout, name + "." + std::to_string(i), dims[i], dims[i + 1], true,
                         last ? last_init_scale : 1.f);
  }
}

template <typename T>
void MLP::Forward(const Params<T>& p, const Mat<T>& x, Mat<T>* y, NoDeduce<Cache<T>>* cache) const {
  const size_t n = layers_.size();
  if (cache) {
    cache->lin.resize(n);
    cache->pre.resize(n);
  }
  Mat<T> h, z;
  for (size_t i = 0; i < n; ++i) {
    const bool activated = i + 1 < n || activate_last_;
    const Mat<T>& in = i == 0 ? x : h;
    Mat<T>* out = activated ? &z : y;
    // The first layer's cache copies the caller's input; the hidden inputs are moved in.
    layers_[i].Forward(p, in, out, cache && i == 0 ? &cache->lin[0] : nullptr);
    if (cache && i > 0) cache->lin[i].x = std::move(h);
    if (activated) {
      ActivationForward(act_, z, i + 1 < n ? &h : y);
      if (cache) cache->pre[i] = std::move(z);
    }
  }
}

template <typename T>
void MLP::Backward(const Params<T>& p, const Cache<T>& cache, const Mat<T>& dy, Params<T>* grads,
                   NoDeduce<Mat<T>>* dx) const {
  const size_t n = layers_.size();
  Mat<T> g = dy, tmp;
  for (size_t k = n; k-- > 0;) {
    const bool activated = k + 1 < n || activate_last_;
    if (activated) {
      ActivationBackward(act_, cache.pre[k], g, &tmp);
      g.swap(tmp);
    }
    if (k == 0) {
      layers_[k].Backward(p, cache.lin[k], g, grads, dx);
    } else {
      layers_[k].Backward(p, cache.lin[k], g, grads, &tmp);
      g.swap(tmp);
    }
  }
}

// ---- LearnedTokens -------------------------------------------------------------------------

LearnedTokens::LearnedTokens(ParamLayout* layout, const std::string& name, int tokens, int dim, float init_std)
    : tokens_(tokens), dim_(dim) {
  id_ = layout->Add(name, tokens, dim, Init::kNormal, init_std, /*decay=*/false);
}

template <typename T>
void LearnedTokens::Forward(const Params<T>& p, int batch, Mat<T>* y) const {
  y->resize(static_cast<Eigen::Index>(batch) * tokens_, dim_);
  for (int b = 0; b < batch; ++b) y->middleRows(static_cast<Eigen::Index>(b) * tokens_, tokens_) = p[id_];
}

template <typename T>
void LearnedTokens::Backward(int batch, const Mat<T>& dy, Params<T>* grads) const {
  auto g = (*grads)[id_];
  for (int b = 0; b < batch; ++b) g += dy.middleRows(static_cast<Eigen::Index>(b) * tokens_, tokens_);
}

// ---- Masked set operations -----------------------------------------------------------------

template <typename T>
void MaskedMeanPool(const Mat<T>& x, int batch, const Mask& mask, Mat<T>* y) {
  const int tokens = static_cast<int>(x.rows() / batch);
  assert(MaskFits(mask, batch, tokens));
  y->setZero(batch, x.cols());
  for (int b = 0; b < batch; ++b) {
    int count = 0;
    for (int t = 0; t < tokens; ++t) {
      if (!Present(mask, b, t)) continue;
      y->row(b) += x.row(static_cast<Eigen::Index>(b) * tokens + t);
      ++count;
    }
    if (count > 0) y->row(b) /= T(count);
  }
}

template <typename T>
void MaskedMeanPoolBackward(const Mat<T>& dy, int batch, int tokens, const Mask& mask, NoDeduce<Mat<T>>* dx) {
  dx->setZero(static_cast<Eigen::Index>(batch) * tokens, dy.cols());
  for (int b = 0; b < batch; ++b) {
    int count = 0;
    for (int t = 0; t < tokens; ++t) count += Present(mask, b, t) ? 1 : 0;
    if (count == 0) continue;
    for (int t = 0; t < tokens; ++t)
      if (Present(mask, b, t)) dx->row(static_cast<Eigen::Index>(b) * tokens + t) = dy.row(b) / T(count);
  }
}

template <typename T>
void MaskedMaxPool(const Mat<T>& x, int batch, const Mask& mask, Mat<T>* y, ArgMax* argmax) {
  const int tokens = static_cast<int>(x.rows() / batch);
  const Eigen::Index d = x.cols();
  assert(MaskFits(mask, batch, tokens));
  y->setZero(batch, d);
  argmax->setConstant(batch, d, -1);
  for (int b = 0; b < batch; ++b) {
    for (int t = 0; t < tokens; ++t) {
      if (!Present(mask, b, t)) continue;
      const auto row = x.row(static_cast<Eigen::Index>(b) * tokens + t);
      for (Eigen::Index j = 0; j < d; ++j) {
        if ((*argmax)(b, j) < 0 || row(j) > (*y)(b, j)) {
          (*y)(b, j) = row(j);
          (*argmax)(b, j) = t;
        }
      }
    }
  }
}

template <typename T>
void MaskedMaxPoolBackward(const Mat<T>& dy, const ArgMax& argmax, int tokens, NoDeduce<Mat<T>>* dx) {
  const Eigen::Index batch = dy.rows(), d = dy.cols();
  dx->setZero(batch * tokens, d);
  for (Eigen::Index b = 0; b < batch; ++b)
    for (Eigen::Index j = 0; j < d; ++j)
      if (argmax(b, j) >= 0) (*dx)(b * tokens + argmax(b, j), j) = dy(b, j);
}

template <typename T>
void MaskedSoftmax(const Mat<T>& x, const Mask& mask, Mat<T>* y) {
  assert(MaskFits(mask, static_cast<int>(x.rows()), static_cast<int>(x.cols())));
  y->setZero(x.rows(), x.cols());
  for (Eigen::Index b = 0; b < x.rows(); ++b) {
    T mx = -std::numeric_limits<T>::infinity();
    bool any = false;
    for (Eigen::Index t = 0; t < x.cols(); ++t)
      if (Present(mask, b, t)) { mx = std::max(mx, x(b, t)); any = true; }
    if (!any) continue;
    T sum = 0;
    for (Eigen::Index t = 0; t < x.cols(); ++t)
      if (Present(mask, b, t)) sum += ((*y)(b, t) = std::exp(x(b, t) - mx));
    y->row(b) /= sum;
  }
}

template <typename T>
void MaskedSoftmaxBackward(const Mat<T>& y, const Mat<T>& dy, const Mask& mask, NoDeduce<Mat<T>>* dx) {
  dx->setZero(y.rows(), y.cols());
  for (Eigen::Index b = 0; b < y.rows(); ++b) {
    T s = 0;
    for (Eigen::Index t = 0; t < y.cols(); ++t)
      if (Present(mask, b, t)) s += y(b, t) * dy(b, t);
    for (Eigen::Index t = 0; t < y.cols(); ++t)
      if (Present(mask, b, t)) (*dx)(b, t) = y(b, t) * (dy(b, t) - s);
  }
}

template <typename T>
void MaskedLogSoftmax(const Mat<T>& x, const Mask& mask, Mat<T>* y) {
  assert(MaskFits(mask, static_cast<int>(x.rows()), static_cast<int>(x.cols())));
  y->setZero(x.rows(), x.cols());
  for (Eigen::Index b = 0; b < x.rows(); ++b) {
    T mx = -std::numeric_limits<T>::infinity();
    bool any = false;
    for (Eigen::Index t = 0; t < x.cols(); ++t)
      if (Present(mask, b, t)) { mx = std::max(mx, x(b, t)); any = true; }
    if (!any) continue;
    T sum = 0;
    for (Eigen::Index t = 0; t < x.cols(); ++t)
      if (Present(mask, b, t)) sum += std::exp(x(b, t) - mx);
    const T lse = mx + std::log(sum);
    for (Eigen::Index t = 0; t < x.cols(); ++t)
      if (Present(mask, b, t)) (*y)(b, t) = x(b, t) - lse;
  }
}

template <typename T>
void MaskedLogSoftmaxBackward(const Mat<T>& y, const Mat<T>& dy, const Mask& mask, NoDeduce<Mat<T>>* dx) {
  dx->setZero(y.rows(), y.cols());
  for (Eigen::Index b = 0; b < y.rows(); ++b) {
    T s = 0;
    for (Eigen::Index t = 0; t < y.cols(); ++t)
      if (Present(mask, b, t)) s += dy(b, t);
    for (Eigen::Index t = 0; t < y.cols(); ++t)
      if (Present(mask, b, t)) (*dx)(b, t) = dy(b, t) - std::exp(y(b, t)) * s;
  }
}

// ---- Token sets ----------------------------------------------------------------------------

template <typename T>
void ConcatTokens(const std::vector<const Mat<T>*>& parts, int batch, Mat<T>* y) {
  Eigen::Index total = 0, d = parts.empty() ? 0 : parts[0]->cols();
  for (const Mat<T>* m : parts) {
    assert(m->cols() == d && m->rows() % batch == 0);
    total += m->rows() / batch;
  }
  y->resize(total * batch, d);
  for (int b = 0; b < batch; ++b) {
    Eigen::Index off = b * total;
    for (const Mat<T>* m : parts) {
      const Eigen::Index t = m->rows() / batch;
      y->middleRows(off, t) = m->middleRows(b * t, t);
      off += t;
    }
  }
}

Mask ConcatMasks(const std::vector<const Mask*>& masks, const std::vector<int>& tokens, int batch) {
  int total = 0;
  for (int t : tokens) total += t;
  Mask out(batch, total);
  int off = 0;
  for (size_t i = 0; i < masks.size(); ++i) {
    if (masks[i] == nullptr || masks[i]->size() == 0) {
      out.middleCols(off, tokens[i]).setOnes();
    } else {
      assert(masks[i]->rows() == batch && masks[i]->cols() == tokens[i]);
      out.middleCols(off, tokens[i]) = *masks[i];
    }
    off += tokens[i];
  }
  return out;
}

template <typename T>
void SplitTokens(const Mat<T>& dy, int batch, const std::vector<int>& tokens, const std::vector<Mat<T>*>& dparts) {
  Eigen::Index total = 0;
  for (int t : tokens) total += t;
  assert(dy.rows() == total * batch);
  for (size_t i = 0; i < dparts.size(); ++i)
    if (dparts[i]) dparts[i]->resize(static_cast<Eigen::Index>(batch) * tokens[i], dy.cols());
  for (int b = 0; b < batch; ++b) {
    Eigen::Index off = b * total;
    for (size_t i = 0; i < tokens.size(); ++i) {
      if (i < dparts.size() && dparts[i])
        dparts[i]->middleRows(static_cast<Eigen::Index>(b) * tokens[i], tokens[i]) = dy.middleRows(off, tokens[i]);
      off += tokens[i];
    }
  }
}

// ---- Instantiations ------------------------------------------------------------------------

#define RDAR_NN_INSTANTIATE_LAYERS(T)                                                                       \
  template void Linear::Forward<T>(const Params<T>&, const Mat<T>&, Mat<T>*, Cache<T>*) const;                \
  template void Linear::Backward<T>(const Params<T>&, const Cache<T>&, const Mat<T>&, Params<T>*, Mat<T>*)    \
      const;                                                                                                  \
  template void Linear::BackwardFromInput<T>(const Params<T>&, const Mat<T>&, const Mat<T>&, Params<T>*,      \
                                             Mat<T>*) const;                                                  \
  template void LayerNorm::Forward<T>(const Params<T>&, const Mat<T>&, Mat<T>*, Cache<T>*) const;             \
  template void LayerNorm::Backward<T>(const Params<T>&, const Cache<T>&, const Mat<T>&, Params<T>*,          \
                                       Mat<T>*) const;                                                        \
  template void ActivationForward<T>(Activation, const Mat<T>&, Mat<T>*);                                     \
  template void ActivationBackward<T>(Activation, const Mat<T>&, const Mat<T>&, Mat<T>*);                     \
  template void MLP::Forward<T>(const Params<T>&, const Mat<T>&, Mat<T>*, Cache<T>*) const;                   \
  template void MLP::Backward<T>(const Params<T>&, const Cache<T>&, const Mat<T>&, Params<T>*, Mat<T>*) const; \
  template void LearnedTokens::Forward<T>(const Params<T>&, int, Mat<T>*) const;                              \
  template void LearnedTokens::Backward<T>(int, const Mat<T>&, Params<T>*) const;                             \
  template void MaskedMeanPool<T>(const Mat<T>&, int, const Mask&, Mat<T>*);                                  \
  template void MaskedMeanPoolBackward<T>(const Mat<T>&, int, int, const Mask&, Mat<T>*);                     \
  template void MaskedMaxPool<T>(const Mat<T>&, int, const Mask&, Mat<T>*, ArgMax*);                          \
  template void MaskedMaxPoolBackward<T>(const Mat<T>&, const ArgMax&, int, Mat<T>*);                         \
  template void MaskedSoftmax<T>(const Mat<T>&, const Mask&, Mat<T>*);                                        \
  template void MaskedSoftmaxBackward<T>(const Mat<T>&, const Mat<T>&, const Mask&, Mat<T>*);                 \
  template void MaskedLogSoftmax<T>(const Mat<T>&, const Mask&, Mat<T>*);                                     \
  template void MaskedLogSoftmaxBackward<T>(const Mat<T>&, const Mat<T>&, const Mask&, Mat<T>*);              \
  template void ConcatTokens<T>(const std::vector<const Mat<T>*>&, int, Mat<T>*);                             \
  template void SplitTokens<T>(const Mat<T>&, int, const std::vector<int>&, const std::vector<Mat<T>*>&);

RDAR_NN_INSTANTIATE_LAYERS(float)
RDAR_NN_INSTANTIATE_LAYERS(double)

}  // namespace rdar::nn
