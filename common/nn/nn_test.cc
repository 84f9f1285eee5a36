// Tests of the neural-network core: every backward pass against central finite differences in
// double (masked and unmasked, attention with partially and fully masked rows), a small model
// trained on a masked-set task, parameter/optimizer persistence and architecture checks.
#include <cmath>
#include <cstdio>
#include <functional>
#include <random>
#include <string>

#include <gtest/gtest.h>
#include <yaml-cpp/yaml.h>

#include "common/core/checksum.h"
#include "common/nn/nn.h"

namespace rdar::nn {
namespace {

using Layout = std::shared_ptr<ParamLayout>;

template <typename T>
Mat<T> Rand(int rows, int cols, std::mt19937* rng, double scale = 1.0) {
  std::normal_distribution<double> n(0.0, scale);
  Mat<T> m(rows, cols);
  for (Eigen::Index i = 0; i < m.size(); ++i) m.data()[i] = static_cast<T>(n(*rng));
  return m;
}

double Dot(const MatD& a, const MatD& b) { return (a.array() * b.array()).sum(); }

// Random parameter values (not the init: gains ≠ 1, biases ≠ 0 so every path is exercised).
void Randomise(Params<double>* p, std::mt19937* rng, double scale = 0.5) {
  std::normal_distribution<double> n(0.0, scale);
  for (double& v : p->values()) v = n(*rng);
}

// Central differences of `loss` w.r.t. x[0..n) against `analytic`.
void CheckGrad(const std::string& what, double* x, size_t n, const double* analytic,
               const std::function<double()>& loss, double tol = 1e-6) {
  const double eps = 1e-5;
  int bad = 0;
  for (size_t i = 0; i < n; ++i) {
    const double save = x[i];
    x[i] = save + eps;
    const double lp = loss();
    x[i] = save - eps;
    const double lm = loss();
    x[i] = save;
    const double num = (lp - lm) / (2 * eps);
    if (std::abs(num - analytic[i]) > tol * std::max(1.0, std::abs(num))) {
      if (++bad <= 5) ADD_FAILURE() << what << "[" << i << "]: analytic " << analytic[i] << " numeric " << num;
    }
  }
  EXPECT_EQ(bad, 0) << what << ": " << bad << " of " << n << " entries wrong";
}
void CheckGrad(const std::string& what, MatD* x, const MatD& analytic, const std::function<double()>& loss) {
  ASSERT_EQ(x->rows(), analytic.rows()) << what;
  ASSERT_EQ(x->cols(), analytic.cols()) << what;
  CheckGrad(what, x->data(), static_cast<size_t>(x->size()), analytic.data(), loss);
}
void CheckParamGrads(const std::string& what, Params<double>* p, const Params<double>& g,
                     const std::function<double()>& loss) {
  for (const TensorInfo& t : p->layout().tensors())
    CheckGrad(what + " " + t.name, p->data() + t.offset, t.size(), g.data() + t.offset, loss);
}

bool AllFinite(const MatD& m) { return m.allFinite(); }

Mask MakeMask(std::initializer_list<std::initializer_list<int>> rows) {
  Mask m(static_cast<Eigen::Index>(rows.size()), static_cast<Eigen::Index>(rows.begin()->size()));
  int r = 0;
  for (auto row : rows) {
    int c = 0;
    for (int v : row) m(r, c++) = static_cast<uint8_t>(v);
    ++r;
  }
  return m;
}

// ---- Gradient checks -----------------------------------------------------------------------

TEST(GradCheck, Linear) {
  std::mt19937 rng(1);
  auto layout = std::make_shared<ParamLayout>("t");
  Linear lin(layout.get(), "lin", 3, 4);
  Params<double> p(layout), g(layout);
  Randomise(&p, &rng);
  MatD x = Rand<double>(5, 3, &rng), R = Rand<double>(5, 4, &rng), y, dx;
  Linear::Cache<double> c;
  lin.Forward(p, x, &y, &c);
  lin.Backward(p, c, R, &g, &dx);
  auto loss = [&] { MatD yy; lin.Forward(p, x, &yy, nullptr); return Dot(yy, R); };
  CheckParamGrads("linear", &p, g, loss);
  CheckGrad("linear dx", &x, dx, loss);
}

TEST(GradCheck, LayerNorm) {
  std::mt19937 rng(2);
  auto layout = std::make_shared<ParamLayout>("t");
  LayerNorm ln(layout.get(), "ln", 6);
  Params<double> p(layout), g(layout);
  Randomise(&p, &rng);
  MatD x = Rand<double>(4, 6, &rng, 2.0), R = Rand<double>(4, 6, &rng), y, dx;
  LayerNorm::Cache<double> c;
  ln.Forward(p, x, &y, &c);
  ln.Backward(p, c, R, &g, &dx);
  auto loss = [&] { MatD yy; ln.Forward(p, x, &yy, nullptr); return Dot(yy, R); };
  CheckParamGrads("layernorm", &p, g, loss);
  CheckGrad("layernorm dx", &x, dx, loss);
}

// ---- Optimised layers against straightforward references ------------------------------------

// Multi-head attention written out from its definition: separate Q, K, V projections, one head
// and one query at a time, softmax over the present keys by explicit sums.
MatD ReferenceAttention(const Params<double>& p, const ParamLayout& L, const std::string& name, int heads, int batch,
                        const MatD& xq, const MatD& xkv, const Mask& mask) {
  auto P = [&](const std::string& n) { return p[L.Find(name + "." + n).value()]; };
  const MatD Q = (xq * P("q.w")).rowwise() + P("q.b").row(0);
  const MatD K = (xkv * P("k.w")).rowwise() + P("k.b").row(0);
  const MatD V = (xkv * P("v.w")).rowwise() + P("v.b").row(0);
  const int d = static_cast<int>(Q.cols()), dh = d / heads;
  const int tq = static_cast<int>(xq.rows() / batch), tk = static_cast<int>(xkv.rows() / batch);
  MatD O = MatD::Zero(xq.rows(), d);
  for (int b = 0; b < batch; ++b)
    for (int h = 0; h < heads; ++h)
      for (int i = 0; i < tq; ++i) {
        std::vector<double> s(tk, 0.0);
        double mx = -1e300, sum = 0;
        bool any = false;
        for (int j = 0; j < tk; ++j) {
          if (!Present(mask, b, j)) continue;
          for (int c = 0; c < dh; ++c) s[j] += Q(b * tq + i, h * dh + c) * K(b * tk + j, h * dh + c);
          s[j] /= std::sqrt(static_cast<double>(dh));
          mx = std::max(mx, s[j]);
          any = true;
        }
        if (!any) continue;
        for (int j = 0; j < tk; ++j) sum += Present(mask, b, j) ? std::exp(s[j] - mx) : 0.0;
        for (int j = 0; j < tk; ++j) {
          if (!Present(mask, b, j)) continue;
          const double a = std::exp(s[j] - mx) / sum;
          for (int c = 0; c < dh; ++c) O(b * tq + i, h * dh + c) += a * V(b * tk + j, h * dh + c);
        }
      }
  return (O * P("o.w")).rowwise() + P("o.b").row(0);
}

TEST(Reference, FusedAttentionMatchesTheDefinitionInFloatAndDouble) {
  std::mt19937 rng(31);
  const Mask m = MakeMask({{1, 0, 1, 1, 0}, {1, 1, 1, 1, 1}, {0, 0, 0, 0, 0}});
  auto layout = std::make_shared<ParamLayout>("t");
  MultiHeadAttention self(layout.get(), "s", 8, 2), cross(layout.get(), "c", 8, 4, /*d_kv=*/6);
  Params<double> p(layout);
  Randomise(&p, &rng);
  const MatD x = Rand<double>(15, 8, &rng), xq = Rand<double>(6, 8, &rng), ctx = Rand<double>(15, 6, &rng);
  MatD y;
  self.Forward(p, 3, x, x, m, &y, nullptr);  // self path (one [Q|K|V] product)
  EXPECT_LT((y - ReferenceAttention(p, *layout, "s", 2, 3, x, x, m)).cwiseAbs().maxCoeff(), 1e-12);
  const MatD xcopy = x;  // same values, another object: the cross path
  self.Forward(p, 3, x, xcopy, m, &y, nullptr);
  EXPECT_LT((y - ReferenceAttention(p, *layout, "s", 2, 3, x, x, m)).cwiseAbs().maxCoeff(), 1e-12);
  cross.Forward(p, 3, xq, ctx, m, &y, nullptr);
  EXPECT_LT((y - ReferenceAttention(p, *layout, "c", 4, 3, xq, ctx, m)).cwiseAbs().maxCoeff(), 1e-12);
  // Float agrees with the double reference to float precision.
  const Params<float> pf = p.Cast<float>();
  MatF yf;
  const MatF xf = x.cast<float>();
  self.Forward(pf, 3, xf, xf, m, &yf, nullptr);
  EXPECT_LT((yf.cast<double>() - ReferenceAttention(p, *layout, "s", 2, 3, x, x, m)).cwiseAbs().maxCoeff(), 1e-4);
  // Self-attention's one-product input gradient equals dxq + dxkv of the general backward.
  MatD R = Rand<double>(15, 8, &rng), dx, dxq, dxkv;
  Params<double> g1(layout), g2(layout);
  MultiHeadAttention::Cache<double> c;
  self.Forward(p, 3, x, x, m, &y, &c);
  self.BackwardSelf(p, c, R, &g1, &dx);
  self.Backward(p, c, R, &g2, &dxq, &dxkv);
  EXPECT_LT((dx - dxq - dxkv).cwiseAbs().maxCoeff(), 1e-12);
  double gd = 0;
  for (size_t i = 0; i < g1.size(); ++i) gd = std::max(gd, std::abs(g1.values()[i] - g2.values()[i]));
  EXPECT_LT(gd, 1e-12);
  auto loss = [&] { MatD yy; self.Forward(p, 3, x, x, m, &yy, nullptr); return Dot(yy, R); };
  MatD xv = x;
  auto loss_x = [&] { MatD yy; self.Forward(p, 3, xv, xv, m, &yy, nullptr); return Dot(yy, R); };
  CheckParamGrads("self-attn (BackwardSelf)", &p, g1, loss);
  CheckGrad("self-attn (BackwardSelf) dx", &xv, dx, loss_x);
}

TEST(Reference, LayerNormMatchesTheDefinition) {
  std::mt19937 rng(32);
  auto layout = std::make_shared<ParamLayout>("t");
  LayerNorm ln(layout.get(), "ln", 64);
  Params<double> p(layout);
  Randomise(&p, &rng);
  const MatD x = Rand<double>(37, 64, &rng, 3.0);
  MatD y;
  ln.Forward(p, x, &y, nullptr);
  const auto g = p[layout->Find("ln.g").value()], b = p[layout->Find("ln.b").value()];
  double worst = 0;
  for (int i = 0; i < x.rows(); ++i) {
    double mean = 0, var = 0;
    for (int j = 0; j < 64; ++j) mean += x(i, j) / 64;
    for (int j = 0; j < 64; ++j) var += (x(i, j) - mean) * (x(i, j) - mean) / 64;
    for (int j = 0; j < 64; ++j)
      worst = std::max(worst, std::abs(y(i, j) - ((x(i, j) - mean) / std::sqrt(var + 1e-5) * g(0, j) + b(0, j))));
  }
  EXPECT_LT(worst, 1e-12);
}

class MlpGrad : public ::testing::TestWithParam<std::tuple<Activation, bool>> {};

TEST_P(MlpGrad, MatchesFiniteDifferences) {
  const auto [act, activate_last] = GetParam();
  std::mt19937 rng(3);
  auto layout = std::make_shared<ParamLayout>("t");
  MLP mlp(layout.get(), "mlp", {3, 7, 5, 2}, act, activate_last);
  Params<double> p(layout), g(layout);
  Randomise(&p, &rng);
  MatD x = Rand<double>(6, 3, &rng), R = Rand<double>(6, 2, &rng), y, dx;
  MLP::Cache<double> c;
  mlp.Forward(p, x, &y, &c);
  mlp.Backward(p, c, R, &g, &dx);
  auto loss = [&] { MatD yy; mlp.Forward(p, x, &yy, nullptr); return Dot(yy, R); };
  CheckParamGrads("mlp", &p, g, loss);
  CheckGrad("mlp dx", &x, dx, loss);
}

INSTANTIATE_TEST_SUITE_P(Activations, MlpGrad,
                         ::testing::Combine(::testing::Values(Activation::kNone, Activation::kReLU, Activation::kGELU),
                                            ::testing::Bool()));

TEST(GradCheck, LearnedTokens) {
  std::mt19937 rng(4);
  auto layout = std::make_shared<ParamLayout>("t");
  LearnedTokens tok(layout.get(), "latent", 3, 4);
  Params<double> p(layout), g(layout);
  Randomise(&p, &rng);
  MatD R = Rand<double>(2 * 3, 4, &rng), y;
  tok.Forward(p, 2, &y);
  tok.Backward(2, R, &g);
  auto loss = [&] { MatD yy; tok.Forward(p, 2, &yy); return Dot(yy, R); };
  CheckParamGrads("tokens", &p, g, loss);
}

// Masks used for token sets of B = 3, T = 5: full, partial, and empty.
Mask SetMask() { return MakeMask({{1, 1, 1, 1, 1}, {1, 0, 1, 0, 0}, {0, 0, 0, 0, 0}}); }

class MaskedGrad : public ::testing::TestWithParam<bool> {
 protected:
  Mask mask() const { return GetParam() ? SetMask() : Mask(); }
};

TEST_P(MaskedGrad, MeanPool) {
  std::mt19937 rng(5);
  const Mask m = mask();
  MatD x = Rand<double>(15, 4, &rng), R = Rand<double>(3, 4, &rng), y, dx;
  MaskedMeanPool(x, 3, m, &y);
  MaskedMeanPoolBackward(R, 3, 5, m, &dx);
  if (GetParam()) {
    EXPECT_TRUE(y.row(2).isZero());
  }
  auto loss = [&] { MatD yy; MaskedMeanPool(x, 3, m, &yy); return Dot(yy, R); };
  CheckGrad("meanpool dx", &x, dx, loss);
}

TEST_P(MaskedGrad, MaxPool) {
  std::mt19937 rng(6);
  const Mask m = mask();
  MatD x = Rand<double>(15, 4, &rng), R = Rand<double>(3, 4, &rng), y, dx;
  ArgMax am;
  MaskedMaxPool(x, 3, m, &y, &am);
  MaskedMaxPoolBackward(R, am, 5, &dx);
  if (GetParam()) {
    EXPECT_TRUE(y.row(2).isZero());
    EXPECT_EQ(am(2, 0), -1);
    EXPECT_DOUBLE_EQ(y(1, 0), std::max(x(5, 0), x(7, 0)));
  }
  auto loss = [&] { MatD yy; ArgMax a; MaskedMaxPool(x, 3, m, &yy, &a); return Dot(yy, R); };
  CheckGrad("maxpool dx", &x, dx, loss);
}

TEST_P(MaskedGrad, Softmax) {
  std::mt19937 rng(7);
  const Mask m = mask();
  MatD x = Rand<double>(3, 5, &rng, 2.0), R = Rand<double>(3, 5, &rng), y, dx;
  MaskedSoftmax(x, m, &y);
  MaskedSoftmaxBackward(y, R, m, &dx);
  ASSERT_TRUE(AllFinite(y));
  EXPECT_NEAR(y.row(0).sum(), 1.0, 1e-12);
  EXPECT_NEAR(y.row(1).sum(), 1.0, 1e-12);
  if (GetParam()) {
    EXPECT_TRUE(y.row(2).isZero());
    EXPECT_EQ(y(1, 1), 0.0);
  }
  auto loss = [&] { MatD yy; MaskedSoftmax(x, m, &yy); return Dot(yy, R); };
  CheckGrad("softmax dx", &x, dx, loss);
}

TEST_P(MaskedGrad, LogSoftmax) {
  std::mt19937 rng(8);
  const Mask m = mask();
  MatD x = Rand<double>(3, 5, &rng, 2.0), R = Rand<double>(3, 5, &rng), y, dx, sm;
  MaskedLogSoftmax(x, m, &y);
  MaskedLogSoftmaxBackward(y, R, m, &dx);
  MaskedSoftmax(x, m, &sm);
  ASSERT_TRUE(AllFinite(y));
  for (int b = 0; b < 3; ++b)
    for (int t = 0; t < 5; ++t)
      if (Present(m, b, t)) EXPECT_NEAR(std::exp(y(b, t)), sm(b, t), 1e-12);
      else EXPECT_EQ(y(b, t), 0.0);
  auto loss = [&] { MatD yy; MaskedLogSoftmax(x, m, &yy); return Dot(yy, R); };
  CheckGrad("logsoftmax dx", &x, dx, loss);
}

TEST_P(MaskedGrad, SelfAttention) {
  std::mt19937 rng(9);
  const Mask m = mask();
  auto layout = std::make_shared<ParamLayout>("t");
  MultiHeadAttention mha(layout.get(), "attn", 8, 2);
  Params<double> p(layout), g(layout);
  Randomise(&p, &rng);
  MatD x = Rand<double>(15, 8, &rng), R = Rand<double>(15, 8, &rng), y, dxq, dxkv;
  MultiHeadAttention::Cache<double> c;
  mha.Forward(p, 3, x, x, m, &y, &c);
  ASSERT_TRUE(AllFinite(y));
  mha.Backward(p, c, R, &g, &dxq, &dxkv);
  const MatD dx = dxq + dxkv;
  if (GetParam()) {
    // Set 2 has no keys: every query row outputs the output bias, and no gradient flows to x.
    for (int t = 0; t < 5; ++t) EXPECT_TRUE(y.row(10 + t).isApprox(p[layout->Find("attn.o.b").value()].row(0)));
    EXPECT_TRUE(dx.middleRows(10, 5).isZero());
    // Absent keys of set 1 get zero weight.
    for (int h = 0; h < 2; ++h)
      for (int i = 0; i < 5; ++i) {
        const auto a = c.A.row((1 * 2 + h) * 5 + i);
        EXPECT_EQ(a(1), 0.0);
        EXPECT_NEAR(a.sum(), 1.0, 1e-12);
      }
  }
  auto loss = [&] { MatD yy; mha.Forward(p, 3, x, x, m, &yy, nullptr); return Dot(yy, R); };
  CheckParamGrads("self-attn", &p, g, loss);
  CheckGrad("self-attn dx", &x, dx, loss);
}

TEST_P(MaskedGrad, CrossAttention) {
  std::mt19937 rng(10);
  const Mask m = mask();  // over 5 context tokens
  auto layout = std::make_shared<ParamLayout>("t");
  MultiHeadAttention mha(layout.get(), "attn", 6, 3, /*d_kv=*/4);
  Params<double> p(layout), g(layout);
  Randomise(&p, &rng);
  MatD xq = Rand<double>(3 * 2, 6, &rng), xkv = Rand<double>(3 * 5, 4, &rng), R = Rand<double>(6, 6, &rng);
  MatD y, dxq, dxkv;
  MultiHeadAttention::Cache<double> c;
  mha.Forward(p, 3, xq, xkv, m, &y, &c);
  ASSERT_TRUE(AllFinite(y));
  mha.Backward(p, c, R, &g, &dxq, &dxkv);
  auto loss = [&] { MatD yy; mha.Forward(p, 3, xq, xkv, m, &yy, nullptr); return Dot(yy, R); };
  CheckParamGrads("cross-attn", &p, g, loss);
  CheckGrad("cross-attn dxq", &xq, dxq, loss);
  CheckGrad("cross-attn dxkv", &xkv, dxkv, loss);
}

TEST_P(MaskedGrad, SelfTransformerBlock) {
  std::mt19937 rng(11);
  const Mask m = mask();
  auto layout = std::make_shared<ParamLayout>("t");
  TransformerBlock blk(layout.get(), "blk", 8, 2, 12, Activation::kGELU);
  Params<double> p(layout), g(layout);
  Randomise(&p, &rng, 0.4);
  MatD x = Rand<double>(15, 8, &rng), R = Rand<double>(15, 8, &rng), y, dx;
  TransformerBlock::Cache<double> c;
  blk.Forward(p, 3, x, m, &y, &c);
  ASSERT_TRUE(AllFinite(y));
  blk.Backward(p, c, R, &g, &dx);
  auto loss = [&] { MatD yy; blk.Forward(p, 3, x, m, &yy, nullptr); return Dot(yy, R); };
  CheckParamGrads("block", &p, g, loss);
  CheckGrad("block dx", &x, dx, loss);
}

TEST_P(MaskedGrad, CrossTransformerBlock) {
  std::mt19937 rng(12);
  const Mask m = mask();
  auto layout = std::make_shared<ParamLayout>("t");
  TransformerBlock blk(layout.get(), "blk", 6, 2, 10, Activation::kReLU, /*d_ctx=*/4);
  Params<double> p(layout), g(layout);
  Randomise(&p, &rng, 0.4);
  MatD x = Rand<double>(3 * 4, 6, &rng), ctx = Rand<double>(3 * 5, 4, &rng), R = Rand<double>(12, 6, &rng);
  MatD y, dx, dctx;
  TransformerBlock::Cache<double> c;
  blk.Forward(p, 3, x, ctx, m, &y, &c);
  ASSERT_TRUE(AllFinite(y));
  blk.Backward(p, c, R, &g, &dx, &dctx);
  auto loss = [&] { MatD yy; blk.Forward(p, 3, x, ctx, m, &yy, nullptr); return Dot(yy, R); };
  CheckParamGrads("cross block", &p, g, loss);
  CheckGrad("cross block dx", &x, dx, loss);
  CheckGrad("cross block dctx", &ctx, dctx, loss);
}

INSTANTIATE_TEST_SUITE_P(MaskedAndUnmasked, MaskedGrad, ::testing::Bool(),
                         [](const auto& info) { return info.param ? "Masked" : "Unmasked"; });

TEST(GradCheck, ConcatAndSplitTokens) {
  std::mt19937 rng(13);
  MatD a = Rand<double>(2 * 1, 3, &rng), b = Rand<double>(2 * 4, 3, &rng), R = Rand<double>(2 * 5, 3, &rng);
  MatD y, da, db;
  ConcatTokens<double>({&a, &b}, 2, &y);
  EXPECT_TRUE(y.row(5).isApprox(a.row(1)));
  EXPECT_TRUE(y.row(6).isApprox(b.row(4)));
  SplitTokens<double>(R, 2, {1, 4}, {&da, &db});
  auto loss = [&] { MatD yy; ConcatTokens<double>({&a, &b}, 2, &yy); return Dot(yy, R); };
  CheckGrad("concat da", &a, da, loss);
  CheckGrad("concat db", &b, db, loss);
  const Mask mb = MakeMask({{1, 0, 1, 0}, {0, 0, 0, 1}});
  const Mask m = ConcatMasks({nullptr, &mb}, {1, 4}, 2);
  EXPECT_EQ(m.cols(), 5);
  EXPECT_EQ(m(0, 0), 1);
  EXPECT_EQ(m(1, 4), 1);
  EXPECT_EQ(m(1, 1), 0);
}

// A whole composed model (embed → self block → cross block over learned latents → pool → head).
TEST(GradCheck, ComposedModelAndFloatAgreesWithDouble) {
  std::mt19937 rng(14);
  auto layout = std::make_shared<ParamLayout>("composed");
  Linear embed(layout.get(), "embed", 3, 8);
  TransformerBlock self(layout.get(), "self", 8, 2, 16);
  LearnedTokens lat(layout.get(), "latent", 2, 8);
  TransformerBlock cross(layout.get(), "cross", 8, 2, 16, Activation::kGELU, 8);
  Linear head(layout.get(), "head", 8, 1);
  const Mask m = SetMask();
  auto forward = [&](const auto& p, const auto& x, auto* out) {
    using T = typename std::decay_t<decltype(x)>::Scalar;
    Mat<T> e, s, l, z, pooled;
    embed.Forward(p, x, &e, nullptr);
    self.Forward(p, 3, e, m, &s, nullptr);
    lat.Forward(p, 3, &l);
    cross.Forward(p, 3, l, s, m, &z, nullptr);
    MaskedMeanPool(z, 3, Mask(), &pooled);
    head.Forward(p, pooled, out, nullptr);
  };
  Params<double> p(layout), g(layout);
  p.InitFromSeed(5);
  MatD x = Rand<double>(15, 3, &rng), R = Rand<double>(3, 1, &rng);
  // Backward by hand through the composition.
  Linear::Cache<double> ce, ch;
  TransformerBlock::Cache<double> cs, cc;
  MatD e, s, l, z, pooled, y;
  embed.Forward(p, x, &e, &ce);
  self.Forward(p, 3, e, m, &s, &cs);
  lat.Forward(p, 3, &l);
  cross.Forward(p, 3, l, s, m, &z, &cc);
  MaskedMeanPool(z, 3, Mask(), &pooled);
  head.Forward(p, pooled, &y, &ch);
  MatD dpooled, dz, dl, ds, de, dx;
  head.Backward(p, ch, R, &g, &dpooled);
  MaskedMeanPoolBackward(dpooled, 3, 2, Mask(), &dz);
  cross.Backward(p, cc, dz, &g, &dl, &ds);
  lat.Backward(3, dl, &g);
  self.Backward(p, cs, ds, &g, &de);
  embed.Backward(p, ce, de, &g, &dx);
  auto loss = [&] { MatD yy; forward(p, x, &yy); return Dot(yy, R); };
  CheckParamGrads("composed", &p, g, loss);
  CheckGrad("composed dx", &x, dx, loss);
  // The float instantiation computes the same function.
  Params<float> pf = p.Cast<float>();
  MatF xf = x.cast<float>(), yf;
  forward(pf, xf, &yf);
  EXPECT_TRUE(yf.cast<double>().isApprox(y, 1e-4)) << yf << "\nvs\n" << y;
}

// Inference over a large batch is tiled by sets inside the block: same result as one pass.
TEST(TransformerBlock, TiledInferenceMatchesCachedForward) {
  std::mt19937 rng(15);
  auto layout = std::make_shared<ParamLayout>("t");
  TransformerBlock self(layout.get(), "self", 8, 2, 16);
  TransformerBlock cross(layout.get(), "cross", 8, 2, 16, Activation::kGELU, 8);
  Params<float> p(layout);
  p.InitFromSeed(3);
  const int batch = 40, tokens = 30;  // 1200 rows: tiles of 17 sets
  const MatF x = Rand<float>(batch * tokens, 8, &rng), ctx = Rand<float>(batch * tokens, 8, &rng);
  Mask m(batch, tokens);
  for (int b = 0; b < batch; ++b)
    for (int t = 0; t < tokens; ++t) m(b, t) = b == 7 ? 0 : (b + t) % 3 != 0;
  MatF y0, y1, z0, z1;
  TransformerBlock::Cache<float> c0, c1;
  self.Forward(p, batch, x, m, &y0, &c0);
  self.Forward(p, batch, x, m, &y1, nullptr);
  cross.Forward(p, batch, x, ctx, m, &z0, &c1);
  cross.Forward(p, batch, x, ctx, m, &z1, nullptr);
  EXPECT_TRUE(y0.isApprox(y1, 1e-6f));
  EXPECT_TRUE(z0.isApprox(z1, 1e-6f));
  EXPECT_TRUE(y1.allFinite() && z1.allFinite());
}

// ---- Parameters, snapshots, files ----------------------------------------------------------

struct TinyModel {
  explicit TinyModel(int width = 8, const std::string& type = "tiny")
      : layout(std::make_shared<ParamLayout>(type)),
        embed(layout.get(), "embed", 2, width),
        block(layout.get(), "block", width, 2, 2 * width),
        head(layout.get(), "head", width, 1) {}
  template <typename T>
  void Forward(const Params<T>& p, int batch, const Mat<T>& x, const Mask& m, Mat<T>* scores) const {
    Mat<T> e, h, s;
    embed.Forward(p, x, &e, nullptr);
    block.Forward(p, batch, e, m, &h, nullptr);
    head.Forward(p, h, &s, nullptr);
    *scores = Eigen::Map<const Mat<T>>(s.data(), batch, s.rows() / batch);
  }
  Layout layout;
  Linear embed;
  TransformerBlock block;
  Linear head;
};

TEST(Params, LayoutHashAndInitAreDeterministic) {
  TinyModel a, b, wider(16), other_type(8, "tiny2");
  EXPECT_EQ(a.layout->ArchHash(), b.layout->ArchHash());
  EXPECT_NE(a.layout->ArchHash(), wider.layout->ArchHash());
  EXPECT_NE(a.layout->ArchHash(), other_type.layout->ArchHash());
  EXPECT_EQ(a.layout->tensors().front().name, "embed.w");
  EXPECT_EQ(a.layout->tensors().front().offset, 0u);
  Params<float> pa(a.layout), pb(b.layout), pc(a.layout);
  pa.InitFromSeed(42);
  pb.InitFromSeed(42);
  pc.InitFromSeed(43);
  EXPECT_EQ(pa.values(), pb.values());
  EXPECT_NE(pa.values(), pc.values());
  Params<double> pd(a.layout);
  pd.InitFromSeed(42);
  EXPECT_EQ(pd.Cast<float>().values(), pa.values());
  // Gains start at 1, biases at 0.
  EXPECT_EQ(pa[a.layout->Find("block.ln1.g").value()](0, 3), 1.f);
  EXPECT_EQ(pa[a.layout->Find("head.b").value()](0, 0), 0.f);
  EXPECT_THROW(a.layout->Add("embed.w", 1, 1, Init::kZeros), std::invalid_argument);
}

TEST(Params, ClipGradNorm) {
  auto layout = std::make_shared<ParamLayout>("t");
  layout->Add("a", 1, 2, Init::kZeros);
  Params<float> g(layout);
  g.values() = {3.f, 4.f};
  EXPECT_FLOAT_EQ(ClipGradNorm(&g, 10.f), 5.f);
  EXPECT_FLOAT_EQ(g.values()[0], 3.f);
  EXPECT_FLOAT_EQ(ClipGradNorm(&g, 1.f), 5.f);
  EXPECT_NEAR(std::sqrt(g.SquaredNorm()), 1.f, 1e-6);
  EXPECT_NEAR(g.values()[1] / g.values()[0], 4.f / 3.f, 1e-6);
}

TEST(Params, SnapshotAndFileRoundTripGiveIdenticalOutputs) {
  TinyModel model;
  Params<float> p(model.layout);
  p.InitFromSeed(7);
  std::mt19937 rng(1);
  const MatF x = Rand<float>(2 * 5, 2, &rng);
  const Mask m = MakeMask({{1, 1, 0, 1, 0}, {0, 1, 1, 1, 1}});
  MatF y0, y1, y2;
  model.Forward(p, 2, x, m, &y0);

  TinyModel receiver;  // another process building the same architecture
  Params<float> q(receiver.layout);
  const WeightSnapshotData flat = ExportSnapshot(p, 3);
  EXPECT_EQ(flat.model_name, "tiny");
  EXPECT_EQ(flat.arch_hash, model.layout->ArchHash());
  EXPECT_EQ(flat.version, 3u);
  ASSERT_TRUE(ImportSnapshot(flat, &q).ok());
  receiver.Forward(q, 2, x, m, &y1);
  EXPECT_EQ(y0, y1);

  const std::string path = ::testing::TempDir() + "/nn_params.bin";
  ASSERT_TRUE(SaveParams(p, path).ok());
  {  // one weight file format: the snapshot file
    auto read = ReadSnapshotFile(path);
    ASSERT_TRUE(read.ok()) << read.status();
    EXPECT_EQ(read->arch_hash, model.layout->ArchHash());
  }
  Params<float> r(receiver.layout);
  const Status st = LoadParams(path, &r);
  ASSERT_TRUE(st.ok()) << st;
  receiver.Forward(r, 2, x, m, &y2);
  EXPECT_EQ(y0, y2);
  EXPECT_EQ(r.values(), p.values());
  std::remove(path.c_str());
}

TEST(Params, WrongArchitectureIsAMismatch) {
  TinyModel model, wider(16), renamed(8, "other");
  Params<float> p(model.layout), pw(wider.layout), pr(renamed.layout);
  p.InitFromSeed(1);
  const WeightSnapshotData flat = ExportSnapshot(p);
  Status s = ImportSnapshot(flat, &pw);
  EXPECT_TRUE(s.IsMismatch()) << s;
  EXPECT_NE(s.message().find("tiny"), std::string::npos) << s;
  s = ImportSnapshot(flat, &pr);
  EXPECT_TRUE(s.IsMismatch()) << s;
  EXPECT_NE(s.message().find("other"), std::string::npos) << s;
  WeightSnapshotData arch = flat;
  arch.arch_hash ^= 1;
  s = ImportSnapshot(arch, &p);
  EXPECT_TRUE(s.IsMismatch()) << s;
  WeightSnapshotData bad = flat;
  bad.params[3] += 1.f;
  EXPECT_TRUE(ImportSnapshot(bad, &p).IsCorruption());

  const std::string path = ::testing::TempDir() + "/nn_params_arch.bin";
  ASSERT_TRUE(SaveParams(p, path).ok());
  s = LoadParams(path, &pw);
  EXPECT_TRUE(s.IsMismatch()) << s;
  EXPECT_TRUE(LoadParams(path + ".absent", &p).IsNotFound());
  {  // flip one byte in the middle of the file
    std::FILE* f = std::fopen(path.c_str(), "r+b");
    ASSERT_NE(f, nullptr);
    std::fseek(f, 64, SEEK_SET);
    const int c = std::fgetc(f);
    std::fseek(f, 64, SEEK_SET);
    std::fputc(c ^ 0xff, f);
    std::fclose(f);
  }
  s = LoadParams(path, &p);
  EXPECT_TRUE(s.IsCorruption()) << s;
  std::remove(path.c_str());
}

// The version rule of the accept path: a receiver that holds v5 takes v5 again and v6, not v4;
// whatever it refuses leaves its parameters untouched.
TEST(Params, ImportSnapshotVersionRuleAndNoCopyOnRefusal) {
  TinyModel model;
  Params<float> p(model.layout), q(model.layout);
  p.InitFromSeed(1);
  q.InitFromSeed(2);
  const auto before = q.values();
  WeightSnapshotData s = ExportSnapshot(p, 4);
  Status st = ImportSnapshot(s, &q, 5);
  EXPECT_TRUE(st.IsOutOfRange()) << st;
  EXPECT_EQ(q.values(), before);
  WeightSnapshotData truncated = ExportSnapshot(p, 6);
  truncated.params.pop_back();
  truncated.Seal();
  st = ImportSnapshot(truncated, &q, 5);
  EXPECT_TRUE(st.IsMismatch()) << st;
  EXPECT_STREQ(SnapshotRefusalReason(st, truncated.params.size(), q.size()), "size");
  EXPECT_EQ(q.values(), before);
  s.version = 5;
  EXPECT_TRUE(ImportSnapshot(s, &q, 5).ok());
  EXPECT_EQ(q.values(), p.values());
}

// Parameter files of the older format (RDARPRM1) still load, as version 0.
TEST(Params, LegacyParameterFileStillLoads) {
  TinyModel model;
  Params<float> p(model.layout), r(model.layout);
  p.InitFromSeed(9);
  // RDARPRM1: magic, u64 len + model name, u64 arch hash, u64 count, floats, u64 XXH3 of all before.
  std::string b = "RDARPRM1";
  auto put64 = [&b](uint64_t v) { b.append(reinterpret_cast<const char*>(&v), 8); };
  put64(4);
  b += "tiny";
  put64(model.layout->ArchHash());
  put64(p.size());
  b.append(reinterpret_cast<const char*>(p.data()), p.size() * sizeof(float));
  put64(Checksum64(b.data(), b.size()));
  const std::string path = ::testing::TempDir() + "/nn_params_legacy.rdarp";
  ASSERT_TRUE(WriteFileAtomic(path, b).ok());
  const Status st = LoadParams(path, &r);
  ASSERT_TRUE(st.ok()) << st;
  EXPECT_EQ(r.values(), p.values());
  b[20] ^= 1;  // one header byte: the file checksum no longer matches
  ASSERT_TRUE(WriteFileAtomic(path, b).ok());
  EXPECT_TRUE(LoadParams(path, &r).IsCorruption());
  std::remove(path.c_str());
}

// ---- Adam ----------------------------------------------------------------------------------

TEST(Adam, FirstStepMatchesTheFormula) {
  auto layout = std::make_shared<ParamLayout>("t");
  layout->Add("w", 1, 2, Init::kZeros, 1.f, true);
  layout->Add("b", 1, 1, Init::kZeros, 1.f, false);
  Params<float> p(layout), g(layout);
  p.values() = {1.f, -2.f, 0.5f};
  g.values() = {0.5f, 0.f, -4.f};
  AdamOptions o;
  o.lr = 0.1;
  o.weight_decay = 0.01;
  Adam adam(o, layout);
  EXPECT_DOUBLE_EQ(adam.Step(g, &p), 0.1);
  // Step 1: m̂ = g, v̂ = g², update = lr·g/(|g|+eps) = ±lr; decay lr·wd·p on "w" only.
  EXPECT_NEAR(p.values()[0], 1.f - 0.1f * 0.01f * 1.f - 0.1f, 1e-6);
  EXPECT_NEAR(p.values()[1], -2.f + 0.1f * 0.01f * 2.f, 1e-6);
  EXPECT_NEAR(p.values()[2], 0.5f + 0.1f, 1e-6);
  EXPECT_EQ(adam.step(), 1);
}

TEST(Adam, ScheduleAndClipping) {
  const LrSchedule s = WarmupCosineLr(10, 110, 0.1);
  EXPECT_NEAR(s(0, 1.0), 0.1, 1e-12);
  EXPECT_NEAR(s(9, 1.0), 1.0, 1e-12);
  EXPECT_NEAR(s(60, 1.0), 0.55, 1e-12);
  EXPECT_NEAR(s(110, 1.0), 0.1, 1e-12);
  EXPECT_NEAR(s(500, 1.0), 0.1, 1e-12);
  auto layout = std::make_shared<ParamLayout>("t");
  layout->Add("w", 1, 2, Init::kZeros);
  Params<float> p(layout), g(layout);
  g.values() = {30.f, 40.f};
  AdamOptions o;
  o.lr = 1.0;
  o.clip_grad_norm = 1.0;
  Adam adam(o, layout);
  adam.SetSchedule(s);
  EXPECT_NEAR(adam.Step(g, &p), 0.1, 1e-12);
  EXPECT_NEAR(adam.last_grad_norm(), 50.0, 1e-4);
  EXPECT_EQ(g.values()[0], 30.f);  // caller's gradient untouched
}

TEST(Adam, StateSaveRestoreContinuesIdentically) {
  TinyModel model, wider(16);
  Params<float> p(model.layout), g(model.layout);
  p.InitFromSeed(3);
  std::mt19937 rng(5);
  auto fake_grads = [&](int step) {
    std::mt19937 r(100 + step);
    std::normal_distribution<float> n(0.f, 1.f);
    for (float& v : g.values()) v = n(r);
  };
  AdamOptions o;
  o.lr = 1e-2;
  o.weight_decay = 1e-2;
  Adam a(o, model.layout);
  for (int i = 0; i < 5; ++i) { fake_grads(i); a.Step(g, &p); }
  const std::vector<uint8_t> state = a.SaveState();
  const std::string path = ::testing::TempDir() + "/nn_adam.bin";
  ASSERT_TRUE(a.SaveToFile(path).ok());
  Params<float> p_saved = p;
  for (int i = 5; i < 10; ++i) { fake_grads(i); a.Step(g, &p); }

  Adam b(o, model.layout);
  const Status st = b.LoadFromFile(path);
  ASSERT_TRUE(st.ok()) << st;
  EXPECT_EQ(b.step(), 5);
  for (int i = 5; i < 10; ++i) { fake_grads(i); b.Step(g, &p_saved); }
  EXPECT_EQ(p_saved.values(), p.values());

  Adam c(o, wider.layout);
  EXPECT_TRUE(c.RestoreState(state).IsMismatch());
  std::vector<uint8_t> damaged = state;
  damaged[40] ^= 1;
  EXPECT_TRUE(b.RestoreState(damaged).IsCorruption());
  std::remove(path.c_str());
}

TEST(Options, LoadAndValidate) {
  ConfigSection s(YAML::Load("threads: 2\neigen_threads: 1\n"), "test.yaml", "nn");
  NnOptions o;
  ASSERT_TRUE(LoadAndValidate(s, &o).ok());
  EXPECT_EQ(o.threads, 2);
  ConfigSection bad(YAML::Load("threads: 0\n"), "test.yaml", "nn");
  EXPECT_TRUE(LoadAndValidate(bad, &o).IsOutOfRange());
  ConfigSection typo(YAML::Load("thread: 2\n"), "test.yaml", "nn");
  EXPECT_FALSE(LoadAndValidate(typo, &o).ok());
  ConfigSection as(YAML::Load("lr: 0.001\nweight_decay: 0.1\n"), "test.yaml", "adam");
  AdamOptions ao;
  ASSERT_TRUE(LoadAndValidate(as, &ao).ok());
  EXPECT_DOUBLE_EQ(ao.lr, 0.001);
  ao.beta1 = 1.0;
  EXPECT_TRUE(ao.Validate().IsOutOfRange());
}

// ---- Training on a masked-set task ---------------------------------------------------------

// "Pick the nearest element": B sets of T points (x, y) ~ U(-1, 1)², 2..T present; the target is
// the present point closest to the origin. Scores = head(block(embed(x))), loss = mean
// cross-entropy of the masked log-softmax over present points.
struct Batch {
  MatF x;
  Mask mask;
  std::vector<int> target;
};

Batch MakeBatch(int batch, int tokens, std::mt19937* rng) {
  std::uniform_real_distribution<float> u(-1.f, 1.f);
  std::uniform_int_distribution<int> count(2, tokens);
  Batch b;
  b.x.resize(batch * tokens, 2);
  b.mask.setZero(batch, tokens);
  b.target.resize(batch);
  for (int s = 0; s < batch; ++s) {
    const int n = count(*rng);
    float best = 1e9f;
    for (int t = 0; t < tokens; ++t) {
      b.x(s * tokens + t, 0) = u(*rng);
      b.x(s * tokens + t, 1) = u(*rng);
      if (t >= n) continue;  // absent slots keep (random) garbage features on purpose
      b.mask(s, t) = 1;
      const float d = b.x.row(s * tokens + t).squaredNorm();
      if (d < best) { best = d; b.target[s] = t; }
    }
    // Shuffle presence so absent slots are not always at the end.
    for (int t = tokens - 1; t > 0; --t) {
      const int j = std::uniform_int_distribution<int>(0, t)(*rng);
      b.x.row(s * tokens + t).swap(b.x.row(s * tokens + j));
      std::swap(b.mask(s, t), b.mask(s, j));
      if (b.target[s] == t) b.target[s] = j;
      else if (b.target[s] == j) b.target[s] = t;
    }
  }
  return b;
}

// Returns the loss and fills *grads (zeroed here) with its gradient.
float LossAndGrad(const TinyModel& m, const Params<float>& p, const Batch& b, Params<float>* grads, float* accuracy) {
  const int batch = static_cast<int>(b.mask.rows()), tokens = static_cast<int>(b.mask.cols());
  Linear::Cache<float> ce, ch;
  TransformerBlock::Cache<float> cb;
  MatF e, h, s, logp;
  m.embed.Forward(p, b.x, &e, &ce);
  m.block.Forward(p, batch, e, b.mask, &h, &cb);
  m.head.Forward(p, h, &s, &ch);
  const MatF scores = Eigen::Map<const MatF>(s.data(), batch, tokens);
  MaskedLogSoftmax(scores, b.mask, &logp);
  float loss = 0.f;
  int correct = 0;
  MatF dlogp = MatF::Zero(batch, tokens);
  for (int i = 0; i < batch; ++i) {
    loss -= logp(i, b.target[i]);
    dlogp(i, b.target[i]) = -1.f / batch;
    int best = -1;
    for (int t = 0; t < tokens; ++t)
      if (b.mask(i, t) && (best < 0 || scores(i, t) > scores(i, best))) best = t;
    correct += best == b.target[i] ? 1 : 0;
  }
  if (accuracy) *accuracy = static_cast<float>(correct) / batch;
  if (grads) {
    grads->SetZero();
    MatF dscores, dh, de;
    MaskedLogSoftmaxBackward(logp, dlogp, b.mask, &dscores);
    const MatF ds = Eigen::Map<const MatF>(dscores.data(), batch * tokens, 1);
    m.head.Backward(p, ch, ds, grads, &dh);
    m.block.Backward(p, cb, dh, grads, &de);
    m.embed.Backward(p, ce, de, grads, static_cast<MatF*>(nullptr));
  }
  return loss / batch;
}

struct TrainResult {
  float eval_loss, eval_accuracy;
  std::vector<float> params;
};

TrainResult Train(uint64_t seed, int steps) {
  TinyModel m(32);
  Params<float> p(m.layout), g(m.layout);
  p.InitFromSeed(seed);
  AdamOptions o;
  o.lr = 3e-3;
  o.clip_grad_norm = 5.0;
  Adam adam(o, m.layout);
  adam.SetSchedule(WarmupCosineLr(50, steps, 0.05));
  std::mt19937 rng(static_cast<uint32_t>(seed));
  for (int i = 0; i < steps; ++i) {
    const Batch b = MakeBatch(32, 8, &rng);
    LossAndGrad(m, p, b, &g, nullptr);
    adam.Step(g, &p);
  }
  std::mt19937 eval_rng(12345);
  const Batch eval = MakeBatch(1000, 8, &eval_rng);
  TrainResult r;
  r.eval_loss = LossAndGrad(m, p, eval, nullptr, &r.eval_accuracy);
  r.params.assign(p.values().begin(), p.values().end());
  return r;
}

TEST(Training, LearnsToPickTheNearestElementDeterministically) {
  // Chance level: mean log(#present) ≈ 1.5 nats over 2..8 present points.
  const TrainResult a = Train(1, 1500);
  EXPECT_LT(a.eval_loss, 0.25f) << "accuracy " << a.eval_accuracy;
  EXPECT_GT(a.eval_accuracy, 0.9f);
  std::printf("pick-nearest after 1500 steps: eval loss %.4f, accuracy %.3f\n", a.eval_loss, a.eval_accuracy);
  const TrainResult b = Train(1, 1500);
  EXPECT_EQ(a.params, b.params);  // bit-identical with the same seed
  EXPECT_EQ(a.eval_loss, b.eval_loss);
}

// Batch-parallel gradients (per-worker caches and grads, summed) equal the one-thread gradient.
TEST(Threading, BatchParallelGradientsMatch) {
  TinyModel m(16);
  Params<float> p(m.layout), g1(m.layout);
  p.InitFromSeed(9);
  std::mt19937 rng(3);
  const Batch b = MakeBatch(16, 8, &rng);
  LossAndGrad(m, p, b, &g1, nullptr);
  ThreadPool pool(2);
  std::vector<Params<float>> gw(pool.size(), Params<float>(m.layout));
  pool.ParallelFor(16, [&](int w, int begin, int end) {
    Batch sub;
    sub.x = b.x.middleRows(begin * 8, (end - begin) * 8);
    sub.mask = b.mask.middleRows(begin, end - begin);
    sub.target.assign(b.target.begin() + begin, b.target.begin() + end);
    Params<float> gl(m.layout);
    LossAndGrad(m, p, sub, &gl, nullptr);
    gl.Scale(static_cast<float>(end - begin) / 16.f);  // the loss is a mean over the batch
    gw[w].AddFrom(gl);
  });
  Params<float> sum(m.layout);
  for (const auto& g : gw) sum.AddFrom(g);
  for (size_t i = 0; i < sum.size(); ++i) EXPECT_NEAR(sum.values()[i], g1.values()[i], 1e-5f) << i;
}

}  // namespace
}  // namespace rdar::nn
